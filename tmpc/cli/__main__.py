"""``python -m tmpc.cli``: the same as the ``tmpc`` command."""

from tmpc.cli.main import main

raise SystemExit(main())
