"""Log readers and writers: bags, message converters, topic and column maps, text logs, TUM, files and output sets.

The modules, bottom to top; each imports only modules listed before it, and
none imports the simulator or any other part of ``compare`` but ``compare.log``
(opening a log by spec, simulator included, is ``compare.open_log``, above io);
``tests/unit/test_imports.py`` checks both against this list:

    files, nofollow, manifest, output_sets, output_files,
    config, source_spec, converters, ranges, texttable, csvmap, csvlog, textlog,
    topicmap, assemble, tum, bags, convert, bag_summary, alignment_yaml
"""
