"""``python -m nectar_async.sim ...``: the same as ``nectar-async sim ...``."""

from .cli import main

raise SystemExit(main())
