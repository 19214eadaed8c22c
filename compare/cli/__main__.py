"""``python -m compare.cli``: the ``locbench`` command."""

import sys

from compare.cli.main import main

sys.exit(main())
