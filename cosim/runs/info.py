"""``cosim info``: what an FMU or an experiment lets a user set, read from the model descriptions.

For an FMU (a project FMU's name or a path to any ``.fmu``): every parameter with its type,
default (the start value), unit, range and description, then its inputs and outputs. For an
experiment: each component's parameters with the value the experiment sets, or the default.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

__all__ = ["fmu_variables", "info_lines"]


def fmu_variables(path: str | Path) -> list[dict]:
    """Rows ``name, type, causality, start, unit, min, max, description`` of an FMU's variables."""
    from fmpy import read_model_description

    md = read_model_description(str(path))
    return [{"name": v.name, "type": v.type, "causality": v.causality, "start": v.start,
             "unit": v.unit or "", "min": v.min, "max": v.max, "description": v.description or ""}
            for v in md.modelVariables]


def _range(row: dict) -> str:
    if row["min"] is None and row["max"] is None:
        return ""
    return f"[{'' if row['min'] is None else row['min']}, {'' if row['max'] is None else row['max']}]"


def _table(rows: list[dict], values: dict | None = None, indent: str = "  ") -> list[str]:
    shown = []
    for r in rows:
        if values is not None and r["name"] in values:
            value = f"{values[r['name']]!r} (set)"
        else:
            value = "" if r["start"] is None else str(r["start"])
        shown.append((r["name"], r["type"], value, r["unit"], _range(r), r["description"]))
    head = ("name", "type", "value" if values is not None else "default", "unit", "range", "description")
    widths = [max([len(h)] + [len(str(row[i])) for row in shown]) for i, h in enumerate(head)]
    lines = [indent + "  ".join(f"{h:<{w}}" for h, w in zip(head[:5], widths)) + "  " + head[5]]
    lines += [indent + "  ".join(f"{str(c):<{w}}" for c, w in zip(row[:5], widths)) + "  " + row[5] for row in shown]
    return lines


def info_lines(target: str, fmu_dir: str | Path) -> list[str]:
    """The lines ``cosim info TARGET`` prints.

    Raises
    ------
    KeyError
        If ``target`` is neither an experiment, a project FMU nor an existing ``.fmu`` file.
    """
    from cosim.fmus.build import ensure_built, resolve_fmus
    from cosim.fmus.sources import FMU_SOURCES
    from cosim.systems.experiments import EXPERIMENTS, load_experiment

    if target in EXPERIMENTS or target.endswith(".toml"):
        exp = EXPERIMENTS[target] if target in EXPERIMENTS else load_experiment(target)
        paths = resolve_fmus(sorted(set(exp.fmus.values())), fmu_dir)
        lines = [f"{exp.name}: {exp.description}", f"  stop time {exp.stop_time:g} s, step {exp.step:g} s, "
                 f"{exp.algorithm}, order {', '.join(exp.order)}"]
        for comp, fmu in exp.fmus.items():
            rows = [r for r in fmu_variables(paths[fmu]) if r["causality"] == "parameter"]
            values = {k.partition(".")[2]: v for k, v in exp.parameters.items() if k.partition(".")[0] == comp}
            shown = fmu if fmu.endswith(".fmu") else f"{fmu}.fmu"
            lines += ["", f"{comp} ({shown}): set with --set {comp}.NAME=VALUE"] + _table(rows, values)
        return lines
    if target in FMU_SOURCES:
        path = ensure_built([target], fmu_dir)[target]
    elif target.endswith(".fmu") and Path(target).is_file():
        path = Path(target)
    else:
        raise KeyError(f"cosim info {target!r}: not an experiment ({', '.join(EXPERIMENTS)}, or FILE.toml), a "
                       f"project FMU ({', '.join(FMU_SOURCES)}) or an existing .fmu file")
    try:
        rows = fmu_variables(path)
    except (zipfile.BadZipFile, KeyError) as exc:      # not a zip file; no modelDescription.xml in it
        raise KeyError(f"cosim info {target!r}: not an FMU ({exc.args[0] if exc.args else exc})") from None
    lines = [f"{path}"]
    for causality in ("parameter", "input", "output"):
        chosen = [r for r in rows if r["causality"] == causality]
        if chosen:
            lines += ["", f"{causality}s:"] + _table(chosen)
    return lines
