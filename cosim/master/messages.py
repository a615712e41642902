"""The FMUs' log messages: one process-wide logger callback that routes each message to its master."""

from __future__ import annotations

import ctypes
import itertools
import sys
import weakref
from collections import deque

from fmpy import calloc, free
from fmpy.fmi1 import printLogMessage
from fmpy.fmi2 import (
    fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
)

#: the FMI 2.0 statuses by number
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class _Logger:
    """FMU log messages, per component, kept for error reports and :meth:`cosim.master.loop.Master.messages`.

    Of each component the first :attr:`KEEP_FIRST` and the last :attr:`KEEP_LAST` messages are kept,
    with the number of those in between, so an FMU that logs at every step keeps a long run's memory
    bounded; :meth:`messages` names what it left out.
    """

    KEEP_FIRST = 200
    KEEP_LAST = 2000

    def __init__(self, echo: bool):
        self.echo = echo
        self._first: dict[str, list[str]] = {}
        self._last: dict[str, deque[str]] = {}
        self._count: dict[str, int] = {}

    def __call__(self, env, instance, status, category, message):
        name = instance.decode("utf-8", "replace") if instance else "?"
        text = message.decode("utf-8", "replace") if message else ""
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        line = f"[{label}] {text}"
        first = self._first.setdefault(name, [])
        if len(first) < self.KEEP_FIRST:
            first.append(line)
        else:
            self._last.setdefault(name, deque(maxlen=self.KEEP_LAST)).append(line)
        self._count[name] = self._count.get(name, 0) + 1
        if self.echo and status >= 1:
            print(f"[{label}] {name}: {text}", file=sys.stderr)

    def count(self, name: str) -> int:
        """How many messages the component has sent (kept or not)."""
        return self._count.get(name, 0)

    def messages(self, name: str) -> list[str]:
        """The component's messages kept, in order; a line ``[...] N messages not kept`` where some were left out."""
        first, last = self._first.get(name, []), list(self._last.get(name, ()))
        dropped = self.count(name) - len(first) - len(last)
        return first + ([f"[...] {dropped} messages not kept"] if dropped else []) + last

    def since(self, name: str, count: int) -> list[str]:
        """The messages sent after the first ``count`` of them (those kept)."""
        new = self.count(name) - count
        if new <= 0:
            return []
        kept = self._first.get(name, []) + list(self._last.get(name, ()))
        return kept[-new:] if new <= len(kept) else kept

    def last(self, name: str, n: int = 5) -> list[str]:
        """The component's last ``n`` messages."""
        last = list(self._last.get(name, ()))
        return (self._first.get(name, []) + last)[-n:] if len(last) < n else last[-n:]


# fmpy's logger proxy (it formats the variadic message in C) keeps ONE process-wide pointer to
# the Python logger it forwards to, whoever installed it last. A logger thunk that dies while
# that pointer still names it makes every later FMU message, from any host in the process, call
# freed memory. So one dispatcher lives for the whole process and routes each message by the
# callbacks' componentEnvironment to the master that made them; others print as fmpy does.
_SINKS: "weakref.WeakValueDictionary[int, _Logger]" = weakref.WeakValueDictionary()
_SINK_KEYS = itertools.count(1)


def _dispatch(env, instance, status, category, message):
    sink = _SINKS.get(env or 0)
    if sink is not None:
        sink(env, instance, status, category, message)
    else:
        printLogMessage(env, instance, status, category, message)


_DISPATCH = fmi2CallbackLoggerTYPE(_dispatch)


def _callbacks(logger: _Logger) -> fmi2CallbackFunctions:
    """Callback functions whose log messages reach ``logger`` (kept alive by the caller)."""
    key = next(_SINK_KEYS)
    _SINKS[key] = logger
    cb = fmi2CallbackFunctions()
    cb.logger = _DISPATCH
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = key
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(ctypes.byref(cb))                  # points the proxy at _DISPATCH, which never dies
    except Exception:                                     # pragma: no cover - fmpy without the proxy
        pass
    return cb
