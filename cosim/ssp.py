"""SSP 1.0 export of an experiment: FMUs, system structure, parameter values.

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
import math
import re
import zipfile
from pathlib import Path
from typing import Any, Mapping, Sequence

from lxml import etree

from cosim.archives import check_archive
from cosim.build import DEFAULT_OUT
from cosim.experiments import Experiment
from cosim.hosts import HostError, System, _libcosim, _step_ns, load_system, record_libcosim, value_text
from cosim.master import ConfigurationError
from cosim.result import Result

__all__ = ["export_ssp", "load_ssp", "read_ssp_experiment", "run_ssp_libcosim", "ssp_name", "NAMESPACES",
           "EXPERIMENT_ANNOTATION"]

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
#: what the experiment annotation may hold (what :func:`_experiment_annotation` writes)
_ANNOTATION_KEYS = ("name", "description", "algorithm", "order", "t_metrics", "figures", "channels", "controls",
                    "weights", "step_response")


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


def _ssv_value(where: str, el) -> Any:
    """The value of an ssv:Parameter's typed child, with its type."""
    for kind in _SSV_TYPES:
        v = el.find(f"ssv:{kind}", NAMESPACES)
        if v is None:
            continue
        text = v.get("value")
        if text is None:
            raise ConfigurationError(f"{where}: ssv:{kind} of {el.get('name')!r} has no value")
        try:
            if kind == "Real":
                return float(text)
            if kind == "Integer":
                return int(text)
            if kind == "Boolean":
                if text not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                return text in ("true", "1")
        except ValueError:
            raise ConfigurationError(f"{where}: parameter {el.get('name')!r}: {text!r} is not a valid "
                                     f"ssv:{kind} value") from None
        return text
    raise ConfigurationError(f"{where}: parameter {el.get('name')!r} has none of the value types "
                             f"{', '.join('ssv:' + k for k in _SSV_TYPES)}")


def _parameter_set(where: str, root) -> list[tuple[str, Any]]:
    if root.tag != _q("ssv", "ParameterSet"):
        raise ConfigurationError(f"{where}: not an ssv:ParameterSet (root element {etree.QName(root).localname})")
    return [(p.get("name"), _ssv_value(where, p)) for p in root.findall("ssv:Parameters/ssv:Parameter", NAMESPACES)]


def _bindings(archive: zipfile.ZipFile, owner: str, el, prefix_owner: str | None) -> dict[str, Any]:
    """The parameter values bound on an element (SSV files or inline ParameterValues): ``{"Comp.name": v}``.

    On a component, names are the component's variables (a binding's ``prefix`` is removed); on the
    system, names are ``Component.variable`` (the system's own name in front is allowed).
    """
    out: dict[str, Any] = {}
    for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NAMESPACES):
        if b.find("ssd:ParameterMapping", NAMESPACES) is not None:
            raise ConfigurationError(f"{owner}: a ParameterMapping is not supported: bind the values by the "
                                     "variables' own names")
        source = b.get("source")
        if source:
            name = source.split("#")[0]
            try:
                data = archive.read(name)
            except KeyError:
                raise ConfigurationError(f"{owner}: the parameter binding's source {source!r} is not in the "
                                         "archive") from None
            items = _parameter_set(f"{owner}: {name}", _xml(f"{owner}: {name}", data))
        else:
            inline = b.find("ssd:ParameterValues/ssv:ParameterSet", NAMESPACES)
            if inline is None:
                raise ConfigurationError(f"{owner}: a ParameterBinding has neither a source nor ParameterValues")
            items = _parameter_set(f"{owner}: inline ParameterValues", inline)
        prefix = b.get("prefix") or ""
        for pname, value in items:
            if prefix and pname.startswith(prefix):
                pname = pname[len(prefix):]
            if prefix_owner is not None:
                qname = f"{prefix_owner}.{pname}"
            else:
                qname = pname
            out[qname] = value
    return out


def load_ssp(path: Path | str, *, step: float | None = None, extract_to: Path | str | None = None) -> Experiment:
    """Any SSP 1.0 archive as an :class:`Experiment` for our master.

    Reads the system's components (their FMUs, extracted from the archive), connections,
    parameter bindings (SSV files and inline ParameterValues, on components or on the system
    with ``Component.variable`` names), the DefaultExperiment's start and stop time, and the step
    from an OSP ``FixedStepAlgorithm`` or OpenModelica ``FixedStepMaster`` annotation, else
    ``step`` (which also overrides them). The stepping order is the components' order in the SSD
    (what :func:`export_ssp` wrote there is the experiment's), or the one its experiment
    annotation keeps. The FMUs are extracted into ``extract_to`` (default: a folder per archive
    content under the user's cache). ConfigurationError names what the archive lacks.
    """
    import hashlib
    import os
    import tempfile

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
        elements = system.findall("ssd:Elements/*", NAMESPACES)
        nested = [e.get("name") for e in elements if etree.QName(e).localname != "Component"]
        if nested:
            raise ConfigurationError(f"{where}: element {nested[0]!r} is a sub-system or signal dictionary: "
                                     "only components (FMUs) directly in the system are supported")
        if extract_to is None:
            digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
            cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
            extract_to = cache / "sliding-mode-neuro-fmi" / "ssp" / digest
        extract_to = Path(extract_to)
        fmus: dict[str, str] = {}
        parameters: dict[str, Any] = {}
        for comp in elements:
            name, source = comp.get("name"), comp.get("source")
            if not name:
                raise ConfigurationError(f"{where}: SystemStructure.ssd line {comp.sourceline}: an ssd:Component "
                                         "without a name: give every component a name")
            kind = comp.get("type", "application/x-fmu-sharedlibrary")
            if kind != "application/x-fmu-sharedlibrary":
                raise ConfigurationError(f"{where}: component {name!r} is of type {kind!r}: only FMUs "
                                         "(application/x-fmu-sharedlibrary) are supported")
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
            parameters.update(_bindings(archive, f"{where}: component {name!r}", comp, name))
        system_values = _bindings(archive, f"{where}: system", system, None)
        sys_name = system.get("name") or ""
        for qname, value in system_values.items():
            if sys_name and qname.startswith(sys_name + ".") and qname.count(".") >= 2:
                qname = qname[len(sys_name) + 1:]
            if qname.partition(".")[0] not in fmus:
                raise ConfigurationError(f"{where}: system parameter {qname!r} names no component "
                                         f"(components: {', '.join(fmus)})")
            parameters[qname] = value
        connections = []
        for c in system.findall("ssd:Connections/ssd:Connection", NAMESPACES):
            a, b = c.get("startElement"), c.get("endElement")
            if not a or not b:
                raise ConfigurationError(f"{where}: connection {c.get('startConnector')} -> {c.get('endConnector')} "
                                         "goes to the system's own connector: only component-to-component "
                                         "connections are supported")
            if not c.get("startConnector") or not c.get("endConnector"):
                raise ConfigurationError(f"{where}: SystemStructure.ssd line {c.sourceline}: connection {a} -> {b} "
                                         "lacks startConnector or endConnector")
            connections.append([f"{a}.{c.get('startConnector')}", f"{b}.{c.get('endConnector')}"])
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
    if step is None and found_step is None:
        raise ConfigurationError(f"{where}: the archive gives no fixed step (no osp:FixedStepAlgorithm or "
                                 "oms:FixedStepMaster annotation): give --step-size")
    if stop is None:
        raise ConfigurationError(f"{where}: the archive's DefaultExperiment gives no stopTime: give --stop-time")
    data: dict[str, Any] = {"name": ssp_name(path.stem), "description": f"SSP archive {path.name}",
                            "stop_time": float(stop), "step": float(step if step is not None else found_step),
                            "components": fmus, "connections": connections, "parameters": parameters}
    if ours is not None and len(ours):
        data.update(_annotation(f"{where}: the {EXPERIMENT_ANNOTATION} annotation", ours[0].text))
    if start != 0.0:
        data["start_time"] = start
    return experiment_from_dict(data, where=where, source=str(path.resolve()), default_name=path.stem)
