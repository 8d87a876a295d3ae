"""``python -m aliv``: the same as the ``aliv`` command."""

from aliv.main import main

raise SystemExit(main())
