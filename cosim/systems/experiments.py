"""The experiments, as data: which FMUs, parameters, connections, references, stop time.

An :class:`Experiment` names its components (component name -> FMU name), the
connections, the parameter values, the time grid and coupling, what to record
and how to judge it (:mod:`cosim.analysis.metrics`) and draw it (:mod:`cosim.analysis.figures`).
``--set COMPONENT.NAME=VALUE`` overrides any parameter.

A Trajectory's ``shape`` is given here by name (``"sigmoid"``, ``"pulse"``, ``"sine"``); it is an
Integer parameter of the FMU, and the master, the other hosts and the SSP export give it the
integer (0, 1, 2; :data:`cosim.master.variables.VALUE_NAMES`).
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from collections.abc import Mapping
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:                                                    # pragma: no cover - Python 3.10
    import tomli as tomllib

from cosim.errors import ExperimentFileError, shown

__all__ = ["Channel", "StepSpec", "Experiment", "EXPERIMENTS", "PIEZO_HOLD", "BUILT_IN_DIR", "ExperimentFileError",
           "experiment_from_dict", "load_experiment", "get_experiment", "name_problem", "component_name_problem",
           "experiment_from_fmu", "fmpy_auto_step", "load_ssp"]

#: an experiment's name is a plain file name: it names the output folder (results/NAME, sweep-NAME)
#: and the figures (NAME-tracking.png); ``+`` joins a swapped controller's name (belt-sigmoid+pid)
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]*")
NAME_MAX = 100


def name_problem(name) -> str | None:
    """What makes ``name`` no plain experiment name (it would be a path, or no file name), else None."""
    if not isinstance(name, str):
        return f"{shown(name)} must be a string"
    if not _PLAIN_NAME.fullmatch(name) or len(name) > NAME_MAX:
        return (f"{shown(name)} is not a plain file name: give 1 to {NAME_MAX} letters, digits, '_', '.', '-' or '+', "
                "not starting with '.', '-' or '+' (it names the output folder and the figures)")
    return None


def component_name_problem(name) -> str | None:
    """What makes ``name`` no component name (it names columns ``NAME.variable`` and ``NAME.ssv``), else None."""
    if not isinstance(name, str) or not name:
        return f"{shown(name)} is no component name: give a non-empty name"
    bad = [c for c in name if c in "/\\." or ord(c) < 32 or ord(c) == 127]
    if bad:
        return (f"{shown(name)} is no component name: it holds {bad[0]!r}; give a name without '/', '\\', '.' "
                "or control characters (it names the columns NAME.variable and the file NAME.ssv)")
    if len(name) > NAME_MAX:
        return f"{shown(name)} is no component name: give at most {NAME_MAX} characters"
    return None


@dataclass(frozen=True)
class Channel:
    """A tracked signal: metrics ``{label}_rms``, ``{label}_max``, ``{label}_ss`` of ``reference - output``."""

    label: str
    reference: str
    output: str
    unit: str


@dataclass(frozen=True)
class StepSpec:
    """A pulse reference judged as a step response from t_on to t_off [s] of height amplitude.

    The reaching of the sliding line is judged on the true state: ``sigma_true = (rate_reference -
    rate_output) + C (reference - output)`` of the first channel, with C the value of the
    parameter ``C_parameter`` when the experiment sets it, else ``C`` [1/s]. ``sigma`` is the
    controller's own (measured, quantised) sigma column, reported beside it.
    """

    t_on: float
    t_off: float
    amplitude: float
    sigma: str
    rate_reference: str = ""
    rate_output: str = ""
    C: float = 0.0
    C_parameter: str = ""

    def __post_init__(self):
        if bool(self.rate_reference) != bool(self.rate_output):
            raise ValueError("StepSpec: rate_reference and rate_output go together (both column names, or "
                             f"neither to judge the controller's sigma), got {self.rate_reference!r}, "
                             f"{self.rate_output!r}")

    def sliding_C(self, parameters: dict[str, Any]) -> float:
        """C [1/s] of the judged sliding line in an experiment with these parameters."""
        return float(parameters.get(self.C_parameter, self.C)) if self.C_parameter else float(self.C)


@dataclass(frozen=True)
class Experiment:
    """A complete co-simulation setup.

    ``order`` is the Gauss-Seidel stepping order. The experiments here step the
    sampled controller first, then the plant, then the reference: the controller
    samples y_ref(t_k) and y(t_k) together, the plant integrates with u(t_k) over
    [t_k, t_k+1] (no added delay), and the reference, a function of time only, is
    advanced last so the controller never sees y_ref(t_k+1) beside y(t_k).
    """

    name: str
    description: str
    fmus: dict[str, str]
    connections: tuple[tuple, ...]             # (source, destination[, transform]): cosim.master.coupling
    parameters: dict[str, Any]
    stop_time: float
    order: tuple[str, ...]
    channels: tuple[Channel, ...]
    controls: tuple[tuple[str, str], ...]      # (label, column)
    weights: tuple[tuple[str, str], ...]       # (label, column)
    figures: str
    step: float = 1e-4
    algorithm: str = "gauss-seidel"
    t_metrics: float = 0.0                     # metrics from this time on (after a hold phase)
    step_response: StepSpec | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    source: str = "built-in"                   # where the experiment came from: "built-in" or a file
    start_time: float = 0.0                    # s

    def __post_init__(self):
        problem = name_problem(self.name)
        if problem:
            raise ValueError(f"experiment name {problem}")
        for comp in self.fmus:
            problem = component_name_problem(comp)
            if problem:
                raise ValueError(f"experiment {self.name}: component {problem}")

    def with_parameters(self, overrides: dict[str, Any]) -> "Experiment":
        """A copy with some parameters overridden (names are checked by the master)."""
        return replace(self, parameters={**self.parameters, **overrides})


# --- experiment files ------------------------------------------------------------------------
#: where the built-in experiments' files are (shipped in the package)
BUILT_IN_DIR = Path(__file__).resolve().parent / "experiment_files"

_TOP_KEYS = {"name": str, "description": str, "start_time": (int, float), "stop_time": (int, float),
             "step": (int, float),
             "algorithm": str, "order": list, "t_metrics": (int, float), "figures": str,
             "components": dict, "connections": list, "parameters": dict, "channels": list,
             "controls": dict, "weights": dict, "step_response": dict}
_REQUIRED = ("stop_time", "components")
_CHANNEL_KEYS = ("label", "reference", "output", "unit")
_STEP_KEYS = {"t_on": (int, float), "t_off": (int, float), "amplitude": (int, float), "sigma": str,
              "rate_reference": str, "rate_output": str, "C": (int, float), "C_parameter": str}
_TYPE_NAMES = {str: "a string", list: "an array", dict: "a table", (int, float): "a number"}


def _finite(value) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:                                # an int beyond a double's range
        return False


def _check(where: str, key: str, value, kind) -> None:
    if kind == (int, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok and not _finite(value):
            raise ExperimentFileError(f"{where}: {key} = {shown(value)} must be a finite number "
                                      "(at most about 1.8e308 in size)")
    else:
        ok = isinstance(value, kind)
    if not ok:
        raise ExperimentFileError(f"{where}: {key} = {shown(value)} must be {_TYPE_NAMES[kind]}")


def _fmu_value(where: str, comp: str, value, base: Path | None) -> str:
    """A project FMU's name as it is, or a path made absolute (relative to the file's folder)."""
    _check(where, f"components.{comp}", value, str)
    from cosim.fmus.sources import FMU_SOURCES, is_source_spec, source_from_spec
    if value in FMU_SOURCES:
        return value
    if "\0" in value or not value.strip():
        raise ExperimentFileError(f"{where}: components.{comp} = {shown(value)} is no file name: give a project "
                                  f"FMU ({', '.join(FMU_SOURCES)}) or the path of an .fmu file, or PATH.py:CLASS")
    if is_source_spec(value):                  # an FMU class of one's own, built when stale (cosim build-fmu)
        try:
            source = source_from_spec(value, base)
        except ValueError as exc:
            raise ExperimentFileError(f"{where}: components.{comp} = {exc}") from None
        return f"{source.root / source.script}:{source.name}"
    path = Path(value).expanduser()
    if not path.is_absolute() and base is not None:
        path = base / path
    if path.suffix != ".fmu":
        raise ExperimentFileError(f"{where}: components.{comp} = {shown(value)} is neither a project FMU "
                                  f"({', '.join(FMU_SOURCES)}), nor the path of an .fmu file, nor an FMU "
                                  "class to build (PATH.py:CLASS)")
    return str(path.resolve())


def _flat_parameters(where: str, table: dict) -> dict[str, Any]:
    """``{"C.x": v}`` from a table of ``"C.x" = v`` entries and/or ``[parameters.C]`` sub-tables."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        items = [(f"{key}.{k}", v) for k, v in value.items()] if isinstance(value, dict) else [(key, value)]
        for qname, v in items:
            if isinstance(v, (dict, list)) or "." not in qname:
                raise ExperimentFileError(f"{where}: parameters.{qname} must be a value, given as "
                                          f"'COMPONENT.NAME = value' or under [parameters.COMPONENT]")
            if qname in out:
                raise ExperimentFileError(f"{where}: parameter {qname} is given twice")
            out[qname] = v
    return out


def experiment_from_dict(data: dict[str, Any], *, where: str = "experiment", base: Path | None = None,
                         source: str = "built-in", default_name: str = "experiment") -> Experiment:
    """An :class:`Experiment` from the experiment-file schema (docs/reference/experiment-files.md).

    ``base`` is the folder relative FMU paths are taken from; ``where`` names the file in errors.
    """
    unknown = [k for k in data if k not in _TOP_KEYS]
    if unknown:
        raise ExperimentFileError(f"{where}: unknown key {unknown[0]!r}: the keys are {', '.join(_TOP_KEYS)}")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise ExperimentFileError(f"{where}: {missing[0]!r} is missing (required: {', '.join(_REQUIRED)})")
    for key, kind in _TOP_KEYS.items():
        if key in data:
            _check(where, key, data[key], kind)
    if not data["components"]:
        raise ExperimentFileError(f"{where}: [components] is empty: name each component's FMU, "
                                  "e.g. Plant = \"plant.fmu\"")
    name = data.get("name", default_name)
    problem = name_problem(name)
    if problem:
        raise ExperimentFileError(f"{where}: name = {problem}"
                                  + ("" if "name" in data else ": the file's name is not one, give name = \"...\""))
    for comp in data["components"]:
        problem = component_name_problem(comp)
        if problem:
            raise ExperimentFileError(f"{where}: components: {problem}")
    fmus = {c: _fmu_value(where, c, f, base) for c, f in data["components"].items()}
    connections = []
    for i, pair in enumerate(data.get("connections", [])):
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(x, str) for x in pair)):
            raise ExperimentFileError(f"{where}: connections[{i}] = {pair!r} must be a pair "
                                      "[\"Source.output\", \"Destination.input\"]")
        connections.append((pair[0], pair[1]))
    channels = []
    for i, ch in enumerate(data.get("channels", [])):
        if not isinstance(ch, dict) or set(ch) - set(_CHANNEL_KEYS) or not {"label", "reference", "output"} <= set(ch):
            raise ExperimentFileError(f"{where}: channels[{i}] must be a table with label, reference, output "
                                      f"and optionally unit, got {ch!r}")
        for key, value in ch.items():
            _check(where, f"channels[{i}].{key}", value, str)
        channels.append(Channel(ch["label"], ch["reference"], ch["output"], ch.get("unit", "")))
    for key in ("controls", "weights"):
        for label, col in data.get(key, {}).items():
            _check(where, f"{key}.{label}", col, str)
    figures = data.get("figures", "generic")
    if figures not in ("belt", "piezo", "generic"):
        raise ExperimentFileError(f"{where}: figures = {figures!r} is not a figure kind: give generic (any "
                                  "experiment's channels, controls and weights), belt or piezo (the paper's rigs)")
    step_response = None
    if "step_response" in data:
        spec = data["step_response"]
        bad = [k for k in spec if k not in _STEP_KEYS]
        if bad:
            raise ExperimentFileError(f"{where}: step_response.{bad[0]} is unknown: the keys are "
                                      f"{', '.join(_STEP_KEYS)}")
        for k in ("t_on", "t_off", "amplitude", "sigma"):
            if k not in spec:
                raise ExperimentFileError(f"{where}: step_response.{k} is missing")
        for k, v in spec.items():
            _check(where, f"step_response.{k}", v, _STEP_KEYS[k])
        step_response = StepSpec(**{k: float(v) if _STEP_KEYS[k] == (int, float) else v for k, v in spec.items()})
    for i, comp in enumerate(data.get("order", ())):
        _check(where, f"order[{i}]", comp, str)
    order = tuple(data.get("order", list(fmus)))
    return Experiment(
        name=name, description=data.get("description", ""), fmus=fmus,
        connections=tuple(connections), parameters=_flat_parameters(where, data.get("parameters", {})),
        stop_time=float(data["stop_time"]), order=order, channels=tuple(channels),
        controls=tuple(data.get("controls", {}).items()), weights=tuple(data.get("weights", {}).items()),
        figures=figures, step=float(data.get("step", 1e-4)),
        algorithm=data.get("algorithm", "gauss-seidel"), t_metrics=float(data.get("t_metrics", 0.0)),
        step_response=step_response, source=source, start_time=float(data.get("start_time", 0.0)))


def load_experiment(path: str | Path, *, source: str | None = None) -> Experiment:
    """The experiment of a TOML file (schema: docs/reference/experiment-files.md); ExperimentFileError if it is not one."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")     # a byte-order mark in front is UTF-8 too
    except OSError as exc:
        raise ExperimentFileError(f"{str(path)!r}: cannot read it ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ExperimentFileError(f"{str(path)!r}: not a UTF-8 text file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentFileError(f"{str(path)!r}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ExperimentFileError(f"{str(path)!r}: arrays or tables nested too deeply to read: the schema "
                                  "nests at most three levels (docs/reference/experiment-files.md)") from None
    return experiment_from_dict(data, where=str(path), base=path.parent.resolve(),
                                source=source or str(path.resolve()), default_name=path.stem)


class BuiltInExperiments(Mapping):
    """The built-in experiments by name, the paper's first: each file of :data:`BUILT_IN_DIR` read
    when it is first asked for (a run of one reads one file); its ``name`` must be its file's stem."""

    _ORDER = ("belt-sigmoid", "belt-pulse", "piezo-sigmoid", "piezo-sine")     # the paper's order first

    def __init__(self, folder: Path):
        self._folder = folder
        self._files: dict[str, Path] | None = None
        self._loaded: dict[str, Experiment] = {}

    def _names(self) -> dict[str, Path]:
        if self._files is None:
            files = {f.stem: f for f in self._folder.glob("*.toml")}
            if not files:
                raise RuntimeError(f"the built-in experiment files are missing from {self._folder}: the package is "
                                   "installed without its data files (reinstall it)")
            order = self._ORDER
            self._files = {n: files[n] for n in sorted(files, key=lambda n: (order.index(n) if n in order
                                                                              else len(order), n))}
        return self._files

    def __getitem__(self, name: str) -> Experiment:
        if name not in self._loaded:
            path = self._names()[name]                    # KeyError for a name that is none of them
            exp = load_experiment(path, source="built-in")
            if exp.name != name:
                raise RuntimeError(f"built-in experiment file {path}: its name {exp.name!r} is not its file's "
                                   f"stem {name!r}")
            self._loaded[name] = exp
        return self._loaded[name]

    def __iter__(self):
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self._names()

    def __repr__(self) -> str:
        return f"BuiltInExperiments({', '.join(self._names())})"


#: the built-in experiments, name -> :class:`Experiment` (a read-only mapping; each file read on first use)
EXPERIMENTS: Mapping[str, Experiment] = BuiltInExperiments(BUILT_IN_DIR)


def __getattr__(name: str):
    if name == "PIEZO_HOLD":            # s, the piezo experiments' contact phase: both references hold their offsets until then
        return EXPERIMENTS["piezo-sine"].t_metrics
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def fmpy_auto_step(duration: float) -> float:
    """fmpy's communication step [s] for a run of ``duration`` [s] whose FMU gives no stepSize
    (``fmpy.util.auto_interval``, fmpy 0.3.32): ``10**(round(log10(duration)) - 3)``, times 5, 4
    or 2 when that makes 2500, 2000 or 1000 steps or more, divided by 5, 4 or 2 when it makes
    200, 250 or 500 or fewer."""
    from fmpy.util import auto_interval
    return float(auto_interval(duration))


def experiment_from_fmu(path: str | Path, *, start_time: float | None = None, stop_time: float | None = None,
                        step: float | None = None) -> Experiment:
    """One FMI 2.0 or FMI 3.0 co-simulation FMU alone, as ``fmpy simulate`` runs it: no connections, no channels.

    Times [s] not given are the FMU's DefaultExperiment's, where it has them, else fmpy's:
    start 0, stop = start + 1, step :func:`fmpy_auto_step` of the run's length. (fmpy simulate
    doubles a DefaultExperiment stepSize that makes more than 1000 steps; here the FMU's
    stepSize is the step.) The component is named after the FMU's modelIdentifier (or the
    file's name where that is no identifier). ExperimentFileError for a file that is not such an FMU.
    """
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise ExperimentFileError(f"FMU file {where!r} does not exist")
    from fmpy import read_model_description
    try:
        md = read_model_description(str(path))
    except Exception as exc:                            # fmpy raises whatever the file makes it raise
        raise ExperimentFileError(f"{where}: not a readable FMU ({' '.join(str(exc).split()) or type(exc).__name__})"
                                  ) from None
    if md.fmiVersion not in ("2.0", "3.0"):
        raise ExperimentFileError(f"{where}: an FMI {md.fmiVersion} FMU: cosim runs FMI 2.0 and FMI 3.0 "
                                  "co-simulation FMUs")
    if md.coSimulation is None:
        raise ExperimentFileError(f"{where}: the FMU has no co-simulation interface (model exchange only): "
                                  "cosim runs FMI 2.0 and FMI 3.0 co-simulation FMUs")
    default = md.defaultExperiment
    given = {"startTime": start_time, "stopTime": stop_time, "stepSize": step}
    times = {}
    for key, value in given.items():
        if value is None and default is not None and getattr(default, key) is not None:
            try:
                value = float(getattr(default, key))
            except ValueError:
                raise ExperimentFileError(f"{where}: DefaultExperiment {key} = {getattr(default, key)!r} is not a "
                                          "number") from None
        times[key] = value
    start = 0.0 if times["startTime"] is None else float(times["startTime"])
    stop = start + 1.0 if times["stopTime"] is None else float(times["stopTime"])
    if not (math.isfinite(start) and math.isfinite(stop) and stop > start):
        raise ExperimentFileError(f"{where}: start time {start:g} s and stop time {stop:g} s: the run needs a "
                                  "finite stop time after the start time (--start-time, --stop-time)")
    h = fmpy_auto_step(stop - start) if times["stepSize"] is None else float(times["stepSize"])
    if not (math.isfinite(h) and h > 0):
        raise ExperimentFileError(f"{where}: DefaultExperiment stepSize = {h!r}: give --step-size, a "
                                  "communication step in seconds > 0")
    model = md.coSimulation.modelIdentifier
    component = model if model.isidentifier() else re.sub(r"\W", "_", path.stem) or "FMU"
    name = re.sub(r"[^A-Za-z0-9._-]", "_", path.stem).lstrip(".") or "fmu"
    return Experiment(
        name=name, description=md.description or f"the FMU {path.name} ({md.modelName}) alone",
        fmus={component: str(path.resolve())}, connections=(), parameters={}, stop_time=stop,
        order=(component,), channels=(), controls=(), weights=(), figures="generic", step=h,
        source=str(path.resolve()), start_time=start)


def load_ssp(path: str | Path, *, step: float | None = None, extract_to: str | Path | None = None) -> Experiment:
    """Any SSP 1.0 archive as an :class:`Experiment` for our master.

    Reads the system's components (their FMUs, extracted from the archive), connections (from
    the output to the input, with the conversion between the connectors' units and any
    ssc:LinearTransformation or mapping transformation as the connection's transform), parameter
    bindings (SSV files and inline ParameterValues, on components or on the system with
    ``Component.variable`` names; values converted from their unit to the variable's; a later
    binding wins over an earlier one, the system's over a component's), the DefaultExperiment's
    start and stop time, and the step: ``step`` if given, else an OSP ``FixedStepAlgorithm`` or
    OpenModelica ``FixedStepMaster`` annotation. The stepping order is the components' order in
    the SSD. The experiment annotation of :func:`cosim.hosts.ssp.export_ssp` adds what SSP cannot say (order,
    algorithm, channels, figures, ...), never components, connections, parameters, times or the
    step. The FMUs are extracted into ``extract_to`` (default: a folder per archive content in the
    SSP cache, :func:`cosim.hosts.ssp.ssp_cache_dir`, kept to :func:`cosim.hosts.ssp.ssp_cache_limit` bytes). ConfigurationError names what the archive lacks, and what in it
    cosim run does not support.
    """
    from cosim.systems.ssp_reader import read_ssp

    path = Path(path)
    data, connections = read_ssp(path, step=step, extract_to=extract_to)
    exp = experiment_from_dict(data, where=str(path), source=str(path.resolve()), default_name=path.stem)
    return replace(exp, connections=tuple(connections))


def get_experiment(name: str | Path, *, step: float | None = None, start_time: float | None = None,
                   stop_time: float | None = None) -> Experiment:
    """A built-in experiment by name, or the experiment of a TOML file, an SSP archive or a lone FMU
    (``step`` [s] for one that gives none; for an FMU, ``start_time`` and ``stop_time`` [s] too, which its
    default step depends on: :func:`experiment_from_fmu`); KeyError listing the known ones."""
    text = str(name)
    if text.endswith(".fmu"):
        return experiment_from_fmu(name, start_time=start_time, stop_time=stop_time, step=step)
    if isinstance(name, Path) or text.endswith((".toml", ".ssp")):
        if Path(name).is_dir():
            raise KeyError(f"experiment file {text!r} is a folder: give a .toml file or an .ssp archive")
        if not Path(name).is_file():
            raise KeyError(f"experiment file {text!r} does not exist")
        if text.endswith(".ssp"):
            return load_ssp(name, step=step)
        exp = load_experiment(name)
        return exp if step is None else replace(exp, step=float(step))
    try:
        exp = EXPERIMENTS[name]
        return exp if step is None else replace(exp, step=float(step))
    except KeyError:
        raise KeyError(f"unknown experiment {name!r}: known are {', '.join(EXPERIMENTS)}, or give an "
                       "experiment file (FILE.toml), an SSP archive (FILE.ssp) or an FMU (FILE.fmu)") from None
