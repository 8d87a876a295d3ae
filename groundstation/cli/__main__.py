"""``python -m groundstation.cli``: the same as the ``aliv`` command."""

from groundstation.cli.main import main

raise SystemExit(main())
