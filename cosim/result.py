"""One result type for a co-simulation run: time plus ``Component.variable`` columns."""

from __future__ import annotations

import csv
import math
import queue
import threading
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

__all__ = ["Result", "CsvStream"]

#: doubles formatted at a time when a result is written (32 MiB of them)
_BLOCK_DOUBLES = 1 << 22


class Result:
    """Recorded time series of a run.

    Attributes
    ----------
    time : ndarray
        Sample times [s].
    names : list of str
        Column names, ``Component.variable``.
    data : ndarray, (len(time), len(names))
    status : str
        "ok", or "failed at t = ...: reason" for a run that stopped part way.
    wall_time : float
        Wall-clock seconds of the run (instantiation included).
    """

    def __init__(self, time, names: Iterable[str], data, status: str = "ok", wall_time: float = math.nan):
        self.time = np.asarray(time, dtype=float)
        self.names = list(names)
        self.data = np.asarray(data, dtype=float).reshape(len(self.time), len(self.names))
        self.status = status
        self.wall_time = wall_time
        self.profile: dict[str, float] | None = None
        self._index = {n: i for i, n in enumerate(self.names)}

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time":
            return self.time
        try:
            return self.data[:, self._index[name]]
        except KeyError:
            raise KeyError(f"no column {name!r}: columns are time, {', '.join(self.names)}") from None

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
        out = Result(self.time, names, self.data[:, cols], status=self.status, wall_time=self.wall_time)
        out.profile = self.profile
        return out

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def simulated_time(self) -> float:
        return float(self.time[-1] - self.time[0]) if len(self.time) else 0.0

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.simulated_time / self.wall_time if self.wall_time and self.wall_time > 0 else math.nan

    def to_csv(self, path: str | Path) -> Path:
        """Write ``time`` and every column: one header row of names, then one row per sample.

        Every number is written in its shortest form that reads back as the same double
        (``repr``'s digits: ``0.1``, ``1e-7``, ``-0.0``, ``NaN``, ``inf``), so
        :meth:`from_csv` (or any reader that parses decimal doubles correctly) gets the
        recorded values bit for bit. Formatted by polars, in blocks of rows, so the memory
        taken stays about that of one block.
        """
        path = Path(path)
        names = ["time"] + self.names
        if len(set(names)) != len(names):
            raise ValueError(f"column names must be unique to be written to CSV: {names}")
        with path.open("wb") as f:
            _write_rows(f, names, self.time, self.data, range(len(self.names)), 0, len(self.time), header=True)
        return path

    @classmethod
    def from_csv(cls, path: str | Path, status: str = "ok") -> "Result":
        """Read a file written by :meth:`to_csv` (bit for bit the values written)."""
        import polars as pl

        path = Path(path)
        with path.open(newline="") as f:
            header = next(csv.reader(f), None)
        if not header or header[0] != "time":
            raise ValueError(f"{str(path)!r} is not a result file: its first column must be 'time', "
                             f"the header is {header!r}")
        frame = pl.read_csv(path, schema={n: pl.Float64 for n in header}, infer_schema=False)
        values = frame.to_numpy() if frame.height else np.zeros((0, len(header)))
        return cls(values[:, 0], header[1:], values[:, 1:], status=status)


def _write_rows(f, names: Sequence[str], time, data, columns, r0: int, r1: int, header: bool) -> None:
    """Rows ``r0 .. r1 - 1`` of ``time`` and ``data[:, columns]`` as CSV into the binary file ``f``
    (the header ``names`` first if ``header``), formatted by polars in blocks of rows; with no
    rows, the header alone."""
    import polars as pl

    block = max(1, _BLOCK_DOUBLES // len(names))             # rows per block
    for start in range(r0, max(r0 + 1, r1), block):
        stop = min(start + block, r1)
        frame = pl.DataFrame([pl.Series(names[0], time[start:stop])]
                             + [pl.Series(n, np.ascontiguousarray(data[start:stop, j]))
                                for n, j in zip(names[1:], columns)])
        frame.write_csv(f, include_header=header and start == r0, line_terminator="\n")


class CsvStream:
    """``result.csv`` written while the run goes on: the bytes :meth:`Result.to_csv` writes.

    The master hands it the rows it has recorded (:meth:`rows`, its ``on_rows`` callback) and a
    thread of its own formats them into ``path`` (polars formats without holding the GIL, so the
    writing overlaps the stepping on another core). ``names`` are the columns written, ``time``
    first; ``columns`` their indices in the recorded data (default: all, in order).
    :meth:`close` waits for the rows handed in and says how many are in the file.
    """

    def __init__(self, path: str | Path, names: Sequence[str], columns: Sequence[int] | None = None):
        self.path = Path(path)
        self.names = list(names)
        if len(set(self.names)) != len(self.names) or not self.names or self.names[0] != "time":
            raise ValueError(f"a result file's columns are time and unique names: {self.names}")
        self.columns = list(range(len(self.names) - 1)) if columns is None else list(columns)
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
                _write_rows(self._file, self.names, *item[:2], self.columns, *item[2:], header=header)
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
