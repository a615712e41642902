"""One result type for a co-simulation run: time plus ``Component.variable`` columns of any FMI 2.0 type."""

from __future__ import annotations

import csv
import json
import math
import queue
import signal
import sys
import threading
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

__all__ = ["Result", "CsvStream", "TYPES"]

#: the FMI 2.0 types a column may have
TYPES = ("Real", "Integer", "Enumeration", "Boolean", "String")
#: the CSVW datatype of each type's column (result.csv-metadata.json), and back
DATATYPES = {"Real": "double", "Integer": "integer", "Enumeration": "integer", "Boolean": "boolean",
             "String": "string"}
_FROM_DATATYPE = {"double": "Real", "integer": "Integer", "boolean": "Boolean", "string": "String"}

#: doubles formatted at a time when a result is written (32 MiB of them)
_BLOCK_DOUBLES = 1 << 22
#: at most this many values in a block are formatted in Python unless polars is loaded already
#: (the same bytes; importing polars costs about 0.15 s and 40 MiB)
SMALL_WRITE = 100_000


class Result:
    """Recorded time series of a run.

    Attributes
    ----------
    time : ndarray
        Sample times [s].
    names : list of str
        Column names, ``Component.variable``.
    types : list of str
        Each column's FMI type (:data:`TYPES`); default all "Real".
    data : ndarray, (len(time), len(names))
        Every column as doubles: a Real's value, an Integer's or Enumeration's number, a Boolean's
        0 or 1, a String's index in ``strings``. :meth:`column` (and ``result[name]``) gives a
        column with its type.
    strings : list of str
        The String values the String columns index.
    status : str
        "ok", "terminated by COMPONENT at t = T s: message" for a run an FMU ended (a normal
        end), or "failed at t = ...: reason" for a run that stopped part way.
    wall_time : float
        Wall-clock seconds of the run (instantiation included).
    full_rate : Result or None
        For a run that recorded fewer rows than steps: the columns its metrics judge at every
        step (:class:`cosim.master.loop.Master`'s ``judged``); None when the rows are every step.
    """

    def __init__(self, time, names: Iterable[str], data, status: str = "ok", wall_time: float = math.nan,
                 types: Sequence[str] | None = None, strings: Sequence[str] = ()):
        self.time = np.asarray(time, dtype=float)
        self.names = list(names)
        self.data = np.asarray(data, dtype=float).reshape(len(self.time), len(self.names))
        self.types = ["Real"] * len(self.names) if types is None else list(types)
        if len(self.types) != len(self.names) or not set(self.types) <= set(TYPES):
            raise ValueError(f"types {self.types!r}: give one of {', '.join(TYPES)} per column "
                             f"({len(self.names)} columns)")
        self.strings = strings if isinstance(strings, list) else list(strings)
        self.status = status
        self.wall_time = wall_time
        self.profile: dict[str, float] | None = None
        self.full_rate: "Result | None" = None
        self._index = {n: i for i, n in enumerate(self.names)}

    def column(self, name: str) -> np.ndarray:
        """A column with its type: float64 for Real, int64 for Integer and Enumeration, bool for
        Boolean, an object array of str for String (``"time"``: the times [s])."""
        if name == "time":
            return self.time
        try:
            i = self._index[name]
        except KeyError:
            raise KeyError(f"no column {name!r}: columns are time, {', '.join(self.names)}") from None
        return _typed(self.data[:, i], self.types[i], self.strings)

    __getitem__ = column

    def type_of(self, name: str) -> str:
        """The FMI type of a column ("Real" for time)."""
        return "Real" if name == "time" else self.types[self._index[name]]

    def __contains__(self, name: str) -> bool:
        return name == "time" or name in self._index

    def __len__(self) -> int:
        return len(self.time)

    def select(self, names: Iterable[str]) -> "Result":
        """A Result with only these columns (in this order), the same time, status and wall time."""
        names = [n for n in names if n != "time"]          # time is always there
        unknown = [n for n in names if n not in self._index]
        if unknown:
            raise KeyError(f"no column {', '.join(map(repr, unknown))}: columns are time, {', '.join(self.names)}")
        cols = [self._index[n] for n in names]
        out = Result(self.time, names, self.data[:, cols], status=self.status, wall_time=self.wall_time,
                     types=[self.types[i] for i in cols], strings=self.strings)
        out.profile = self.profile
        return out

    @property
    def ok(self) -> bool:
        """The run reached its stop time, or an FMU ended it (``status`` starts with "terminated by")."""
        return self.status == "ok" or self.status.startswith("terminated by ")

    @property
    def simulated_time(self) -> float:
        return float(self.time[-1] - self.time[0]) if len(self.time) else 0.0

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.simulated_time / self.wall_time if self.wall_time and self.wall_time > 0 else math.nan

    def to_csv(self, path: str | Path) -> Path:
        """Write ``time`` and every column: one header row of names, then one row per sample.

        Every Real is written in its shortest form that reads back as the same double
        (``repr``'s digits: ``0.1``, ``1e-7``, ``-0.0``, ``NaN``, ``inf``), so
        :meth:`from_csv` (or any reader that parses decimal doubles correctly) gets the
        recorded values bit for bit. An Integer or Enumeration is written as a whole number
        (``3``), a Boolean as ``true`` or ``false``, a String as its text, in double quotes
        when it holds a comma, a quote (written twice) or a line break (RFC 4180), an empty
        String as ``""``. Formatted in blocks of rows (by polars for large ones), so the memory
        taken stays about that of one block.
        """
        path = Path(path)
        names = ["time"] + self.names
        if len(set(names)) != len(names):
            raise ValueError(f"column names must be unique to be written to CSV: {names}")
        with path.open("wb") as f:
            _write_rows(f, names, self.time, self.data, range(len(self.names)), 0, len(self.time), header=True,
                        types=self.types, strings=self.strings)
        return path

    @classmethod
    def from_csv(cls, path: str | Path, status: str = "ok", types: Sequence[str] | None = None) -> "Result":
        """Read a file written by :meth:`to_csv`: bit for bit the values written, each column typed.

        The columns' types (one per column after time) are ``types`` if given, else the datatypes
        of the file's CSVW metadata (``PATH-metadata.json``, as :func:`cosim.runs.provenance.csv_metadata`
        writes it) if it is there and names the same columns, else what the values look like:
        whole numbers are an Integer, ``true``/``false`` a Boolean, other numbers a Real, anything
        else a String (a String column of numbers needs the metadata or ``types``).
        """
        import polars as pl

        path = Path(path)
        with path.open(newline="") as f:
            header = next(csv.reader(f), None)
        if not header or header[0] != "time":
            raise ValueError(f"{str(path)!r} is not a result file: its first column must be 'time', "
                             f"the header is {header!r}")
        names = header[1:]
        if types is None:
            types = _metadata_types(path, names)
        if types is None:
            text = pl.read_csv(path, infer_schema=False, empty_string_is_null=False)
            types = [_looks_like(text[n]) for n in names]
        elif len(types) != len(names):
            raise ValueError(f"{len(types)} types for the {len(names)} columns of {str(path)!r}")
        polars_type = {"Real": pl.Float64, "Integer": pl.Int64, "Enumeration": pl.Int64, "Boolean": pl.Boolean,
                       "String": pl.Utf8}
        frame = pl.read_csv(path, schema={"time": pl.Float64, **{n: polars_type[t] for n, t in zip(names, types)}},
                            infer_schema=False, empty_string_is_null=False)
        data = np.zeros((frame.height, len(names)))
        strings: list[str] = []
        codes: dict[str, int] = {}
        for j, (n, t) in enumerate(zip(names, types)):
            if t == "String":
                data[:, j] = [codes.setdefault(v, len(codes)) for v in frame[n].to_list()]
            elif frame.height:
                data[:, j] = frame[n].to_numpy()
        strings[:] = list(codes)
        time = frame["time"].to_numpy() if frame.height else np.zeros(0)
        return cls(time, names, data, status=status, types=types, strings=strings)


def _typed(values: np.ndarray, type_: str, strings: Sequence[str]) -> np.ndarray:
    """Doubles of a column (see :class:`Result`) as the values of their FMI type."""
    if type_ == "Real":
        return values
    if type_ in ("Integer", "Enumeration"):
        return values.astype(np.int64)
    if type_ == "Boolean":
        return values != 0
    return np.array([strings[int(c)] for c in values], dtype=object)


def _metadata_types(path: Path, names: Sequence[str]) -> list[str] | None:
    """The column types of ``path``'s CSVW metadata file, or None if it is missing or for other columns."""
    meta = path.with_name(path.name + "-metadata.json")
    try:
        columns = json.loads(meta.read_text())["tableSchema"]["columns"]
        if [c["name"] for c in columns] != ["time", *names]:
            return None
        return [_FROM_DATATYPE[c["datatype"]] for c in columns[1:]]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _looks_like(column) -> str:
    """The type of a CSV column (polars strings) written by :meth:`Result.to_csv`, from its values."""
    if column.len() == 0:
        return "Real"
    if column.str.contains(r"^[+-]?[0-9]+$").all():
        return "Integer"
    if column.is_in(["true", "false"]).all():
        return "Boolean"
    if column.str.contains(r"^(?i)[+-]?([0-9]+\.?[0-9]*([eE][+-]?[0-9]+)?|\.[0-9]+([eE][+-]?[0-9]+)?|nan|inf)$").all():
        return "Real"
    return "String"


def _series(name: str, values: np.ndarray, type_: str, strings: Sequence[str]):
    """A polars column of a result's values (doubles, see :class:`Result`) written as ``type_``."""
    pl = _polars()

    if type_ == "Real":
        return pl.Series(name, np.ascontiguousarray(values))
    if type_ == "String":
        return pl.Series(name, [strings[int(c)] for c in values], dtype=pl.Utf8)
    return pl.Series(name, _typed(values, type_, strings))


def _write_rows(f, names: Sequence[str], time, data, columns, r0: int, r1: int, header: bool,
                types: Sequence[str] | None = None, strings: Sequence[str] = ()) -> None:
    """Rows ``r0 .. r1 - 1`` of ``time`` and ``data[:, columns]`` as CSV into the binary file ``f``
    (the header ``names`` first if ``header``), in blocks of rows; with no rows, the header alone.
    ``types[i]`` is the type of ``data[:, i]`` (default all Real). Formatted by polars if it is
    loaded, or for a block of more than :data:`SMALL_WRITE` values in the main thread; else in
    Python (:func:`_python_rows`, the same bytes)."""
    block = max(1, _BLOCK_DOUBLES // len(names))             # rows per block
    for start in range(r0, max(r0 + 1, r1), block):
        stop = min(start + block, r1)
        first = header and start == r0
        if "polars" not in sys.modules and ((stop - start) * len(names) <= SMALL_WRITE
                                            or threading.current_thread() is not threading.main_thread()):
            f.write(_python_rows(names, time, data, columns, start, stop, first, types, strings))
            continue
        pl = _polars()
        frame = pl.DataFrame([pl.Series(names[0], time[start:stop])]
                             + [_series(n, data[start:stop, j], "Real" if types is None else types[j], strings)
                                for n, j in zip(names[1:], columns)])
        frame.write_csv(f, include_header=first, line_terminator="\n")


def _polars():
    """polars, imported; in the main thread, Python's signal handlers are put back in front of the
    SIGINT hook polars installs when first imported (it aborts its writing with KeyboardInterrupt)."""
    if "polars" in sys.modules or threading.current_thread() is not threading.main_thread():
        import polars
        return polars
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    import polars
    for sig, handler in handlers.items():
        if handler is not None:
            signal.signal(sig, handler)
    return polars


def _real_text(x: float) -> str:
    """A double as polars writes it: ``repr``'s shortest digits, positional from 1e-5 to below 1e16,
    else ``1e-7`` / ``1e+20``; ``NaN``, ``inf``, ``-inf``."""
    if x != x:
        return "NaN"
    text = repr(x)
    mantissa, e, exponent = text.partition("e")
    if not e:
        return text
    n = int(exponent)
    if n == -5:                                   # repr: 1e-05, polars: 0.00001
        sign, digits = ("-", mantissa[1:]) if mantissa.startswith("-") else ("", mantissa)
        return f"{sign}0.0000{digits.replace('.', '')}"
    return f"{mantissa}e{'+' if n > 0 else '-'}{abs(n)}"


def _quoted(text: str) -> str:
    """A CSV field as polars writes it: in double quotes (a quote written twice) when it is empty or
    holds a comma, a quote or a line break."""
    if text == "" or any(c in text for c in ',"\n\r'):
        return '"' + text.replace('"', '""') + '"'
    return text


def _python_rows(names, time, data, columns, r0: int, r1: int, header: bool, types, strings) -> bytes:
    """Rows ``r0 .. r1 - 1`` as :func:`_write_rows` writes them, formatted in Python."""
    cells = [[_real_text(t) for t in time[r0:r1].tolist()]]
    for j in columns:
        values = data[r0:r1, j]
        type_ = "Real" if types is None else types[j]
        if type_ == "Real":
            cells.append([_real_text(v) for v in values.tolist()])
        elif type_ in ("Integer", "Enumeration"):
            cells.append([str(v) for v in values.astype(np.int64).tolist()])
        elif type_ == "Boolean":
            cells.append(["true" if v != 0 else "false" for v in values.tolist()])
        else:
            cells.append([_quoted(strings[int(c)]) for c in values.tolist()])
    lines = [",".join(row) + "\n" for row in zip(*cells)]
    if header:
        lines.insert(0, ",".join(_quoted(n) for n in names) + "\n")
    return "".join(lines).encode()


class CsvStream:
    """``result.csv`` written while the run goes on: the bytes :meth:`Result.to_csv` writes.

    The master hands it the rows it has recorded (:meth:`rows`, its ``on_rows`` callback) and a
    thread of its own formats them into ``path`` (polars formats without holding the GIL, so the
    writing overlaps the stepping on another core). ``names`` are the columns written, ``time``
    first; ``columns`` their indices in the recorded data (default: all, in order); ``types`` the
    FMI types of the recorded data's columns (default all Real) and ``strings`` the String values
    they index (the master's list, which grows during the run: see :class:`Result`).
    :meth:`close` waits for the rows handed in and says how many are in the file.
    """

    def __init__(self, path: str | Path, names: Sequence[str], columns: Sequence[int] | None = None,
                 types: Sequence[str] | None = None, strings: Sequence[str] = ()):
        self.path = Path(path)
        self.names = list(names)
        if len(set(self.names)) != len(self.names) or not self.names or self.names[0] != "time":
            raise ValueError(f"a result file's columns are time and unique names: {self.names}")
        self.columns = list(range(len(self.names) - 1)) if columns is None else list(columns)
        self.types, self.strings = (None if types is None else list(types)), strings
        self._file = self.path.open("wb")
        self._rows = 0                          # rows handed to the thread
        self._error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._work, name=f"csv {self.path.name}", daemon=True)
        self._thread.start()

    def rows(self, time, data, r0: int, r1: int) -> None:
        """Rows ``r0 .. r1 - 1`` of the recording (``time`` [s] and ``data``, rows already final) are
        recorded: write them after the ones before. Never raises: an error shows at :meth:`close`."""
        if r0 != self._rows or r1 <= r0:
            if r1 > r0 and self._error is None:
                self._error = ValueError(f"rows {r0}..{r1} handed in after {self._rows} rows")
            return
        self._rows = r1
        self._queue.put((time, data, r0, r1))

    def _work(self) -> None:
        header = True
        while True:
            item = self._queue.get()
            if item is None:
                break
            if self._error is not None:
                continue
            try:
                _write_rows(self._file, self.names, *item[:2], self.columns, *item[2:], header=header,
                            types=self.types, strings=self.strings)
                header = False
            except BaseException as exc:        # kept for close(): a thread has nobody to raise to
                self._error = exc
        try:
            if header and self._error is None:   # no rows: the header alone, as to_csv writes it
                _write_rows(self._file, self.names, np.zeros(0), np.zeros((0, len(self.columns))),
                            range(len(self.columns)), 0, 0, header=True)
        except BaseException as exc:
            self._error = exc

    def close(self) -> int:
        """Wait for the thread; the number of rows in the file. Raises what went wrong writing it."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self._file.close()
        if self._error is not None:
            raise self._error
        return self._rows
