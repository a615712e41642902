"""One result type for a co-simulation run: time plus ``Component.variable`` columns."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Iterable

import numpy as np

__all__ = ["Result"]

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
        import polars as pl

        path = Path(path)
        names = ["time"] + self.names
        if len(set(names)) != len(names):
            raise ValueError(f"column names must be unique to be written to CSV: {names}")
        block = max(1, _BLOCK_DOUBLES // len(names))         # rows per block
        with path.open("wb") as f:
            for start in range(0, max(1, len(self.time)), block):
                stop = start + block
                frame = pl.DataFrame([pl.Series("time", self.time[start:stop])]
                                     + [pl.Series(n, np.ascontiguousarray(self.data[start:stop, i]))
                                        for i, n in enumerate(self.names)])
                frame.write_csv(f, include_header=start == 0, line_terminator="\n")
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
