"""SIGINT and SIGTERM for the command line: exit 130 / 143 everywhere, state saved only at consistent boundaries.

Two modes:

* everywhere (installed by :func:`gbe_filters.replay.cli.main`):
  :func:`install` makes both signals raise :class:`Interrupted`, so ``with``
  blocks unwind (an :class:`~gbe_filters.files.atomic.AtomicWriter` discards its temp
  file) and the command exits ``128 + signal`` (130 for Ctrl-C, 143 for SIGTERM);
* inside a loop that keeps a checkpoint (``gbe replay``, ``gbe stream``):
  :func:`deferred` only *records* the signal.  The loop finishes the chunk or
  batch it is in -- decode, segments, estimator, CSV rows -- and looks at
  :attr:`Deferred.signum` between chunks; so a checkpoint is only ever written
  from a completed chunk, exactly like the periodic ones a SIGKILL falls back
  to.  A second signal while deferring raises :class:`Interrupted` at once
  (nothing is saved then: the last periodic checkpoint stays the resume point).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator

__all__ = ["HANDLED", "Deferred", "Interrupted", "deferred", "install"]

HANDLED = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):  # noqa: N818 - a KeyboardInterrupt that knows its signal: a request to stop, not an error
    """SIGINT or SIGTERM arrived (a request to stop, not a ``GbeError``); ``exit_code`` is ``128 + signum``.

    ``at_boundary``: raised between chunks by the command's own check, so the
    state is consistent and may be saved (see :mod:`gbe_filters.replay.interrupts`).
    """

    def __init__(self, signum: int, at_boundary: bool = False) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)
        self.at_boundary = at_boundary

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def _raise(signum: int, _frame) -> None:
    raise Interrupted(signum)


def install() -> None:
    """SIGINT and SIGTERM raise :class:`Interrupted` (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        return
    for s in HANDLED:
        signal.signal(s, _raise)


class Deferred:
    """The signal recorded while deferring (``signum`` is None until one arrives).

    ``on_signal`` is called once when the first signal arrives (e.g. to set
    the stop event of a receive loop).
    """

    def __init__(self, on_signal: Callable[[], None] | None = None) -> None:
        self.signum: int | None = None
        self.on_signal = on_signal

    def _handler(self, signum: int, _frame) -> None:
        if self.signum is not None:  # a second signal: stop now
            raise Interrupted(signum)
        self.signum = int(signum)
        if self.on_signal is not None:
            self.on_signal()

    @property
    def exit_code(self) -> int:
        return 0 if self.signum is None else 128 + self.signum

    def describe(self) -> str:
        return "" if self.signum is None else signal.Signals(self.signum).name

    def check(self) -> None:
        """Raise :class:`Interrupted` if a signal was recorded (call at a consistent boundary)."""
        if self.signum is not None:
            raise Interrupted(self.signum, at_boundary=True)


@contextlib.contextmanager
def deferred(on_signal: Callable[[], None] | None = None) -> Iterator[Deferred]:
    """While inside, SIGINT/SIGTERM are recorded in the yielded :class:`Deferred`, not raised."""
    d = Deferred(on_signal)
    if threading.current_thread() is not threading.main_thread():
        yield d
        return
    old = {s: signal.getsignal(s) for s in HANDLED}
    for s in HANDLED:
        signal.signal(s, d._handler)
    try:
        yield d
    finally:
        for s, h in old.items():
            signal.signal(s, h)
