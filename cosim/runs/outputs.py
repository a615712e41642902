"""Writing a run's files: result.csv, its metadata, the figures and metrics.json (:func:`write_outputs`).

:func:`write_outputs` writes ``result.csv``, its metadata, the figures
and ``metrics.json`` (strict JSON, :func:`cosim.analysis.metrics.json_safe`; written after the
figures, so it says which were drawn and why one was not) into a temporary folder beside
the target (``.NAME.partial-PID-...``, same file system) and swaps it into place in one
rename (:mod:`cosim.runs.folders`); the old folder is then removed. A figure
that cannot be drawn never costs the run: the other files are written, the reason is
in ``metrics.json`` and :attr:`Run.figures`.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable

from cosim.analysis.metrics import json_safe
from cosim.runs.folders import _swap_into_place, _target, _write_marker, check_replaceable
from cosim.runs.provenance import csv_metadata
from cosim.runs.run import Run

__all__ = ["write_outputs", "typed_parameters"]


def write_outputs(run: Run, out: Path | str, plot: bool = False,
                  draw: Callable[[Run, Path], dict[str, Path]] | None = None) -> dict[str, Path]:
    """``result.csv``, its metadata, ``metrics.json`` and, with ``plot``, the figures (PNG) into ``out``.

    Everything is written into a temporary folder beside ``out`` and swapped into place
    at once: ``out`` then holds exactly this run's files (no figure of an earlier run),
    and a write that fails part way leaves ``out`` as it was. Where ``out`` cannot be
    renamed (a mount point), its files are replaced one by one, each atomically.
    ``draw(run, folder)`` draws the figures (default :func:`cosim.analysis.figures.draw_figures`); a
    figure that cannot be drawn is no error: the run's other files are written, and
    ``run.figures`` (and ``metrics.json``'s ``figures``) gives the reason. Returns the files
    written, by kind. Raises :class:`~cosim.runs.folders.OutputError` if ``out`` holds files that no run wrote.
    """
    out = _target(out)
    check_replaceable(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-{os.getpid()}-", dir=out.parent))
    try:
        files = _write_files(run, stage, plot, draw)
        _swap_into_place(stage, out)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
    return {kind: out / path.name for kind, path in files.items()}


def _write_files(run: Run, out: Path, plot: bool, draw) -> dict[str, Path]:
    written = run.result if run.output_variables is None else run.result.select(run.output_variables)
    if run.csv_file is not None and run.csv_file.is_file():     # streamed during the run: moved, not rewritten
        shutil.move(run.csv_file, out / "result.csv")
        run.csv_file = None
        files = {"result": out / "result.csv"}
    else:
        files = {"result": written.to_csv(out / "result.csv")}
    meta = out / "result.csv-metadata.json"
    meta.write_text(json.dumps(csv_metadata("result.csv", run.columns, written.names), indent=2) + "\n")
    files["columns"] = meta
    if plot:
        figures = _draw_figures(run, out, draw)
        files.update(figures)
    summary = {
        "experiment": run.experiment.name,
        "status": run.status,
        "start_time": float(run.result.time[0]) if len(run.result) else None,
        "stop_time": run.experiment.stop_time,
        "step": run.experiment.step,
        "algorithm": run.experiment.algorithm,
        "parameters": typed_parameters(run),
        "wall_time_s": run.result.wall_time,
        "real_time_factor": run.result.real_time_factor,
        "metrics": json_safe(run.metrics, run.reasons),
        "metrics_rate": {"step": run.experiment.step, "every": 1},   # judged at every step (Run.judged)
        "python": platform.python_version(),
        "provenance": run.provenance,
    }
    if plot:
        summary["figures"] = run.figures
    summary = json_safe(summary, {"wall_time_s": "the wall time of the run was not measured",
                                  "real_time_factor": "no simulated time or no measured wall time"})
    path = out / "metrics.json"
    path.write_text(json.dumps(summary, indent=2, allow_nan=False, default=_json_default) + "\n")
    files["metrics"] = path
    _write_marker(out, run.experiment.name, [p.name for p in files.values()])
    return files


def _draw_figures(run: Run, out: Path, draw) -> dict[str, Path]:
    """The figures drawn into ``out``, by kind; ``run.figures`` says which, or why none.

    Any failure of the drawing (a column the figures read is missing, a figure kind that
    does not fit the system) leaves no figure and gives the reason; nothing else is lost.
    """
    before = {p.name for p in out.iterdir()}
    reason, drawn = None, {}
    if len(run.result) < 2:
        reason = f"the run recorded {len(run.result)} row{'s' if len(run.result) != 1 else ''}: nothing to draw"
    elif not _plain_file_name(run.experiment.name):
        reason = (f"the experiment's name {run.experiment.name!r} is not a plain file name, which the "
                  "figures' file names start with")
    else:
        if draw is None:
            from cosim.analysis.figures import draw_figures as draw
        try:
            drawn = dict(draw(run, out))
        except Exception as exc:               # noqa: BLE001 - any failure: one reason, the run kept
            reason = _figure_failure(exc, run.experiment.figures)
            drawn = {}
        else:
            stray = [p for p in drawn.values() if Path(p).parent.resolve() != out.resolve()]
            if stray:
                reason = f"a figure would be written outside the output folder ({stray[0]}): none kept"
                drawn = {}
            elif not drawn:
                reason = ("the experiment has nothing to draw: no channels, controls or weights "
                          f"(figures = {run.experiment.figures!r})")
    if reason is not None:                      # no half set of figures
        for p in out.iterdir():
            if p.name not in before and p.name.endswith(".png"):
                with contextlib.suppress(OSError):
                    p.unlink()
    files = {kind: out / Path(p).name for kind, p in drawn.items()}
    run.figures = {"files": sorted(p.name for p in files.values()), "error": reason}
    return files


def _figure_failure(exc: Exception, kind: str) -> str:
    """Why the figures could not be drawn, in one line."""
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    missing = re.match(r"no column ('[^']*')", text)
    if missing:
        return (f"the {kind} figures read the column {missing.group(1)}, which this run did not record "
                f"(figures = {kind!r} of the experiment)")
    return f"{type(exc).__name__}: {text}".splitlines()[0]


def _plain_file_name(name: str) -> bool:
    return bool(name) and not name.startswith(".") and os.sep not in name and "\0" not in name \
        and name not in (".", "..") and len(name) <= 200


def typed_parameters(run: Run) -> dict[str, Any]:
    """The experiment's parameter values as the FMUs got them (``--set`` strings converted to the
    variable's type: ``"10"`` -> 10.0 for a Real); a value given by name (a Trajectory shape) keeps it."""
    out = {}
    for qname, value in run.experiment.parameters.items():
        typed = run.parameters_set.get(qname, value)
        out[qname] = value if isinstance(value, str) and not isinstance(typed, str) and not _numeric(value) \
            else typed
    return out


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return text.strip().lower() in ("true", "false")
    return True


def _json_default(x):
    if hasattr(x, "item"):                            # a numpy scalar
        return x.item()
    raise TypeError(f"cannot write {x!r} to JSON")
