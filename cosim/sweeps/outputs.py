"""What a sweep writes into its folder: its table, its runs' folders, the list of its figures.

One row per point (:func:`sweep_rows`), ordered by point index, so the same points (the same
grid, or the same ``--sample`` specs, ``--samples`` and ``--seed``) give the same table; only
``wall_s`` (the run's wall time) differs between repetitions. ``cosim sweep`` writes each row to
``sweep.csv`` as its run finishes (:class:`RowWriter`), so an interrupted sweep keeps the rows it
has; the finished sweep rewrites the file in order (:func:`write_table`, with ``sweep.md``).
With ``--keep-results`` each run's folder is ``runs/NNNN`` (:func:`run_folder_name`). A sweep into
a folder first removes what an earlier one wrote beside its table (:func:`clear_outputs`): its
``runs/`` and the figures its :data:`SWEEP_MARKER` lists.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
from pathlib import Path
from typing import Iterable, Sequence

from cosim.files import replaced
from cosim.sweeps.points import SweepError
from cosim.sweeps.tasks import TaskResult

__all__ = ["sweep_rows", "RowWriter", "write_table", "markdown_table", "run_folder_name", "clear_runs",
           "clear_outputs", "SWEEP_MARKER", "write_marker"]


def run_folder_name(index: int, count: int) -> str:
    """The folder of run ``index`` of ``count`` under a sweep's ``runs/``: its number, zero-padded to
    at least 4 digits (``0007``), so the folders sort in the table's order."""
    return f"{index:0{max(4, len(str(count - 1)))}d}"


def clear_runs(runs: str | os.PathLike) -> None:
    """Remove the run folders an earlier sweep wrote into ``runs`` (``NNNN/``, each a run's folder
    :func:`cosim.runs.runner.check_replaceable` accepts) and what killed runs left beside them, then
    ``runs`` itself; SweepError, before anything is removed, if it holds anything else."""
    import re
    import shutil

    from cosim.runs.runner import OutputError, check_replaceable

    runs = Path(runs)
    if not os.path.lexists(runs):
        return
    if not runs.is_dir() or runs.is_symlink():
        raise SweepError(f"{str(runs)!r} is not a folder of run folders: a sweep writes its runs there "
                         "(--keep-results): move it away, or give another --out")
    folders, leftovers = [], []
    for entry in sorted(os.scandir(runs), key=lambda e: e.name):
        if entry.is_dir(follow_symlinks=False) and entry.name.isdigit():
            try:
                check_replaceable(entry.path)
            except OutputError as exc:
                raise SweepError(f"{str(runs)!r} holds {entry.name}/, which is no sweep's run folder ({exc})") from None
            folders.append(entry.path)
        elif re.fullmatch(r"\.\d+\.(lock|(partial|old)-\d+-.*|result-\d+\.csv)", entry.name):
            leftovers.append(entry)
        else:
            raise SweepError(f"{str(runs)!r} holds {entry.name}, which no sweep wrote: a sweep replaces its "
                             "runs/ folder whole, so move that away, or give another --out")
    for path in folders:
        shutil.rmtree(path)
    for entry in leftovers:
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(entry.path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
    with contextlib.suppress(OSError):
        runs.rmdir()


#: the file a sweep writes into its folder: the figures it drew there (JSON), removed by the next sweep
SWEEP_MARKER = ".cosim-sweep.json"


def clear_outputs(out: str | os.PathLike) -> None:
    """Remove what an earlier sweep into ``out`` wrote beside its table: the figures its
    :data:`SWEEP_MARKER` lists and its ``runs/`` (:func:`clear_runs`), so the folder describes one
    sweep. SweepError, before anything is removed, if ``runs/`` holds files no sweep wrote."""
    import json

    out = Path(out)
    clear_runs(out / "runs")
    marker = out / SWEEP_MARKER
    try:
        listed = json.loads(marker.read_text(encoding="utf-8")).get("figures", [])
    except (OSError, ValueError, AttributeError):
        listed = []
    for name in listed if isinstance(listed, list) else []:
        if isinstance(name, str) and name.endswith(".png") and "/" not in name and os.sep not in name:
            with contextlib.suppress(OSError):
                os.unlink(out / name)
    with contextlib.suppress(OSError):
        marker.unlink()


def write_marker(out: str | os.PathLike, figures: Iterable[str | os.PathLike]) -> None:
    """:data:`SWEEP_MARKER` in ``out``, listing the figures (file names) the sweep drew there."""
    import json

    with replaced(Path(out) / SWEEP_MARKER) as f:
        f.write(json.dumps({"written_by": "cosim sweep", "figures": sorted(Path(p).name for p in figures)},
                           indent=1) + "\n")


def sweep_rows(points: Sequence[dict], results: Sequence[TaskResult], first: int = 0) -> list[dict]:
    """Table rows: ``run``, the point's overrides, ``status``, ``error``, ``wall_s``, the metrics.

    ``first`` is the run number of the first point.
    """
    rows = []
    for i, (p, r) in enumerate(zip(points, results), start=first):
        row = {"run": i, **p, "status": r.status, "error": r.error or "", "wall_s": r.wall_s}
        row.update(r.metrics)
        rows.append(row)
    return rows


class RowWriter:
    """A CSV file of sweep rows written as they come: each row appended (and on disk, not in a
    buffer) when it arrives; the file rewritten, atomically, when a row brings new columns."""

    def __init__(self, path: str | os.PathLike, columns: Sequence[str]):
        self.path = Path(path)
        self.columns = list(columns)
        self.rows: list[dict] = []
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rewrite()

    def add(self, row: dict) -> None:
        self.rows.append(row)
        new = [k for k in row if k not in self.columns]
        if new:
            self.columns += new
            self._rewrite()
            return
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow(_csv_cells(row, self.columns))

    def _rewrite(self) -> None:
        _write_csv(self.path, self.rows, self.columns)


def _columns(rows: Sequence[dict]) -> list[str]:
    cols: list[str] = []
    for row in rows:
        for k in row:
            if k not in cols:
                cols.append(k)
    return cols


def _cell(value, fmt: str = "{:.4g}") -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return fmt.format(value) if math.isfinite(value) else str(value)
    return str(value)


def _csv_cells(row: dict, cols: Sequence[str]) -> list[str]:
    return [repr(row[c]) if isinstance(row.get(c), float) else _cell(row.get(c, "")) for c in cols]


def _write_csv(path: Path, rows: Sequence[dict], cols: Sequence[str]) -> None:
    with replaced(path, newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for row in rows:
            w.writerow(_csv_cells(row, cols))


def write_table(rows: Sequence[dict], out: str | os.PathLike, stem: str = "sweep",
                title: str | None = None) -> dict[str, Path]:
    """``STEM.csv`` (full precision) and ``STEM.md`` (4 significant digits) into ``out``, each
    written beside and renamed into place (a file there is replaced whole or not at all)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cols = _columns(rows)
    csv_path = out / f"{stem}.csv"
    _write_csv(csv_path, rows, cols)
    md_path = out / f"{stem}.md"
    with replaced(md_path) as f:
        f.write((f"# {title}\n\n" if title else "") + markdown_table(rows, cols) + "\n")
    return {"csv": csv_path, "md": md_path}


def markdown_table(rows: Sequence[dict], cols: Sequence[str] | None = None, fmt: str = "{:.4g}") -> str:
    """A Markdown table of ``rows`` (``|`` in cells escaped)."""
    cols = list(cols or _columns(rows))
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in rows:
        cells = [_cell(row.get(c, ""), fmt).replace("|", "\\|").replace("\n", " ") for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
