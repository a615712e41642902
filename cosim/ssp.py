"""SSP 1.0 export of an experiment: FMUs, system structure, parameter values; and any SSP 1.0
archive read as an experiment for our master (:func:`load_ssp`; what it supports:
docs/reference/experiment-files.md, section SSP archives).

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
import hashlib
import json
import math
import os
import re
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping, Sequence

from lxml import etree

from cosim.archives import check_archive
from cosim.build import DEFAULT_OUT
from cosim.caches import SSP_CACHE
from cosim.coupling import Linear, ValueMap
from cosim.experiments import Experiment
from cosim.hosts import HostError, System, _libcosim, _step_ns, load_system, record_libcosim, value_text
from cosim.master import ConfigurationError
from cosim.result import Result

__all__ = ["export_ssp", "load_ssp", "read_ssp_experiment", "run_ssp_libcosim", "ssp_name", "NAMESPACES",
           "EXPERIMENT_ANNOTATION", "ssp_cache_dir", "ssp_cache_entries", "trim_ssp_cache", "clear_ssp_cache",
           "ssp_cache_limit", "SSP_CACHE_LIMIT"]

NAMESPACES = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
_KINDS = {"parameter": "parameter", "input": "input", "output": "output",
          "calculatedParameter": "calculatedParameter"}
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def ssp_name(name: str) -> str:
    """``name`` as an identifier: every character outside ``[A-Za-z0-9_]`` becomes ``_``,
    and ``_`` goes in front of a leading digit (``belt-sigmoid`` -> ``belt_sigmoid``)."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return "_" + ident if not ident or ident[0].isdigit() else ident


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


def _q(prefix: str, tag: str) -> str:
    return f"{{{NAMESPACES[prefix]}}}{tag}"


def _el(parent, prefix: str, tag: str, **attrs):
    return etree.SubElement(parent, _q(prefix, tag), {k: v for k, v in attrs.items() if v is not None})


def _ssv(component: str, parameters: list) -> bytes:
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap={"ssv": NAMESPACES["ssv"]},
                         version="1.0", name=component)
    params = _el(root, "ssv", "Parameters")
    for sv, value in parameters:
        p = _el(params, "ssv", "Parameter", name=sv.name)
        _el(p, "ssv", sv.type, value=value_text(value))
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _ssd(system: System, fmu_names: Mapping[str, str], names: Mapping[str, str]) -> bytes:
    exp = system.experiment
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=NAMESPACES, version="1.0",
                         name=ssp_name(exp.name), generationTool="cosim export-ssp")
    sys_el = _el(root, "ssd", "System", name=ssp_name(exp.name), description=exp.description)
    elements = _el(sys_el, "ssd", "Elements")
    by_component: dict[str, list] = {}
    for comp, sv, value in system.parameters:
        by_component.setdefault(comp, []).append((sv, value))
    units_used: dict[str, Any] = {}
    for comp, md in system.models.items():
        c = _el(elements, "ssd", "Component", name=names[comp], type="application/x-fmu-sharedlibrary",
                source=f"resources/{fmu_names[comp]}.fmu", description=md.description)
        connectors = _el(c, "ssd", "Connectors")
        for v in md.modelVariables:
            kind = _KINDS.get(v.causality)
            if kind is None:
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
    etree.SubElement(ours, f"{{{_EXP_NS}}}Experiment", nsmap={"cosim": _EXP_NS}).text = \
        json.dumps(_experiment_annotation(exp, names))
    definitions = {u.name: u for md in system.models.values() for u in md.unitDefinitions}
    if units_used:
        units = _el(root, "ssd", "Units")
        for name in sorted(units_used):
            unit = _el(units, "ssc", "Unit", name=name)
            base = definitions[name].baseUnit if name in definitions else None
            attrs = {}
            if base is not None:
                attrs = {k: str(getattr(base, k)) for k in _BASE_UNITS if getattr(base, k)}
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
    Execution, _, _, _ = _libcosim()
    check_archive(path, kind="SSP archive")      # and its FMUs: libcosim extracts '../' entries outside
    info = read_ssp_experiment(path)
    if info["step"] is None:
        raise HostError(f"{path}: no osp:FixedStepAlgorithm annotation gives the step")
    stop = stop_time if stop_time is not None else info["stop_time"]
    h_ns = _step_ns(info["step"])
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


# --- reading any SSP 1.0 archive as an experiment --------------------------------------------
#: the annotation type under which :func:`export_ssp` keeps what SSP 1.0 has no place for (the
#: Gauss-Seidel order, the channels, controls and weights the metrics and figures read)
EXPERIMENT_ANNOTATION = "org.sliding-mode-neuro-fmi.experiment"
_EXP_NS = "urn:sliding-mode-neuro-fmi:experiment"
_SSV_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
#: what the experiment annotation may add to the SSD (what SSP 1.0 cannot say; what
#: :func:`_experiment_annotation` writes); components, connections, parameters, times and the step
#: are the SSD's alone (:data:`_SSD_KEYS`)
_ANNOTATION_KEYS = ("name", "description", "algorithm", "order", "t_metrics", "figures", "channels", "controls",
                    "weights", "step_response")
_SSD_KEYS = ("components", "connections", "parameters", "step", "stop_time", "start_time")


def _xml(where: str, data: bytes):
    """The root element of an XML entry, or ConfigurationError naming it and the line; no entity is
    resolved and nothing is fetched from the network."""
    parser = etree.XMLParser(resolve_entities=False, no_network=True)
    try:
        return etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        raise ConfigurationError(f"{where}: not well-formed XML (line {exc.lineno}: {exc.msg})") from None


def _seconds(where: str, text, default: float | None = None) -> float | None:
    """A time attribute [s] as a finite number (``default`` when absent), or ConfigurationError."""
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ConfigurationError(f"{where} = {text[:40]!r}: give a finite number of seconds")
    return value


def _annotation(where: str, text) -> dict:
    """The experiment annotation's JSON object, or ConfigurationError saying what is wrong with it."""
    try:
        data = json.loads(text or "")
    except json.JSONDecodeError as exc:
        raise ConfigurationError(f"{where}: not JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except RecursionError:
        raise ConfigurationError(f"{where}: nested too deeply to read") from None
    if not isinstance(data, dict):
        raise ConfigurationError(f"{where}: {type(data).__name__} where a JSON object belongs")
    unknown = [k for k in data if k not in _ANNOTATION_KEYS]
    if unknown and unknown[0] in _SSD_KEYS:
        raise ConfigurationError(f"{where} gives {unknown[0]!r}, which is the SSD's to say: the annotation may give "
                                 f"{', '.join(_ANNOTATION_KEYS)}")
    if unknown:
        raise ConfigurationError(f"{where}: unknown key {unknown[0]!r}: the keys are {', '.join(_ANNOTATION_KEYS)}")
    return data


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


_FMU_TYPE = "application/x-fmu-sharedlibrary"
#: the connector kinds of FMU variables; FMI 2.0: the kind is the variable's causality
_CONNECTOR_KINDS = ("input", "output", "parameter", "calculatedParameter")
_TRANSFORMS = ("LinearTransformation", "BooleanMappingTransformation", "IntegerMappingTransformation",
               "EnumerationMappingTransformation")


def _unsupported(where: str, what: str) -> ConfigurationError:
    return ConfigurationError(f"{where} uses {what}, which cosim run does not support (supported: "
                              "docs/reference/experiment-files.md, section SSP archives)")


def _unit_table(where: str, root, prefix: str) -> dict[str, tuple]:
    """``{unit name: (base-unit exponents, factor, offset)}`` of the ssc:Unit definitions of one file."""
    out: dict[str, tuple] = {}
    for u in root.findall(f"{prefix}:Units/ssc:Unit", NAMESPACES):
        base = u.find("ssc:BaseUnit", NAMESPACES)
        attrs = base.attrib if base is not None else {}
        try:
            out[u.get("name")] = (tuple(int(attrs.get(k, 0)) for k in _BASE_UNITS), float(attrs.get("factor", 1.0)),
                                  float(attrs.get("offset", 0.0)))
        except ValueError:
            raise ConfigurationError(f"{where}: unit {u.get('name')!r}: its ssc:BaseUnit has an exponent that is "
                                     "no integer or a factor or offset that is no number") from None
    return out


def _fmu_units(md) -> dict[str, tuple]:
    """The same table from an FMU's UnitDefinitions (units without a BaseUnit are left out)."""
    return {u.name: (tuple(int(getattr(u.baseUnit, k)) for k in _BASE_UNITS), float(u.baseUnit.factor),
                     float(u.baseUnit.offset))
            for u in md.unitDefinitions if u.baseUnit is not None}


def _dimension(definition: tuple) -> str:
    exps = [f"{k}^{e}" if e != 1 else k for k, e in zip(_BASE_UNITS, definition[0]) if e]
    return ".".join(exps) or "1"


def _conversion(where: str, source: tuple, target: tuple) -> Linear:
    """The Linear that takes a value in the unit ``source`` to the unit ``target``, each ``(name,
    definition or None)``: SI value = factor * value + offset. One name is one unit."""
    (a, da), (b, db) = source, target
    if a == b:
        return Linear()
    if da is None or db is None:
        missing = a if da is None else b
        raise ConfigurationError(f"{where}: cannot convert between the units {a!r} and {b!r}: {missing!r} has no "
                                 "definition (ssc:Unit with ssc:BaseUnit in the SSD, or the FMU's UnitDefinitions)")
    if da[0] != db[0]:
        raise ConfigurationError(f"{where}: the units {a!r} ({_dimension(da)}) and {b!r} ({_dimension(db)}) "
                                 "are not convertible")
    return Linear(da[1] / db[1], (da[2] - db[2]) / db[1])


def _ssv_value(where: str, el) -> tuple[Any, str | None]:
    """The value of an ssv:Parameter's typed child, with its type, and its unit (ssv:Real) or None."""
    for kind in _SSV_TYPES:
        v = el.find(f"ssv:{kind}", NAMESPACES)
        if v is None:
            continue
        text = v.get("value")
        if text is None:
            raise ConfigurationError(f"{where}: ssv:{kind} of {el.get('name')!r} has no value")
        try:
            if kind == "Real":
                return float(text), v.get("unit")
            if kind == "Integer":
                return int(text), None
            if kind == "Boolean":
                if text not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                return text in ("true", "1"), None
        except ValueError:
            raise ConfigurationError(f"{where}: parameter {el.get('name')!r}: {text!r} is not a valid "
                                     f"ssv:{kind} value") from None
        return text, None
    if el.find("ssv:Binary", NAMESPACES) is not None:
        raise _unsupported(f"{where}: parameter {el.get('name')!r}", "ssv:Binary")
    raise ConfigurationError(f"{where}: parameter {el.get('name')!r} has none of the value types "
                             f"{', '.join('ssv:' + k for k in _SSV_TYPES)}")


def _parameter_set(where: str, root) -> list[tuple[str, Any, str | None]]:
    """``(name, value, unit)`` of each parameter of an ssv:ParameterSet; a name given twice is refused."""
    if root.tag != _q("ssv", "ParameterSet"):
        raise ConfigurationError(f"{where}: not an ssv:ParameterSet (root element {etree.QName(root).localname})")
    out, seen = [], set()
    for p in root.findall("ssv:Parameters/ssv:Parameter", NAMESPACES):
        name = p.get("name")
        if name in seen:
            raise ConfigurationError(f"{where}: parameter {name!r} is given twice in one parameter set")
        seen.add(name)
        out.append((name, *_ssv_value(where, p)))
    return out


def _bindings(archive: zipfile.ZipFile, owner: str, el, prefix_owner: str | None,
              ssd_units: Mapping[str, tuple]) -> list[tuple[str, Any, str | None, dict, str]]:
    """The parameter values bound on an element (SSV files or inline ParameterValues), in the
    bindings' order: ``(qname, value, unit, unit definitions, where)``.

    On a component, names are the component's variables (a binding's ``prefix`` is removed); on the
    system, names are ``Component.variable`` (the system's own name in front is allowed). A value's
    unit is looked up in its parameter set's ssv:Units, then in the SSD's.
    """
    out = []
    for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NAMESPACES):
        if b.find("ssd:ParameterMapping", NAMESPACES) is not None:
            raise _unsupported(f"{owner}: a ParameterBinding", "ssd:ParameterMapping")
        kind = b.get("type", "application/x-ssp-parameter-set")
        if kind != "application/x-ssp-parameter-set":
            raise _unsupported(f"{owner}: a ParameterBinding", f"type {kind!r} (cosim run reads "
                                                               "application/x-ssp-parameter-set)")
        source = b.get("source")
        if source:
            name = source.split("#")[0]
            try:
                data = archive.read(name)
            except KeyError:
                raise ConfigurationError(f"{owner}: the parameter binding's source {source!r} is not in the "
                                         "archive") from None
            where, root = f"{owner}: {name}", _xml(f"{owner}: {name}", data)
        else:
            root = b.find("ssd:ParameterValues/ssv:ParameterSet", NAMESPACES)
            if root is None:
                raise ConfigurationError(f"{owner}: a ParameterBinding has neither a source nor ParameterValues")
            where = f"{owner}: inline ParameterValues"
        items = _parameter_set(where, root)
        units = {**ssd_units, **_unit_table(where, root, "ssv")}
        prefix = b.get("prefix") or ""
        for pname, value, unit in items:
            if prefix and pname.startswith(prefix):
                pname = pname[len(prefix):]
            qname = f"{prefix_owner}.{pname}" if prefix_owner is not None else pname
            out.append((qname, value, unit, units, where))
    return out


def _variable_unit(v) -> str | None:
    return v.unit or getattr(v.declaredType, "unit", None) or None


class _Element:
    """What the loader knows of one ssd:Component: its FMU's variables and units, its connectors' units."""

    def __init__(self, name: str, md, ssd_units: Mapping[str, tuple]):
        self.name, self.md = name, md
        self.variables = {v.name: v for v in md.modelVariables}
        self.fmu_units = _fmu_units(md)
        self.ssd_units = ssd_units
        self.connector_units: dict[str, str] = {}

    def unit(self, var: str) -> tuple | None:
        """``(name, definition or None)`` of a variable as the system sees it: its connector's unit,
        else the FMU's (a unit the FMU names but does not define is the SSD's unit of that name)."""
        if var in self.connector_units:
            name = self.connector_units[var]
            return name, self.ssd_units.get(name)
        v = self.variables.get(var)
        name = _variable_unit(v) if v is not None and v.type == "Real" else None
        if name is None:
            return None
        return name, self.fmu_units.get(name, self.ssd_units.get(name))

    def read_connectors(self, where: str, comp) -> None:
        """Check each connector against its FMU variable (kind, type, unit) and keep its unit."""
        for k in comp.findall("ssd:Connectors/ssd:Connector", NAMESPACES):
            cname, kind = k.get("name"), k.get("kind")
            v = self.variables.get(cname)
            if v is None:
                continue                                      # named where it is used (connection, parameter)
            here = f"{where}: connector {self.name}.{cname}"
            if kind == "inout":
                raise _unsupported(here, "kind 'inout'")
            if kind not in _CONNECTOR_KINDS or v.causality != kind:
                raise ConfigurationError(f"{here} is of kind {kind!r}, but its FMU variable has causality "
                                         f"{v.causality!r}: the kind must match the causality")
            typed = [c for c in k if etree.QName(c).namespace == NAMESPACES["ssc"]]
            if not typed:
                continue
            tag = etree.QName(typed[0]).localname
            if tag == "Binary":
                raise _unsupported(here, "ssc:Binary")
            if tag != v.type:
                raise ConfigurationError(f"{here} is declared ssc:{tag}, but its FMU variable is a {v.type}")
            unit = typed[0].get("unit") if tag == "Real" else None
            if unit is None:
                continue
            if unit not in self.ssd_units:
                raise ConfigurationError(f"{here}: its unit {unit!r} is not defined in the SSD's ssd:Units")
            own = _variable_unit(v)
            if own is not None:
                fmu = (own, self.fmu_units.get(own, self.ssd_units.get(own)))
                if not _conversion(here, (unit, self.ssd_units[unit]), fmu).is_identity:
                    raise ConfigurationError(f"{here} is declared in {unit!r}, but its FMU variable is in {own!r}: "
                                             "declare the connector in the variable's unit (a connection converts "
                                             "between its two connectors' units)")
            self.connector_units[cname] = unit


def _bound_value(element: _Element, var: str, value: Any, unit: str | None, units: Mapping[str, tuple],
                 where: str) -> Any:
    """An SSV value converted from its unit to the unit of the variable it sets."""
    if unit is None or var not in element.variables:
        return value                                         # the master names a variable the FMU lacks
    qname = f"{element.name}.{var}"
    if unit not in units:
        raise ConfigurationError(f"{where}: {qname} is given in {unit!r}, which neither the parameter set's "
                                 "ssv:Units nor the SSD's ssd:Units define")
    target = element.unit(var)
    if target is None:
        raise ConfigurationError(f"{where}: {qname} is given in {unit!r}, but the variable has no unit: give "
                                 "the value without a unit, or declare the unit of its connector in the SSD")
    return _conversion(f"{where}: {qname}", (unit, units[unit]), target)(value)


def _mapping(where: str, el, kind: str, source_var, target_var) -> ValueMap:
    """A ValueMap from an ssc:*MappingTransformation (values not mapped are kept unchanged)."""
    def enum_values(var) -> dict[str, int]:
        items = getattr(var.declaredType, "items", None) or []
        return {it.name: int(it.value) for it in items}

    pairs = []
    for entry in el.findall("ssc:MapEntry", NAMESPACES):
        s, t = entry.get("source"), entry.get("target")
        if kind == "EnumerationMappingTransformation":
            names_s, names_t = enum_values(source_var), enum_values(target_var)
            if s not in names_s or t not in names_t:
                bad, var, names = (s, source_var, names_s) if s not in names_s else (t, target_var, names_t)
                raise ConfigurationError(f"{where}: ssc:MapEntry names the item {bad!r}, which the enumeration "
                                         f"of {var.name} does not have (items: {', '.join(names) or 'none'})")
            pairs.append((names_s[s], names_t[t]))
            continue
        try:
            if kind == "BooleanMappingTransformation":
                if s not in ("true", "false", "1", "0") or t not in ("true", "false", "1", "0"):
                    raise ValueError
                pairs.append((s in ("true", "1"), t in ("true", "1")))
            else:
                pairs.append((int(s), int(t)))
        except (ValueError, TypeError):
            raise ConfigurationError(f"{where}: ssc:MapEntry source={s!r} target={t!r} is not a pair of "
                                     f"{'Boolean' if kind.startswith('Boolean') else 'Integer'} values") from None
    try:
        return ValueMap(tuple(pairs), unmapped="keep")
    except ValueError:
        raise ConfigurationError(f"{where}: ssc:{kind} maps one source value twice") from None


#: the connector types each transformation is valid for (SSP 1.0)
_TRANSFORM_TYPES = {"LinearTransformation": ("Real",), "BooleanMappingTransformation": ("Boolean",),
                    "IntegerMappingTransformation": ("Integer", "Enumeration"),
                    "EnumerationMappingTransformation": ("Enumeration",)}


def _connection(where: str, c, elements: Mapping[str, _Element]) -> tuple:
    """``(source, destination)`` or ``(source, destination, transform)`` of an ssd:Connection; the data
    flows from the output to the input whichever end is the start."""
    a, b = c.get("startElement"), c.get("endElement")
    ac, bc = c.get("startConnector"), c.get("endConnector")
    here = f"{where}: connection {a}.{ac} -> {b}.{bc}"
    if not a or not b:
        raise _unsupported(f"{where}: connection {a or '(system)'}.{ac} -> {b or '(system)'}.{bc}",
                           "a connector of the system itself (only component-to-component connections are run)")
    if not ac or not bc:
        raise ConfigurationError(f"{where}: SystemStructure.ssd line {c.sourceline}: connection {a} -> {b} "
                                 "lacks startConnector or endConnector")
    ends = []
    for el, con in ((a, ac), (b, bc)):
        e = elements.get(el)
        v = e.variables.get(con) if e is not None else None
        ends.append((el, con, v))
    (_, _, va), (_, _, vb) = ends
    if va is not None and vb is not None:
        kinds = (va.causality, vb.causality)
        if kinds == ("input", "output"):
            ends.reverse()
        elif "calculatedParameter" in kinds or kinds == ("parameter", "parameter"):
            raise _unsupported(here, "a parameter connection (calculatedParameter -> parameter)")
    (sa, sc, sv), (da, dc, dv) = ends
    src, dst = f"{sa}.{sc}", f"{da}.{dc}"
    if sv is None or dv is None:
        return (src, dst)                                    # the master names the unknown variable
    transform: Any = None
    if sv.type == "Real" and dv.type == "Real" and c.get("suppressUnitConversion", "false") not in ("true", "1"):
        su, du = elements[sa].unit(sc), elements[da].unit(dc)
        if su is not None and du is not None:
            transform = _conversion(here, su, du)
    found = [t for t in _TRANSFORMS if c.find(f"ssc:{t}", NAMESPACES) is not None]
    if found:
        kind = found[0]
        if sv.type not in _TRANSFORM_TYPES[kind] or dv.type not in _TRANSFORM_TYPES[kind]:
            raise ConfigurationError(f"{here}: ssc:{kind} is for {' or '.join(_TRANSFORM_TYPES[kind])} "
                                     f"connectors, not {sv.type} -> {dv.type}")
        el = c.find(f"ssc:{kind}", NAMESPACES)
        if kind == "LinearTransformation":
            try:
                linear = Linear(float(el.get("factor", 1.0)), float(el.get("offset", 0.0)))
            except ValueError:
                raise ConfigurationError(f"{here}: ssc:LinearTransformation factor={el.get('factor')!r} "
                                         f"offset={el.get('offset')!r}: give numbers") from None
            transform = linear if transform is None else transform.then(linear)
        else:
            transform = _mapping(here, el, kind, sv, dv)
    if transform is None or (isinstance(transform, Linear) and transform.is_identity):
        return (src, dst)
    return (src, dst, transform)


def _refuse_what_is_not_run(where: str, system) -> None:
    """Refuse by name what SSP 1.0 has and cosim run does not run."""
    if system.find("ssd:SignalDictionaries", NAMESPACES) is not None:
        raise _unsupported(where, "ssd:SignalDictionary")
    for e in system.findall("ssd:Elements/*", NAMESPACES):
        tag = etree.QName(e).localname
        if tag == "System":
            raise _unsupported(f"{where}: element {e.get('name')!r}", "a nested ssd:System (a sub-system)")
        if tag != "Component":
            raise _unsupported(f"{where}: element {e.get('name')!r}", f"ssd:{tag}")


def load_ssp(path: Path | str, *, step: float | None = None, extract_to: Path | str | None = None) -> Experiment:
    """Any SSP 1.0 archive as an :class:`Experiment` for our master.

    Reads the system's components (their FMUs, extracted from the archive), connections (from
    the output to the input, with the conversion between the connectors' units and any
    ssc:LinearTransformation or mapping transformation as the connection's transform), parameter
    bindings (SSV files and inline ParameterValues, on components or on the system with
    ``Component.variable`` names; values converted from their unit to the variable's; a later
    binding wins over an earlier one, the system's over a component's), the DefaultExperiment's
    start and stop time, and the step: ``step`` if given, else an OSP ``FixedStepAlgorithm`` or
    OpenModelica ``FixedStepMaster`` annotation. The stepping order is the components' order in
    the SSD. The experiment annotation of :func:`export_ssp` adds what SSP cannot say (order,
    algorithm, channels, figures, ...), never components, connections, parameters, times or the
    step. The FMUs are extracted into ``extract_to`` (default: a folder per archive content in the
    SSP cache, :func:`ssp_cache_dir`, kept to :func:`ssp_cache_limit` bytes). ConfigurationError names what the archive lacks, and what in it
    cosim run does not support.
    """
    import tempfile

    from fmpy import read_model_description

    from cosim.experiments import experiment_from_dict

    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise ConfigurationError(f"{where}: no such SSP archive")
    check_archive(path, kind="SSP archive")
    try:
        archive = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise ConfigurationError(f"{where}: not an SSP archive (not a zip file)") from None
    with archive:
        try:
            root = _xml(f"{where}: SystemStructure.ssd", archive.read("SystemStructure.ssd"))
        except KeyError:
            raise ConfigurationError(f"{where}: no SystemStructure.ssd in the archive") from None
        system = root.find("ssd:System", NAMESPACES)
        if system is None:
            raise ConfigurationError(f"{where}: SystemStructure.ssd has no ssd:System")
        _refuse_what_is_not_run(where, system)
        ssd_units = _unit_table(f"{where}: SystemStructure.ssd", root, "ssd")
        cached = extract_to is None
        if cached:
            extract_to = _cache_entry(path)
        extract_to = Path(extract_to)
        fmus: dict[str, str] = {}
        elements: dict[str, _Element] = {}
        bound = []
        for comp in system.findall("ssd:Elements/ssd:Component", NAMESPACES):
            name, source = comp.get("name"), comp.get("source")
            if not name:
                raise ConfigurationError(f"{where}: SystemStructure.ssd line {comp.sourceline}: an ssd:Component "
                                         "without a name: give every component a name")
            if name in fmus:
                raise ConfigurationError(f"{where}: two components are named {name!r}: a component's name must "
                                         "be unique in its system")
            kind = comp.get("type", _FMU_TYPE)
            if kind != _FMU_TYPE:
                raise _unsupported(f"{where}: component {name!r}", f"type {kind!r} (cosim run runs FMUs, {_FMU_TYPE})")
            implementation = comp.get("implementation", "any")
            if implementation not in ("any", "CoSimulation"):
                raise _unsupported(f"{where}: component {name!r}", f"implementation {implementation!r} (cosim run "
                                                                   "runs FMUs for co-simulation)")
            if not source or source.startswith(("/", "http:", "https:", "file:")) or ".." in source.split("/"):
                raise ConfigurationError(f"{where}: component {name!r} has source {source!r}: give the FMU "
                                         "inside the archive (resources/NAME.fmu)")
            target = extract_to / source
            if not target.is_file():
                try:
                    data = archive.read(source)
                except KeyError:
                    raise ConfigurationError(f"{where}: component {name!r}: its FMU {source!r} is not in "
                                             "the archive") from None
                target.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(dir=target.parent, suffix=".part")
                with os.fdopen(fd, "wb") as f:
                    f.write(data)
                os.replace(tmp, target)
            fmus[name] = str(target.resolve())
            try:
                md = read_model_description(str(target), validate=False)
            except Exception as exc:
                raise ConfigurationError(f"{where}: component {name!r}: its FMU {source!r} has no readable "
                                         f"modelDescription.xml ({exc})") from None
            elements[name] = _Element(name, md, ssd_units)
            elements[name].read_connectors(where, comp)
            bound += _bindings(archive, f"{where}: component {name!r}", comp, name, ssd_units)
        system_bound = _bindings(archive, f"{where}: system", system, None, ssd_units)
        sys_name = system.get("name") or ""
        for i, (qname, *rest) in enumerate(system_bound):
            if sys_name and qname.startswith(sys_name + ".") and qname.count(".") >= 2:
                qname = qname[len(sys_name) + 1:]
            if qname.partition(".")[0] not in fmus:
                raise ConfigurationError(f"{where}: system parameter {qname!r} names no component "
                                         f"(components: {', '.join(fmus)})")
            system_bound[i] = (qname, *rest)
        # a later binding wins over an earlier one, the system's over a component's (SSP 1.0, ParameterBinding)
        parameters: dict[str, Any] = {}
        for qname, value, unit, units, here in bound + system_bound:
            comp_name, _, var = qname.partition(".")
            parameters[qname] = _bound_value(elements[comp_name], var, value, unit, units, here)
        connections = [_connection(where, c, elements) for c in system.findall("ssd:Connections/ssd:Connection",
                                                                               NAMESPACES)]
        de = root.find("ssd:DefaultExperiment", NAMESPACES)
        start = _seconds(f"{where}: DefaultExperiment startTime", de.get("startTime"), 0.0) if de is not None else 0.0
        stop = _seconds(f"{where}: DefaultExperiment stopTime", de.get("stopTime")) if de is not None else None
        found_step = None
        for xpath in ("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm",
                      "ssd:System/ssd:Annotations/ssc:Annotation/oms:Annotations/oms:SimulationInformation/"
                      "oms:FixedStepMaster"):
            el = root.find(xpath, NAMESPACES)
            if el is not None:
                what = "baseStepSize" if "FixedStepAlgorithm" in xpath else "stepSize"
                found_step = _seconds(f"{where}: {etree.QName(el).localname} {what}", el.get(what))
                if found_step is None or found_step <= 0:
                    raise ConfigurationError(f"{where}: {etree.QName(el).localname} {what} = {el.get(what)!r}: "
                                             "give a step in seconds > 0")
                break
        ours = system.find(f"ssd:Annotations/ssc:Annotation[@type='{EXPERIMENT_ANNOTATION}']", NAMESPACES)
    if cached:
        trim_ssp_cache()
    if step is None and found_step is None:
        raise ConfigurationError(f"{where}: the archive gives no fixed step (no osp:FixedStepAlgorithm or "
                                 "oms:FixedStepMaster annotation): give --step-size")
    if stop is None:
        raise ConfigurationError(f"{where}: the archive's DefaultExperiment gives no stopTime: give --stop-time")
    data: dict[str, Any] = {"name": ssp_name(path.stem), "description": f"SSP archive {path.name}",
                            "stop_time": float(stop), "step": float(step if step is not None else found_step),
                            "components": fmus, "connections": [], "parameters": parameters,
                            "start_time": start}
    if ours is not None and len(ours):
        data.update(_annotation(f"{where}: the {EXPERIMENT_ANNOTATION} annotation", ours[0].text))
    exp = experiment_from_dict(data, where=where, source=str(path.resolve()), default_name=path.stem)
    return replace(exp, connections=tuple(connections))


# --- the SSP cache: the FMUs of the archives that load_ssp read (cosim.caches) ----------------
#: the most bytes the SSP cache keeps (``$COSIM_SSP_CACHE_MB`` MiB if set): past it, the archives
#: used least recently are removed
SSP_CACHE_LIMIT = SSP_CACHE.default


def ssp_cache_limit() -> int:
    """The SSP cache's bound [bytes]: ``$COSIM_SSP_CACHE_MB`` MiB, else :data:`SSP_CACHE_LIMIT`."""
    return SSP_CACHE.limit()


def ssp_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/sliding-mode-neuro-fmi/ssp`` (``~/.cache`` without it): a folder per archive
    content (16 hex digits of its SHA-256) holding its FMUs as :func:`load_ssp` extracted them."""
    return SSP_CACHE.root


def _cache_entry(archive: Path) -> Path:
    """The cache folder of ``archive``'s content, made if need be, marked as just used (its time) and
    held (a shared lock for the rest of this process, so another process does not remove it)."""
    digest = hashlib.sha256()
    with open(archive, "rb") as f:
        for chunk in iter(lambda: f.read(2**20), b""):
            digest.update(chunk)
    folder = ssp_cache_dir() / digest.hexdigest()[:16]
    SSP_CACHE.hold(folder, make=True)
    return folder


def ssp_cache_entries() -> list[tuple[Path, int, float]]:
    """The cache's folders as ``(folder, bytes, last use [s since the epoch])``, least recently used first."""
    return SSP_CACHE.entries()


def trim_ssp_cache(limit: int | None = None) -> list[Path]:
    """Remove the least recently used cache folders until the cache holds at most ``limit`` bytes
    (default :func:`ssp_cache_limit`); folders in use are kept. Returns the folders removed."""
    return SSP_CACHE.trim(limit)


def clear_ssp_cache() -> tuple[list[Path], list[Path]]:
    """Remove every cache folder not in use: ``(removed, kept because in use)``."""
    return SSP_CACHE.clear()
