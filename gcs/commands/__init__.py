"""One module per ``skylamp`` subcommand: ``add_arguments(parser)`` and ``run(args) -> int``."""
