"""Input files: values of unconnected inputs over time, in fmpy's input CSV format.

``cosim run ... --input FILE.csv``. The file is fmpy's input format: a header row of names,
the first one ``time``, then one row per time [s], one value per cell. The times may repeat
(a jump of a continuous input at that time) but never decrease; they need not lie on the
master's time grid. A column names an input: ``Component.variable``, or for a lone FMU its
variable name alone.

The values the master sets at its communication point t (before the step from t) follow
fmpy's rules (``fmpy.simulation.Input``, fmpy 0.3.32), as fmpy sets them before each doStep:

- a continuous Real input (variability continuous) is interpolated linearly between the
  rows around t; at a repeated time equal to t the last of its rows is taken;
- a discrete input (Integer, Boolean, String, Enumeration, and a Real of variability
  discrete) holds the value of the last row at or before t;
- before the first row the first row's values, after the last row the last row's values;
  a file of one row gives constant inputs;
- in initialisation mode (at the start time) the value before a jump there, as fmpy sets it
  then: the master sets these as the inputs' start values (after any ``--set`` of them).

Times are compared as fmpy does: t and a row's time within a relative 1e-9 are the same time.

Cells: a Real is a finite number; an Integer a whole number (``3`` or ``3.0``, within the C
int range); an Enumeration the number of one of its items, or the item's name; a Boolean
``0``, ``1``, ``true`` or ``false``; a String any text (quoted as RFC 4180 says where it holds
commas, quotes or line breaks).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from cosim.master.loop import ConfigurationError

__all__ = ["InputFileError", "InputTable", "FileInputs", "read_input_file", "interpolate", "REL_TOL"]

#: fmpy's ``math.isclose`` default: two times within this relative difference are one time
REL_TOL = 1e-9

#: the range of an fmi2Integer (a C int)
_INT32 = (-2**31, 2**31 - 1)


class InputFileError(ConfigurationError):
    """An input file that cannot be read, or that does not fit the system's inputs."""


@dataclass(frozen=True)
class InputTable:
    """An input file as read: its column names, its times [s] and its cells as text (per column)."""

    path: str
    names: tuple[str, ...]
    time: np.ndarray
    cells: tuple[tuple[str, ...], ...]
    lines: tuple[int, ...]                 # the file's line number of each row

    def bind(self, variables: Mapping[str, Mapping[str, Any]], connected: Sequence[str] = ()) -> "FileInputs":
        """The inputs of a system fed from this file.

        ``variables[component][name]`` are the components' model variables (fmpy's
        ScalarVariable); ``connected`` the qualified inputs a connection feeds. A column that
        names no input, names a connected one, or holds a cell the input's type does not take is
        refused with :class:`InputFileError`.
        """
        lone = next(iter(variables)) if len(variables) == 1 else None
        taken: dict[str, str] = {}
        names, tables, kinds = [], [], []
        for col, header in enumerate(self.names):
            qname, var = self._target(header, variables, lone)
            if qname in connected:
                raise InputFileError(f"{self.path}: column {header!r}: {qname} is fed by a connection; "
                                     "an input file gives values of unconnected inputs only")
            if qname in taken:
                raise InputFileError(f"{self.path}: columns {taken[qname]!r} and {header!r} both give {qname}")
            taken[qname] = header
            names.append(qname)
            tables.append(self._typed(header, var, self.cells[col]))
            kinds.append(var.type == "Real" and var.variability not in ("discrete", "tunable"))
        return FileInputs(self.path, tuple(names), self.time, tuple(tables), tuple(kinds))

    def _target(self, header: str, variables, lone):
        """The qualified input name and variable a column header names."""
        candidates = []
        if lone is not None:
            candidates.append((lone, header))
        comp, dot, var = header.partition(".")
        if dot and comp in variables:
            candidates.append((comp, var))
        for c, v in candidates:
            sv = variables[c].get(v)
            if sv is not None and sv.causality == "input":
                return f"{c}.{v}", sv
        for c, v in candidates:
            sv = variables[c].get(v)
            if sv is not None:
                return self._refuse(header, f"names {c}.{v}, whose causality is {sv.causality}, not input",
                                    variables)
        if lone is None and not (dot and comp in variables):
            return self._refuse(header, "is not of the form COMPONENT.VARIABLE with a component of the system "
                                        f"({', '.join(variables)})", variables)
        return self._refuse(header, "names no variable", variables)

    def _refuse(self, header: str, why: str, variables):
        inputs = [f"{c}.{v}" for c, vs in variables.items() for v, sv in vs.items() if sv.causality == "input"]
        accepted = f"the inputs are {', '.join(inputs)}" if inputs else "the system has no inputs"
        raise InputFileError(f"{self.path}: column {header!r} {why}: {accepted}")

    def _typed(self, header: str, var, cells: Sequence[str]) -> np.ndarray:
        """The column's cells as an array of the variable's FMI type."""
        convert, dtype, accepted = _CONVERTERS[var.type]
        items = {}
        if var.type == "Enumeration" and var.declaredType is not None:
            items = {item.name: int(item.value) for item in var.declaredType.items}
        values = []
        for row, text in enumerate(cells):
            try:
                value = convert(text.strip() if var.type != "String" else text, items)
            except ValueError:
                what = accepted if not items else f"{accepted}: {', '.join(f'{n} ({v})' for n, v in items.items())}"
                raise InputFileError(f"{self.path}, line {self.lines[row]}: column {header!r} holds {text!r}: "
                                     f"{header} is {var.type}, give {what}") from None
            values.append(value)
        if var.type in ("Real", "Integer") and values:
            self._check_range(header, var, values)
        return np.array(values, dtype=dtype)

    def _check_range(self, header: str, var, values: list) -> None:
        """InputFileError at the first value outside the variable's declared min and max."""
        declared = var.declaredType
        bounds = [getattr(var, key) if getattr(var, key) is not None else getattr(declared, key, None)
                  for key in ("min", "max")]
        low, high = (None if b is None else float(b) for b in bounds)
        for row, value in enumerate(values):
            if (low is not None and value < low) or (high is not None and value > high):
                side = "below its minimum" if low is not None and value < low else "above its maximum"
                span = f"{'-inf' if low is None else f'{low:g}'} to {'inf' if high is None else f'{high:g}'}"
                raise InputFileError(f"{self.path}, line {self.lines[row]}: column {header!r} holds {value:g}, "
                                     f"{side} {low if side.startswith('below') else high:g} (range {span})")


def _real(text: str, items) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


def _integer(text: str, items) -> int:
    value = float(text)
    if not value.is_integer() or not _INT32[0] <= value <= _INT32[1]:
        raise ValueError(text)
    return int(value)


def _enumeration(text: str, items) -> int:
    if text in items:
        return items[text]
    value = _integer(text, items)
    if items and value not in items.values():
        raise ValueError(text)
    return value


def _boolean(text: str, items) -> bool:
    lowered = text.lower()
    if lowered in ("1", "true", "1.0"):
        return True
    if lowered in ("0", "false", "0.0"):
        return False
    raise ValueError(text)


_CONVERTERS = {
    "Real": (_real, np.float64, "a finite number"),
    "Integer": (_integer, np.int32, f"a whole number from {_INT32[0]} to {_INT32[1]}"),
    "Enumeration": (_enumeration, np.int32, "the number or the name of one of its items"),
    "Boolean": (_boolean, np.bool_, "0, 1, true or false"),
    "String": (lambda text, items: text, object, "text"),
}


def read_input_file(path: str | Path) -> InputTable:
    """The input file at ``path`` (module docstring), or :class:`InputFileError` naming the line and cell."""
    where = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise InputFileError(f"--input {where!r}: cannot read it ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise InputFileError(f"{where}: not a UTF-8 text file: give a CSV file with a header row "
                             "time,NAME,... and a row per time") from None
    reader = csv.reader(text.splitlines(keepends=True))
    rows = []                                           # (line number, cells), blank lines left out
    try:
        for row in reader:
            if row:
                rows.append((reader.line_num, row))
    except csv.Error as exc:
        raise InputFileError(f"{where}: not a CSV file ({exc})") from None
    if not rows:
        raise InputFileError(f"{where}: the file is empty: give a header row time,NAME,... and a row per time")
    _, header = rows[0]
    header = [name.strip() for name in header]
    if header[0] != "time":
        raise InputFileError(f"{where}, line 1: the first column is {header[0]!r}: the first column of an input "
                             "file is time (in seconds)")
    names = header[1:]
    if not names:
        raise InputFileError(f"{where}, line 1: the header names no input: give time,NAME,...")
    for i, name in enumerate(names):
        if not name:
            raise InputFileError(f"{where}, line 1: column {i + 2} has no name")
        if name in names[:i]:
            raise InputFileError(f"{where}, line 1: the column {name!r} is given twice")
    if len(rows) < 2:
        raise InputFileError(f"{where}: the file has a header but no rows: give a row per time")
    times, lines = [], []
    for line, row in rows[1:]:
        if len(row) != len(header):
            raise InputFileError(f"{where}, line {line}: {len(row)} cells, the header has {len(header)}")
        try:
            t = float(row[0])
            if not math.isfinite(t):
                raise ValueError
        except ValueError:
            raise InputFileError(f"{where}, line {line}: time {row[0]!r} is not a number: give the time in "
                                 "seconds") from None
        if times and t < times[-1]:
            raise InputFileError(f"{where}, line {line}: time {t:g} s is before the previous row's "
                                 f"{times[-1]:g} s: the times of an input file never decrease")
        times.append(t)
        lines.append(line)
    cells = tuple(tuple(row[1 + i] for _, row in rows[1:]) for i in range(len(names)))
    return InputTable(where, tuple(names), np.array(times, dtype=np.float64), cells, tuple(lines))


@dataclass(frozen=True)
class FileInputs:
    """The inputs an input file feeds (:class:`cosim.master.coupling.InputSignals`).

    ``names`` are qualified input names; ``tables[i]`` the values of ``names[i]`` at the file's
    times ``time`` [s], of the variable's type; ``continuous[i]`` whether it is interpolated
    linearly (a continuous Real) or held (discrete).
    """

    path: str
    names: tuple[str, ...]
    time: np.ndarray
    tables: tuple[np.ndarray, ...]
    continuous: tuple[bool, ...]

    def values_at(self, times: np.ndarray, after_event: bool = True) -> list[np.ndarray]:
        """The values at the master's communication points ``times`` [s], one array per name.

        ``after_event``: at a time of the file that is a jump (a repeated time, or a change of a
        discrete input), the value after it, as fmpy sets before a doStep (False: the value
        before it, as fmpy sets in initialisation mode).
        """
        times = np.asarray(times, dtype=np.float64)
        return [interpolate(self.time, table, times, discrete=not cont, after_event=after_event)
                for table, cont in zip(self.tables, self.continuous)]


    def initial_values(self, start_time: float) -> dict[str, Any]:
        """The values at ``start_time`` [s] that fmpy sets in initialisation mode (before a jump
        there), by qualified name, as Python values: the master sets them as start values."""
        return {name: values[0].item() if hasattr(values[0], "item") else values[0]
                for name, values in zip(self.names, self.values_at(np.array([start_time]), after_event=False))}


def _isclose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``math.isclose(a, b)`` elementwise (relative tolerance :data:`REL_TOL`, no absolute one)."""
    return (a == b) | (np.abs(a - b) <= REL_TOL * np.maximum(np.abs(a), np.abs(b)))


def interpolate(t: np.ndarray, values: np.ndarray, times: np.ndarray, *, discrete: bool,
                after_event: bool = True) -> np.ndarray:
    """The values of a signal given at times ``t`` [s] (nondecreasing) at the points ``times`` [s].

    fmpy's ``Input.interpolate`` (fmpy 0.3.32) for one signal, for many points at once, giving
    the same numbers: held before ``t[0]`` (at ``t[0]`` too) and after ``t[-1]``; a discrete
    signal holds the value of the row before the point (``after_event``: the last row at or
    within a relative 1e-9 of it); a continuous one at a repeated time equal to the point takes
    its first row (``after_event``: its last row), and elsewhere ``w0 * v0 + w1 * v1`` with
    ``w0 = (t1 - time) / (t1 - t0)``, ``w1 = 1 - w0``.
    """
    times = np.asarray(times, dtype=np.float64)
    n = len(t)
    if n < 2:
        return np.full(times.shape, values[0], dtype=values.dtype)
    i0 = np.searchsorted(t, times, side="left")
    out = np.empty(times.shape, dtype=values.dtype)
    first, last = i0 == 0, i0 == n
    out[first] = values[0]
    out[last] = values[-1]
    inner = ~(first | last)
    ti, ii = times[inner], i0[inner]
    if discrete:
        i = ii - 1
        if after_event:
            while True:
                nxt = np.minimum(i + 1, n - 1)
                move = (i + 1 < n) & ((t[nxt] < ti) | _isclose(ti, t[nxt]))
                if not move.any():
                    break
                i = np.where(move, i + 1, i)
        out[inner] = values[i]
        return out
    nxt = np.minimum(ii + 1, n - 1)
    event = _isclose(ti, t[ii]) & (ii < n - 1) & _isclose(t[ii], t[nxt])
    picked = ii.copy()
    if after_event:
        while True:
            nxt = np.minimum(picked + 1, n - 1)
            move = event & (picked < n - 1) & _isclose(t[picked], t[nxt])
            if not move.any():
                break
            picked = np.where(move, picked + 1, picked)
    j0, j1 = ii - 1, ii
    t0, t1 = t[j0], t[j1]
    with np.errstate(divide="ignore", invalid="ignore"):
        w0 = (t1 - ti) / (t1 - t0)
        w1 = 1 - w0
        v = w0 * values[j0] + w1 * values[j1]
    out[inner] = np.where(event, values[picked], v)
    return out
