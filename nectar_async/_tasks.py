"""Background tasks that only their owner stops (docs/behaviour.md#on-exit).

A transport's receive and timer loops and a drone's setpoint pump run in task groups
opened inside the user's ``async with connect(...)``. With a plain anyio task group, a
cancellation of the code *around* that block (a cancelled mission task, a
``move_on_after`` around the whole ``connect`` block) cancels those loops too, at once:
the cleanup that runs while the block is left (a cancelled motion's hold,
``connect(on_exit="land")``) would then talk to a link nobody reads any more.

:class:`BackgroundTaskGroup` runs each task inside its own cancel scope, shielded from
outer cancellation; :meth:`BackgroundTaskGroup.cancel` (what the owner's ``stop`` calls)
cancels them. A task that fails cancels its siblings, as in a plain task group.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from types import TracebackType
from typing import Any, Self

import anyio

__all__ = ["BackgroundTaskGroup"]


class BackgroundTaskGroup:
    """An anyio task group whose tasks outer cancellation does not reach (see the module
    docstring). Enter and exit it in one task, like a task group."""

    def __init__(self) -> None:
        self._tg = anyio.create_task_group()
        self._scopes: set[anyio.CancelScope] = set()
        self._cancelled = False

    async def __aenter__(self) -> Self:
        await self._tg.__aenter__()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool | None:
        return await self._tg.__aexit__(exc_type, exc, tb)

    @property
    def cancelled(self) -> bool:
        """True once :meth:`cancel` was called."""
        return self._cancelled

    def start_soon(
        self, fn: Callable[..., Awaitable[Any]], *args: Any, name: object = None
    ) -> None:
        """Start ``fn(*args)``; it runs until it returns, fails or :meth:`cancel`."""

        async def run() -> None:
            if self._cancelled:
                return
            with anyio.CancelScope(shield=True) as scope:
                self._scopes.add(scope)
                try:
                    await fn(*args)
                except BaseException:
                    if not scope.cancel_called:
                        self.cancel()  # a failed task ends its siblings, as in a task group
                    raise
                finally:
                    self._scopes.discard(scope)

        self._tg.start_soon(run, name=name)

    def cancel(self) -> None:
        """Cancel every task (those not started yet return at once)."""
        self._cancelled = True
        for scope in list(self._scopes):
            scope.cancel()
        self._tg.cancel_scope.cancel()
