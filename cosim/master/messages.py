"""The FMUs' log messages: one process-wide logger callback that routes each message to its master."""

from __future__ import annotations

import ctypes
import itertools
import sys
import weakref

from fmpy import calloc, free
from fmpy.fmi1 import printLogMessage
from fmpy.fmi2 import (
    fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
)

#: the FMI 2.0 statuses by number
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class _Logger:
    """FMU log messages, per component, kept for error reports."""

    def __init__(self, echo: bool):
        self.messages: dict[str, list[str]] = {}
        self.echo = echo

    def __call__(self, env, instance, status, category, message):
        name = instance.decode("utf-8", "replace") if instance else "?"
        text = message.decode("utf-8", "replace") if message else ""
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self.messages.setdefault(name, []).append(f"[{label}] {text}")
        if self.echo and status >= 1:
            print(f"[{label}] {name}: {text}", file=sys.stderr)

    def last(self, name: str, n: int = 5) -> list[str]:
        return self.messages.get(name, [])[-n:]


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
