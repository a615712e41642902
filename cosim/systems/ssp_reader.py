"""Reading any SSP 1.0 archive: its system as experiment-file data, its FMUs into the SSP cache
(:mod:`cosim.systems.ssp_cache`).

:func:`read_ssp` gives the data that :func:`cosim.systems.experiments.load_ssp` makes an experiment of;
:mod:`cosim.hosts.ssp` writes archives and runs them in libcosim, and gathers both sides' names.
Below the experiment files and the other hosts: it imports neither.
"""

from __future__ import annotations

import json
import math
import os
import re
import zipfile
from pathlib import Path
from typing import Any, Mapping

from lxml import etree

from cosim.archives import check_archive
from cosim.errors import ConfigurationError
from cosim.fmus.model_description import BASE_UNITS
from cosim.master.coupling import Linear, ValueMap
from cosim.master.fmi3 import is_fmi3, loop_variables
from cosim.systems.ssp_cache import cache_entry, trim_ssp_cache

__all__ = ["read_ssp", "ssp_name", "tag_name", "NAMESPACES", "EXPERIMENT_ANNOTATION", "EXPERIMENT_NS", "BASE_UNITS"]

NAMESPACES = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}


def ssp_name(name: str) -> str:
    """``name`` as an identifier: every character outside ``[A-Za-z0-9_]`` becomes ``_``,
    and ``_`` goes in front of a leading digit (``belt-sigmoid`` -> ``belt_sigmoid``)."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return "_" + ident if not ident or ident[0].isdigit() else ident


def tag_name(prefix: str, tag: str) -> str:
    """The qualified XML tag ``{namespace}tag`` of ``prefix:tag`` (:data:`NAMESPACES`)."""
    return f"{{{NAMESPACES[prefix]}}}{tag}"


#: the annotation type under which :func:`export_ssp` keeps what SSP 1.0 has no place for (the
#: Gauss-Seidel order, the channels, controls and weights the metrics and figures read)
EXPERIMENT_ANNOTATION = "org.sliding-mode-neuro-fmi.experiment"
EXPERIMENT_NS = "urn:sliding-mode-neuro-fmi:experiment"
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
            out[u.get("name")] = (tuple(int(attrs.get(k, 0)) for k in BASE_UNITS), float(attrs.get("factor", 1.0)),
                                  float(attrs.get("offset", 0.0)))
        except ValueError:
            raise ConfigurationError(f"{where}: unit {u.get('name')!r}: its ssc:BaseUnit has an exponent that is "
                                     "no integer or a factor or offset that is no number") from None
    return out


def _fmu_units(md) -> dict[str, tuple]:
    """The same table from an FMU's UnitDefinitions (units without a BaseUnit are left out)."""
    return {u.name: (tuple(int(getattr(u.baseUnit, k)) for k in BASE_UNITS), float(u.baseUnit.factor),
                     float(u.baseUnit.offset))
            for u in md.unitDefinitions if u.baseUnit is not None}


def _dimension(definition: tuple) -> str:
    exps = [f"{k}^{e}" if e != 1 else k for k, e in zip(BASE_UNITS, definition[0]) if e]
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
    if root.tag != tag_name("ssv", "ParameterSet"):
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
        # an FMI 3.0 FMU's variables by the loop's types (Float64 is a Real, Int32 an Integer, ...)
        self.variables = loop_variables(md) if is_fmi3(md) else {v.name: v for v in md.modelVariables}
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


def read_ssp(path: Path | str, *, step: float | None = None,
             extract_to: Path | str | None = None) -> tuple[dict[str, Any], list[tuple]]:
    """An SSP 1.0 archive as experiment-file data and its connections (with their transforms), which
    :func:`cosim.systems.experiments.load_ssp` makes an :class:`~cosim.systems.experiments.Experiment` of.

    ``step`` [s] if given, else the archive's fixed-step annotation; the FMUs are extracted into
    ``extract_to`` (default: the SSP cache). ConfigurationError names what the archive lacks, and
    what in it cosim run does not support.
    """
    import tempfile

    from fmpy import read_model_description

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
            extract_to = cache_entry(path)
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
    return data, connections
