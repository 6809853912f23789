"""The ``viscobeam`` command line: :mod:`.main` (parser, entry point), :mod:`.common` (what
subcommands share) and one module per subcommand.  Usage: README.md, ``viscobeam --help``."""
