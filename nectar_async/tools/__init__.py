"""Command-line tools of ``nectar-async`` and the helpers they share.

* :mod:`nectar_async.tools.telemetry_view`: ``nectar-async telemetry URL``
* :mod:`nectar_async.tools.params`: ``nectar-async params URL``
* :mod:`nectar_async.tools.plot`: ``nectar-async plot FILE``
* :mod:`nectar_async.tools.progress`: progress reporting (terminal bar or ~1 Hz log lines)

Importing this package is cheap: each tool imports its heavy dependencies
(the transport, matplotlib) only when it runs.
"""

from __future__ import annotations

__all__: list[str] = []
