"""The model description an FMU gets: pythonfmu's, finished with units (and their SI base units),
descriptions, ranges, output dependencies, the project's identity and a default experiment."""

from __future__ import annotations

import os
import re
from xml.etree import ElementTree as ET

import cosim

__all__ = ["BASE_UNITS", "TOOL_NAME", "GENERATION_TOOL", "AUTHOR", "LICENSE", "COPYRIGHT", "finish_model_description"]

#: the generationTool of every FMU this builder writes (its prefix marks the FMU as ours)
TOOL_NAME = "sliding-mode-neuro-fmi"
GENERATION_TOOL = f"{TOOL_NAME} {cosim.__version__} (cosim build, pythonfmu 0.7)"
AUTHOR = "The sliding-mode-neuro-fmi authors"
LICENSE = "MIT"
COPYRIGHT = "Copyright (c) 2026 The sliding-mode-neuro-fmi authors"

#: the base units of an FMI (and SSP) BaseUnit, in their attribute order
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED = {
    "N": {"kg": 1, "m": 1, "s": -2},
    "Hz": {"s": -1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "F": {"kg": -1, "m": -2, "s": 4, "A": 2},
    "1": {},
}


def _unit_exponents(unit: str) -> dict[str, int]:
    """SI base-unit exponents of a unit string such as ``m/(A.s2)`` or ``N.m.s/rad``."""
    num, _, den = unit.partition("/")
    out: dict[str, int] = {}
    for part, sign in ((num, 1), (den, -1)):
        for token in part.strip("()").split("."):
            if not token:
                continue
            match = re.fullmatch(r"([A-Za-z]+|1)(-?\d*)", token)
            if not match:
                raise ValueError(f"unit {unit!r}: cannot read {token!r}")
            sym, exp = match.group(1), int(match.group(2) or 1)
            if sym in BASE_UNITS:
                parts = {sym: 1}
            elif sym in _DERIVED:
                parts = _DERIVED[sym]
            else:
                raise ValueError(f"unit {unit!r}: unknown symbol {sym!r}")
            for base, e in parts.items():
                out[base] = out.get(base, 0) + sign * exp * e
    return {k: v for k, v in out.items() if v}


def finish_model_description(root: ET.Element, cls, guid: str) -> bytes:
    """Add units, descriptions, ranges, output dependencies, initial unknowns, identity and a default
    experiment."""
    root.set("guid", guid)
    root.set("generationTool", GENERATION_TOOL)
    root.attrib.pop("generationDateAndTime", None)       # the same sources give the same FMU
    if os.environ.get("SOURCE_DATE_EPOCH", "").isdigit():
        import datetime
        when = datetime.datetime.fromtimestamp(int(os.environ["SOURCE_DATE_EPOCH"]), datetime.timezone.utc)
        root.set("generationDateAndTime", when.strftime("%Y-%m-%dT%H:%M:%SZ"))
    for key, value in (("version", cosim.__version__), ("author", AUTHOR), ("license", LICENSE),
                       ("copyright", COPYRIGHT)):
        root.set(key, value)
    cs = root.find("CoSimulation")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    rows = {v.name: v for v in cls.variables}
    units: set[str] = set()
    for sv in root.iter("ScalarVariable"):
        row = rows.get(sv.get("name"))
        if row is None:
            continue
        if row.description:
            sv.set("description", row.description)
        real = sv.find("Real")
        if real is not None:
            if row.unit:
                real.set("unit", row.unit)
                units.add(row.unit)
            if row.min is not None:
                real.set("min", repr(float(row.min)))
            if row.max is not None:
                real.set("max", repr(float(row.max)))
        integer = sv.find("Integer")
        if integer is not None:
            if row.min is not None:
                integer.set("min", str(int(row.min)))
            if row.max is not None:
                integer.set("max", str(int(row.max)))
    if units:
        unit_defs = ET.Element("UnitDefinitions")
        for unit in sorted(units):
            u = ET.SubElement(unit_defs, "Unit", name=unit)
            ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in _unit_exponents(unit).items()})
        cs_index = list(root).index(cs)
        root.insert(cs_index + 1, unit_defs)
    outputs = root.find("ModelStructure/Outputs")
    if outputs is not None:
        for unknown in outputs:
            unknown.set("dependencies", cls.output_dependencies)
        # the outputs are initial="calculated": their values at the start time, which the FMU computes
        # from its parameters (FmuShell._initial_values), are initial unknowns
        scalars = list(root.iter("ScalarVariable"))
        parameters = [str(i) for i, sv in enumerate(scalars, start=1) if sv.get("causality") == "parameter"]
        initial = ET.SubElement(root.find("ModelStructure"), "InitialUnknowns")
        for unknown in outputs:
            ET.SubElement(initial, "Unknown", index=unknown.get("index"),
                          dependencies=" ".join(parameters + cls.output_dependencies.split()))
    if root.find("DefaultExperiment") is None:
        de = ET.Element("DefaultExperiment", startTime="0.0", stepSize="0.0001")
        root.insert(list(root).index(root.find("ModelVariables")), de)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
