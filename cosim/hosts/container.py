"""An experiment as one container FMU (fmu-manipulation-toolbox's fmucontainer), and running it.

:func:`build_container` packs the experiment's FMUs, connections and parameters into one FMU whose
own C code runs the exchange (``gauss-seidel`` uses the toolbox's sequential mode in the
experiment's order, ``jacobi`` its parallel mode); :func:`run_container` runs it, or any
co-simulation FMU, with fmpy. Row k of the result is the state after k communication steps, as
in our master's results.

The embedded FMUs may be FMI 2.0 or FMI 3.0 co-simulation FMUs, mixed: the toolbox's runtime calls
each through its own version's API. The container's own interface is FMI 2.0 by default (so a host
that imports only FMI 2.0 runs FMI 3.0 FMUs inside it) or FMI 3.0 (``fmi_version=3``).
"""

from __future__ import annotations

import shutil
import tempfile
import time as _time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from fmpy import read_model_description

from cosim.archives import check_archive
from cosim.fmus.sources import DEFAULT_OUT
from cosim.hosts.system import HostError, System, load_system, value_text
from cosim.master.fmi3 import is_fmi3
from cosim.master.loop import ALGORITHMS, ConfigurationError
from cosim.master.result import Result
from cosim.systems.experiments import Experiment

__all__ = ["build_container", "run_container"]


def build_container(experiment: Experiment | str, path: Path | str, overrides: Mapping[str, Any] | None = None,
                    *, algorithm: str | None = None, fmu_dir: Path | str = DEFAULT_OUT,
                    fmi_version: int = 2) -> Path:
    """Pack an experiment's FMUs, connections and parameters into one container FMU.

    Parameters
    ----------
    experiment : Experiment or str
    path : path
        The container FMU to write (``NAME.fmu``; NAME becomes its model identifier).
    overrides : mapping, optional
        Parameter values written as start values of the embedded FMUs.
    algorithm : {"gauss-seidel", "jacobi"}, optional
        Default the experiment's. Gauss-Seidel steps the embedded FMUs one after
        the other in ``experiment.order`` (the toolbox's sequential mode), Jacobi
        all from the previous step's outputs.
    fmu_dir : path
        Folder of the built FMUs.
    fmi_version : {2, 3}
        FMI version of the container's own interface. The embedded FMUs may be of
        either version, mixed, whichever this is.

    Returns
    -------
    Path
        The container. Its outputs are every Real output (of an FMI 3.0 FMU: Float64 and
        Float32), named ``Component.variable``; its internal step is the experiment's step.
    """
    try:
        from fmu_manipulation_toolbox.assembly import AssemblyNode
    except ImportError as exc:                      # pragma: no cover - depends on the extra
        raise HostError("fmu-manipulation-toolbox is not installed: "
                        "pip install 'sliding-mode-neuro-fmi[interop]'") from exc
    if fmi_version not in (2, 3):
        raise ConfigurationError(f"fmi_version {fmi_version!r}: the container's interface is FMI 2 or 3")
    system = load_system(experiment, overrides, fmu_dir=fmu_dir)
    _check_supported(system, fmi_version)
    exp = system.experiment
    algorithm = algorithm or exp.algorithm
    if algorithm not in ALGORITHMS:
        raise ConfigurationError(f"algorithm {algorithm!r} is unknown: use one of {', '.join(ALGORITHMS)}")
    path = Path(path)
    if path.suffix != ".fmu" or not path.stem.isidentifier():
        raise ConfigurationError(f"{str(path)!r}: the container must be NAME.fmu with NAME a C identifier")
    with tempfile.TemporaryDirectory(prefix="cosim_container_") as tmp:
        stage = Path(tmp)
        for comp, fmu in system.paths.items():
            shutil.copy2(fmu, stage / f"{comp}.fmu")
        node = AssemblyNode(path.name, step_size=exp.step, sequential=(algorithm == "gauss-seidel"),
                            auto_link=False, auto_input=False, auto_output=False, auto_parameter=False)
        for comp in exp.order if algorithm == "gauss-seidel" else system.paths:
            node.add_fmu(f"{comp}.fmu")
        for (sc, sv), (dc, dv) in system.connections:
            node.add_link(f"{sc}.fmu", sv.name, f"{dc}.fmu", dv.name)
        for comp, sv, value in system.parameters:
            node.add_start_value(f"{comp}.fmu", sv.name, value_text(value))
        for qname in system.outputs:
            comp, _, var = qname.partition(".")
            node.add_output(f"{comp}.fmu", var, qname)
        import logging
        toolbox_log = logging.getLogger("fmu_manipulation_toolbox")
        level = toolbox_log.level
        toolbox_log.setLevel(logging.ERROR)           # its warnings restate the chosen order
        try:
            node.make_fmu(stage, fmi_version=fmi_version)
        except Exception as exc:
            raise HostError(f"fmucontainer failed: {exc}") from exc
        finally:
            toolbox_log.setLevel(level)
        path.parent.mkdir(parents=True, exist_ok=True)
        _fix_initial_unknowns(stage / path.name, path)
    return path


def _check_supported(system: System, fmi_version: int) -> None:
    """ConfigurationError naming the first thing of ``system`` that fmucontainer 2.0 cannot carry.

    Its FMI 2.0 interface has no Float32 variable (the toolbox would leave such an output out), and
    its start values are split at spaces (a String value with a space is refused).
    """
    for qname in system.outputs:
        comp, _, name = qname.partition(".")
        t = getattr(system.variable(comp, name), "fmi3_type", None)       # None: an FMI 2.0 Real
        if fmi_version == 2 and t not in (None, "Float64"):
            raise ConfigurationError(f"{qname} is an FMI 3.0 {t} output, which an FMI 2.0 container cannot expose: "
                                     "build the container with fmi_version=3")
    for comp, sv, value in system.parameters:
        if isinstance(value, str) and " " in value:
            raise ConfigurationError(f"{comp}.{sv.name} = {value!r}: the container's start values cannot hold a "
                                     "space (fmucontainer splits them at spaces); run it in our master (cosim run)")


def _fix_initial_unknowns(src: Path, dest: Path) -> None:
    """Copy a container FMU, dropping the initial unknowns that are ``initial="exact"`` variables.

    fmucontainer 2.0 lists its outputs there (FMI 2.0: ``InitialUnknowns``, FMI 3.0:
    ``InitialUnknown`` elements) although it declares them exact, which FMI forbids
    (``fmpy validate`` reports it).
    """
    import zipfile
    from xml.etree import ElementTree as ET

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                structure = root.find("ModelStructure")
                if root.get("fmiVersion", "").startswith("3."):
                    exact = {v.get("valueReference") for v in root.find("ModelVariables")
                             if v.get("initial") == "exact"}
                    for u in structure.findall("InitialUnknown"):
                        if u.get("valueReference") in exact:
                            structure.remove(u)
                else:
                    variables = root.findall("ModelVariables/ScalarVariable")
                    unknowns = structure.find("InitialUnknowns")
                    if unknowns is not None:
                        for u in list(unknowns):
                            if variables[int(u.get("index")) - 1].get("initial") == "exact":
                                unknowns.remove(u)
                        if not len(unknowns):
                            structure.remove(unknowns)
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            zout.writestr(item, data)


def run_container(path: Path | str, stop_time: float, step: float, *, start_time: float = 0.0,
                  record: Sequence[str] | None = None) -> Result:
    """Run a container FMU (or any FMI 2.0 or 3.0 co-simulation FMU) with fmpy at communication step ``step``.

    ``output_interval`` is the step: without it fmpy coarsens the step to at
    most about 1000 output points.

    Parameters
    ----------
    path : path
    stop_time, step, start_time : float
        [s].
    record : sequence of str, optional
        Outputs to record (default every Real output; FMI 3.0: every Float64 and Float32 output).
    """
    import fmpy

    check_archive(path, kind="FMU")
    md = read_model_description(str(path))
    real = ("Float64", "Float32") if is_fmi3(md) else ("Real",)
    names = list(record or [v.name for v in md.modelVariables if v.causality == "output" and v.type in real])
    messages = []

    def logger(*args):          # FMI 2.0: (component, instance, status, category, message); FMI 3.0: 4
        message = args[-1]
        messages.append(message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message))

    wall0 = _time.perf_counter()
    try:
        res = fmpy.simulate_fmu(str(path), start_time=start_time, stop_time=stop_time, output_interval=step,
                                output=names, logger=logger)
    except Exception as exc:
        raise HostError(f"{Path(path).name}: {exc}; log: {'; '.join(messages[-5:])}") from exc
    wall = _time.perf_counter() - wall0
    n = round((stop_time - start_time) / step)
    if len(res) != n + 1:
        raise HostError(f"{Path(path).name}: fmpy returned {len(res)} rows, expected {n + 1}")
    data = np.column_stack([res[name] for name in names]) if names else np.zeros((len(res), 0))
    return Result(res["time"], names, data, status="ok", wall_time=wall)
