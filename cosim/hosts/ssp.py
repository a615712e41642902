"""SSP 1.0 export of an experiment: FMUs, system structure, parameter values; and any SSP 1.0
archive read as an experiment for our master (:func:`load_ssp`; what it supports:
docs/reference/experiment-files.md, section SSP archives). The reading and the SSP cache live in
:mod:`cosim.systems.ssp_reader`, below the experiment files; their names are importable from here too.

``cosim export-ssp EXPERIMENT FILE.ssp [--set ...]`` writes one archive:

* ``SystemStructure.ssd``: one component per experiment component (source
  ``resources/FMU.fmu``), every parameter, input and output as a connector with
  its unit, the connections, the units (``ssd:Units``) and the
  ``DefaultExperiment`` (start and stop time). Annotations tell the fixed step:
  ``org.openmodelica`` (``oms:FixedStepMaster``, read by OMSimulator's
  fixed-step master) on the system and ``com.opensimulationplatform``
  (``osp:FixedStepAlgorithm``, read by libcosim) on the DefaultExperiment.
* ``resources/COMPONENT.ssv``: the parameter values of that component (the
  experiment's, with the overrides), bound by a ParameterBinding on the component.
* ``resources/FMU.fmu``: the FMUs.

Every name in the SSD is an identifier (``[A-Za-z_][A-Za-z0-9_]*``; OMSimulator refuses
others): the system is named after the experiment with every other character made ``_``
(``belt-sigmoid`` -> ``belt_sigmoid``, :func:`ssp_name`), components likewise, and a
connector, which must be the FMU variable's name, is refused if it is none.
Named Integer parameters (``Trajectory.shape``) are written as their integer.

Like libcosim and OMSimulator, an SSP host steps the components as it
chooses (libcosim: Jacobi); the experiment's Gauss-Seidel order is not part of SSP 1.0.
"""

from __future__ import annotations

import errno
import json
import re
import zipfile
from pathlib import Path
from typing import Any, Mapping, Sequence

from lxml import etree

from cosim.archives import check_archive
from cosim.fmus.sources import DEFAULT_OUT
from cosim.errors import ConfigurationError
from cosim.systems.experiments import Experiment, load_ssp
from cosim.hosts.libcosim import libcosim_classes, record_libcosim, step_ns
from cosim.hosts.system import HostError, System, load_system, value_text
from cosim.master.fmi3 import refusal
from cosim.master.result import Result
from cosim.systems.ssp_cache import (SSP_CACHE_LIMIT, clear_ssp_cache, ssp_cache_dir, ssp_cache_entries,
                                     ssp_cache_limit, trim_ssp_cache)
from cosim.systems.ssp_reader import (BASE_UNITS, EXPERIMENT_ANNOTATION, EXPERIMENT_NS, NAMESPACES, read_ssp, ssp_name,
                                      tag_name)

__all__ = ["export_ssp", "load_ssp", "read_ssp", "read_ssp_experiment", "run_ssp_libcosim", "ssp_name", "NAMESPACES",
           "EXPERIMENT_ANNOTATION", "ssp_cache_dir", "ssp_cache_entries", "trim_ssp_cache", "clear_ssp_cache",
           "ssp_cache_limit", "SSP_CACHE_LIMIT"]

_KINDS = {"parameter": "parameter", "input": "input", "output": "output",
          "calculatedParameter": "calculatedParameter"}


_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _component_names(components) -> dict[str, str]:
    """Experiment component -> SSD element name; ConfigurationError if two become one."""
    names: dict[str, str] = {}
    for comp in components:
        ident = ssp_name(comp)
        clash = [c for c, n in names.items() if n == ident]
        if clash:
            raise ConfigurationError(f"components {clash[0]!r} and {comp!r} would both be {ident!r} in the SSP")
        names[comp] = ident
    return names


def _archive_fmu_names(fmus: Mapping[str, str]) -> dict[str, str]:
    """Component -> the FMU's name in the archive (``resources/NAME.fmu``): a project FMU's name, or
    the stem of an FMU given by path; ConfigurationError if two different files would share one."""
    out: dict[str, str] = {}
    owner: dict[str, str] = {}
    for comp, value in fmus.items():
        name = ssp_name(Path(value).stem) if value.endswith(".fmu") else value
        if owner.setdefault(name, value) != value:
            raise ConfigurationError(f"the FMUs {owner[name]!r} and {value!r} would both be resources/{name}.fmu "
                                     "in the SSP: give them different file names")
        out[comp] = name
    return out


def _connector_name(component: str, name: str) -> str:
    """An FMU variable's name as a connector (it must stay the variable's name): refused unless an identifier."""
    if not _IDENT.fullmatch(name):
        raise ConfigurationError(f"{component}.{name}: the variable name is not an identifier, which an SSP "
                                 "connector must be (OMSimulator refuses it)")
    return name


def _el(parent, prefix: str, tag: str, **attrs):
    return etree.SubElement(parent, tag_name(prefix, tag), {k: v for k, v in attrs.items() if v is not None})


def _ssv(component: str, parameters: list) -> bytes:
    root = etree.Element(tag_name("ssv", "ParameterSet"), nsmap={"ssv": NAMESPACES["ssv"]},
                         version="1.0", name=component)
    params = _el(root, "ssv", "Parameters")
    for sv, value in parameters:
        p = _el(params, "ssv", "Parameter", name=sv.name)
        _el(p, "ssv", sv.type, value=value_text(value))          # the loop's type (load_system)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _ssd(system: System, fmu_names: Mapping[str, str], names: Mapping[str, str]) -> bytes:
    exp = system.experiment
    root = etree.Element(tag_name("ssd", "SystemStructureDescription"), nsmap=NAMESPACES, version="1.0",
                         name=ssp_name(exp.name), generationTool="cosim export-ssp")
    sys_el = _el(root, "ssd", "System", name=ssp_name(exp.name), description=exp.description)
    elements = _el(sys_el, "ssd", "Elements")
    by_component: dict[str, list] = {}
    for comp, sv, value in system.parameters:
        by_component.setdefault(comp, []).append((sv, value))
    units_used: dict[str, Any] = {}
    for comp, md in system.models.items():
        c = _el(elements, "ssd", "Component", name=names[comp], type="application/x-fmu-sharedlibrary",
                source=f"resources/{fmu_names[comp]}.fmu",
                description=f"{md.description or md.modelName} (FMI {md.fmiVersion})")
        connectors = _el(c, "ssd", "Connectors")
        # the variables by the loop's types, which are SSP 1.0's (an FMI 3.0 Float64 a Real, Int32 an
        # Integer, ...); one SSP 1.0 cannot type (Int64, UInt32, UInt64, Binary, Clock) is no connector
        # (a connection or parameter of it is refused by load_system: cosim.master.fmi3.refusal)
        for v in system.variables[comp].values():
            kind = _KINDS.get(v.causality)
            if kind is None or refusal(v.name, v) is not None:
                continue
            con = _el(connectors, "ssd", "Connector", name=_connector_name(comp, v.name), kind=kind,
                      description=v.description)
            unit = getattr(v, "unit", None) if v.type == "Real" else None
            _el(con, "ssc", v.type, unit=unit or None)
            if unit:
                units_used[unit] = None
        if comp in by_component:
            bindings = _el(c, "ssd", "ParameterBindings")
            _el(bindings, "ssd", "ParameterBinding", type="application/x-ssp-parameter-set",
                source=f"resources/{names[comp]}.ssv")
    connections = _el(sys_el, "ssd", "Connections")
    for (sc, sv), (dc, dv) in system.connections:
        _el(connections, "ssd", "Connection", startElement=names[sc], startConnector=sv.name,
            endElement=names[dc], endConnector=dv.name)
    step = repr(float(exp.step))
    annotations = _el(sys_el, "ssd", "Annotations")
    ann = _el(annotations, "ssc", "Annotation", type="org.openmodelica")
    info = _el(_el(ann, "oms", "Annotations"), "oms", "SimulationInformation")
    _el(info, "oms", "FixedStepMaster", description="oms-ma", stepSize=step)
    ours = _el(annotations, "ssc", "Annotation", type=EXPERIMENT_ANNOTATION)
    etree.SubElement(ours, f"{{{EXPERIMENT_NS}}}Experiment", nsmap={"cosim": EXPERIMENT_NS}).text = \
        json.dumps(_experiment_annotation(exp, names))
    definitions = {u.name: u for md in system.models.values() for u in md.unitDefinitions}
    if units_used:
        units = _el(root, "ssd", "Units")
        for name in sorted(units_used):
            unit = _el(units, "ssc", "Unit", name=name)
            base = definitions[name].baseUnit if name in definitions else None
            attrs = {}
            if base is not None:
                attrs = {k: str(getattr(base, k)) for k in BASE_UNITS if getattr(base, k)}
                if base.factor != 1.0:
                    attrs["factor"] = repr(float(base.factor))
                if base.offset != 0.0:
                    attrs["offset"] = repr(float(base.offset))
            _el(unit, "ssc", "BaseUnit", **attrs)
    de = _el(root, "ssd", "DefaultExperiment", startTime=repr(float(exp.start_time)),
             stopTime=repr(float(exp.stop_time)))
    ann = _el(_el(de, "ssd", "Annotations"), "ssc", "Annotation", type="com.opensimulationplatform")
    _el(_el(ann, "osp", "Algorithm"), "osp", "FixedStepAlgorithm", baseStepSize=step)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def export_ssp(experiment: Experiment | str, path: Path | str, overrides: Mapping[str, Any] | None = None, *,
               stop_time: float | None = None, fmu_dir: Path | str = DEFAULT_OUT) -> Path:
    """Write an experiment as an SSP 1.0 archive.

    Parameters
    ----------
    experiment : Experiment or str
    path : path
        The ``.ssp`` file to write.
    overrides : mapping, optional
        ``{"BeltDrive.m_load": "10"}``: parameter values (checked and converted
        to the variable's type) written to the SSV files.
    stop_time : float, optional
        Stop time [s] of the DefaultExperiment (default the experiment's).
    fmu_dir : path
        Folder of the built FMUs (missing ones are built).

    Returns
    -------
    Path
    """
    system = load_system(experiment, overrides, stop_time=stop_time, fmu_dir=fmu_dir)
    path = Path(path)
    if path.suffix != ".ssp":
        raise ConfigurationError(f"{str(path)!r}: an SSP archive must end in .ssp")
    fmu_names = _archive_fmu_names(system.experiment.fmus)
    names = _component_names(fmu_names)
    by_component: dict[str, list] = {}
    for comp, sv, value in system.parameters:
        by_component.setdefault(comp, []).append((sv, value))
    ssd = _ssd(system, fmu_names, names)
    tmp = path.with_name(path.name + ".part")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", ssd)
            for comp, params in by_component.items():
                z.writestr(f"resources/{names[comp]}.ssv", _ssv(names[comp], params))
            for fmu in sorted(set(fmu_names.values())):
                z.write(system.paths[next(c for c, f in fmu_names.items() if f == fmu)], f"resources/{fmu}.fmu")
        tmp.replace(path)
    except BaseException as exc:             # a full disk, a signal: no half-written archive is left
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.errno != errno.ENOSPC:     # a full disk: cosim names it
            raise ConfigurationError(f"{str(path)!r}: cannot write the archive there "
                                     f"({exc.strerror or exc})") from None
        raise
    return path


def read_ssp_experiment(path: Path | str) -> dict:
    """Stop time, step [s] and the Real output names of an archive written by :func:`export_ssp`."""
    with zipfile.ZipFile(path) as z:
        root = etree.fromstring(z.read("SystemStructure.ssd"))
    ns = NAMESPACES
    de = root.find("ssd:DefaultExperiment", ns)
    algo = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm",
                     ns)
    outputs = [f"{c.get('name')}.{k.get('name')}"
               for c in root.findall("ssd:System/ssd:Elements/ssd:Component", ns)
               for k in c.findall("ssd:Connectors/ssd:Connector", ns)
               if k.get("kind") == "output" and k.find("ssc:Real", ns) is not None]
    return {"start_time": float(de.get("startTime", 0.0)) if de is not None else 0.0,
            "stop_time": float(de.get("stopTime")) if de is not None and de.get("stopTime") else None,
            "step": float(algo.get("baseStepSize")) if algo is not None else None,
            "outputs": outputs}


def run_ssp_libcosim(path: Path | str, *, stop_time: float | None = None,
                     record: Sequence[str] | None = None) -> Result:
    """Load an SSP archive in libcosim (its step from the OSP annotation) and run it.

    Parameters
    ----------
    path : path
        An archive written by :func:`export_ssp`.
    stop_time : float, optional
        [s]; default the DefaultExperiment's.
    record : sequence of str, optional
        Default every Real output connector.
    """
    Execution, _, _, _ = libcosim_classes()
    check_archive(path, kind="SSP archive")      # and its FMUs: libcosim extracts '../' entries outside
    info = read_ssp_experiment(path)
    if info["step"] is None:
        raise HostError(f"{path}: no osp:FixedStepAlgorithm annotation gives the step")
    stop = stop_time if stop_time is not None else info["stop_time"]
    h_ns = step_ns(info["step"])
    try:
        execution = Execution.from_ssp_file(str(path))
    except AssertionError as exc:
        from libcosimpy._internal import get_last_error_message
        raise HostError(f"libcosim cannot load {path}: {get_last_error_message()}") from exc
    names = list(record or info["outputs"])
    slaves = {}
    for name in {n.partition(".")[0] for n in names}:
        index = execution.slave_index_from_instance_name(name)
        if index is None:
            raise HostError(f"libcosim loaded no component {name!r} from {path}")
        slaves[name] = index
    n_steps = round((stop - info["start_time"]) / info["step"])
    return record_libcosim(execution, slaves, names, n_steps, h_ns, start_time=info["start_time"])


def export_ssp_command(experiment: str, path: str, overrides: Mapping[str, str], *, stop_time: float | None,
                       fmu_dir: Path | str) -> int:
    """``cosim export-ssp``: write the archive and say what is in it; returns the exit code."""
    out = export_ssp(experiment, path, overrides, stop_time=stop_time, fmu_dir=fmu_dir)
    info = read_ssp_experiment(out)
    with zipfile.ZipFile(out) as z:
        fmus = sorted(Path(n).name for n in z.namelist() if n.endswith(".fmu"))
    print(f"{out}: {', '.join(fmus)}; stop time {info['stop_time']:g} s, step {info['step']:g} s")
    return 0


def _experiment_annotation(exp: Experiment, names: Mapping[str, str]) -> dict:
    """The experiment's judging data (columns renamed to the SSD's component names) as JSON-able data."""
    def col(c: str) -> str:
        comp, _, var = c.partition(".")
        return f"{names.get(comp, comp)}.{var}" if c else c

    out: dict[str, Any] = {"name": exp.name, "description": exp.description, "algorithm": exp.algorithm,
                           "order": [names[c] for c in exp.order], "t_metrics": exp.t_metrics,
                           "figures": exp.figures,
                           "channels": [{"label": ch.label, "reference": col(ch.reference), "output": col(ch.output),
                                         "unit": ch.unit} for ch in exp.channels],
                           "controls": {label: col(c) for label, c in exp.controls},
                           "weights": {label: col(c) for label, c in exp.weights}}
    if exp.step_response is not None:
        s = exp.step_response
        out["step_response"] = {"t_on": s.t_on, "t_off": s.t_off, "amplitude": s.amplitude, "sigma": col(s.sigma),
                                "rate_reference": col(s.rate_reference), "rate_output": col(s.rate_output),
                                "C": s.C, "C_parameter": col(s.C_parameter)}
    return out
