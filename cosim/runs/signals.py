"""Stopping a run with SIGINT or SIGTERM: :class:`StopSignals`, :class:`Interrupted`, :class:`RunInterrupted`.

The FMUs run Python in this interpreter, called from the master's loop
in the main thread, so a Python exception raised by a signal handler while FMU code runs
(Python's default SIGINT handler raises KeyboardInterrupt) becomes fmi2Fatal in the FMU.
:class:`StopSignals` installs SIGINT and SIGTERM handlers that only record the signal
while FMU code may run; the master's progress callback, called between steps (outside
FMU code, about every 0.1 s), checks it, and the run stops there with its partial result, status
"interrupted at t = ... s by SIGINT". A second signal ends the process at once.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from typing import Any, Iterator

from cosim.master.loop import CoSimulationError

__all__ = ["StopSignals", "Interrupted", "RunInterrupted"]


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM before the run (e.g. during the build): nothing was run."""

    def __init__(self, signum: int):
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(f"interrupted by {self.name}")


class RunInterrupted(CoSimulationError):
    """A stop request between steps; the master keeps the partial result in ``result``."""

    def __init__(self, reason: str, time: float):
        super().__init__("master", "interrupt", time, "interrupted", [f"{reason} received"])
        self.reason = reason
        self.args = (f"interrupted at t = {time:.9g} s by {reason}",)

    def __str__(self) -> str:
        return self.args[0]


class StopSignals:
    """While active (``with``): SIGINT and SIGTERM stop the run instead of killing the process.

    Outside :meth:`deferred` a signal raises :class:`Interrupted` at once (no FMU code runs
    there). Inside, the handler only records it (a Python exception raised while FMU code
    runs would become fmi2Fatal) and :meth:`pending` tells the run to stop; a second signal
    ends the process at once, as without these handlers. The first signal prints ``note``
    of the innermost :meth:`deferred`. The previous handlers are
    restored on leaving; a signal that was ignored (SIG_IGN) stays ignored. In a thread
    other than the main one nothing is installed. ``load_polars``: import polars first (which
    writes large result files), so that its SIGINT hook is behind these handlers.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, load_polars: bool = True):
        self.signum: int | None = None
        self.load_polars = load_polars
        self._notes: list[str] = []
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            # polars (which writes result.csv) puts a SIGINT handler of its own in front of Python's
            # when first imported, and then aborts its writing with KeyboardInterrupt: imported
            # here, before ours, it never sees the signal (a short run's result.csv is written
            # without it: load_polars False)
            if self.load_polars:
                with contextlib.suppress(ImportError):
                    import polars  # noqa: F401
            for sig in self.SIGNALS:
                previous = signal.getsignal(sig)
                if previous is signal.SIG_IGN:
                    continue
                self._previous[sig] = previous
                signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    @contextlib.contextmanager
    def deferred(self, note: str = "stopping after the current steps and writing the partial result"
                 ) -> Iterator["StopSignals"]:
        """FMU code may run in here: a signal only marks the run to stop (and prints ``note``)."""
        self._notes.append(note)
        try:
            yield self
        finally:
            self._notes.pop()

    def _handle(self, signum, frame) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        if not self._notes:
            raise Interrupted(signum)
        name = signal.Signals(signum).name
        if first:                                     # os.write: a print here could re-enter stderr's buffer
            os.write(2, f"\ncosim: {name}: {self._notes[-1]} (send it again to stop at once)\n".encode())
            return
        os.write(2, f"\ncosim: {name} again: stopping at once, nothing written\n".encode())
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)

    def pending(self) -> str | None:
        """The name of the signal received (``"SIGTERM"``), or None."""
        return signal.Signals(self.signum).name if self.signum is not None else None

    @property
    def exit_code(self) -> int | None:
        """128 + the signal number (130 for SIGINT, 143 for SIGTERM), or None."""
        return 128 + self.signum if self.signum is not None else None
