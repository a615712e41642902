"""What a connection does to a value on its way, and values a system gets from outside.

A connection of :class:`cosim.master.loop.Master` is ``(source, destination)`` or ``(source,
destination, transform)``; the transform is applied to the source's value before it is
set on the destination, in both stepping loops and in initialisation:

- :class:`Linear`: ``destination = factor * source + offset`` (SSP ``LinearTransformation``,
  and a conversion between the connectors' units, composed with :meth:`Linear.then`).
- :class:`ValueMap`: ``destination = table[source]`` (SSP ``BooleanMappingTransformation``,
  ``IntegerMappingTransformation``, ``EnumerationMappingTransformation``).

:class:`InputSignals` is what the master asks for the values of inputs that no connection
feeds (``cosim run --input FILE.csv``): their values on the master's time grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, Sequence, runtime_checkable

import numpy as np

__all__ = ["Linear", "ValueMap", "Transform", "InputSignals"]


@dataclass(frozen=True)
class Linear:
    """``destination = factor * source + offset`` (dimensionless factor, offset in the destination's unit)."""

    factor: float = 1.0
    offset: float = 0.0

    def __call__(self, value: float) -> float:
        return self.factor * value + self.offset

    def then(self, other: "Linear") -> "Linear":
        """This transform followed by ``other``: ``other(self(x))``."""
        return Linear(other.factor * self.factor, other.factor * self.offset + other.offset)

    @property
    def is_identity(self) -> bool:
        return self.factor == 1.0 and self.offset == 0.0


@dataclass(frozen=True)
class ValueMap:
    """``destination = table[source]`` for discrete values (Boolean, Integer, Enumeration by its number).

    ``pairs`` holds ``(source value, destination value)``; a source value not in it is passed on
    unchanged when ``unmapped == "keep"``, and stops the run with an error naming the value when
    ``unmapped == "error"``.
    """

    pairs: tuple[tuple[Any, Any], ...]
    unmapped: str = "keep"

    def __post_init__(self):
        if self.unmapped not in ("keep", "error"):
            raise ValueError(f"ValueMap.unmapped = {self.unmapped!r}: give 'keep' or 'error'")
        sources = [s for s, _ in self.pairs]
        if len(set(sources)) != len(sources):
            raise ValueError(f"ValueMap: a source value is mapped twice in {self.pairs!r}")

    @property
    def table(self) -> dict:
        return dict(self.pairs)

    def __call__(self, value):
        table = self.table
        if value in table:
            return table[value]
        if self.unmapped == "keep":
            return value
        raise KeyError(f"the value {value!r} has no mapping (mapped are {', '.join(map(repr, table))})")


Transform = Linear | ValueMap


@runtime_checkable
class InputSignals(Protocol):
    """Values of unconnected inputs over time, e.g. read from an input CSV.

    ``names`` are qualified input names (``"Plant.u"``); :meth:`values_at` gives, for the master's
    communication points ``times`` [s], one array per name (``len(times)`` values each, of the
    variable's type). The master sets the values at ``t_k`` before the step from ``t_k``.
    """

    names: Sequence[str]

    def values_at(self, times: np.ndarray) -> Sequence[np.ndarray]:
        ...
