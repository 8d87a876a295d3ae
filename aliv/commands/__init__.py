"""One module per ``aliv`` subcommand, each with ``add_parser(sub)`` and ``run(args) -> int``
(registered in :mod:`aliv.main`)."""
