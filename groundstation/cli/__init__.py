"""The ``aliv`` command line: :mod:`groundstation.cli.main` parses,
:mod:`groundstation.cli.commands` runs."""
