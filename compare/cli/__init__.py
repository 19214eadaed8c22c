"""The ``locbench`` command line: parsing and printing only (``compare.cli.main``)."""
