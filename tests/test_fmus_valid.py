"""Every FMU passes fmpy's validation and tells other tools units and dependencies."""

from __future__ import annotations

import ctypes
import importlib
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim.fmus.sources import FMU_SOURCES
from fmu_runtime.pythonfmu_entry import entry_module_name, entry_source, reentered


def test_every_fmu_validates_with_no_message(fmus):
    assert {"AdalineSmc", "MadalineSmc", "BeltDrive", "Trajectory"} <= set(fmus)
    for name, path in fmus.items():
        assert validate_fmu(str(path)) == [], name


def _rows(name):
    """The FMU class's Variable rows by name (fmu_runtime.fmu_base.Variable)."""
    cls = getattr(importlib.import_module(FMU_SOURCES[name].module), name)
    return {row.name: row for row in cls.variables}


def test_outputs_declare_no_direct_feed_through(fmus):
    for name, path in fmus.items():
        md = read_model_description(str(path))
        assert md.outputs, name
        for unknown in md.outputs:
            assert unknown.dependencies == [], f"{name}.{unknown.variable.name}"
        assert all(v.description for v in md.modelVariables), name


BASELINES = ("Pid", "BoundaryLayerSmc", "PidMimo", "BoundaryLayerSmcMimo")


def test_every_variable_has_the_unit_and_range_of_its_row(fmus):
    """Every variable of every FMU is a Variable row of its class, and the model description
    says what the row says: the unit of every Real (none where the row documents none, e.g.
    booleans and the integer codes), the description, and min/max of every parameter."""
    assert set(BASELINES) <= set(fmus)
    for name, path in fmus.items():
        rows = _rows(name)
        md = read_model_description(str(path))
        assert {v.name for v in md.modelVariables} == set(rows), name
        for v in md.modelVariables:
            row, where = rows[v.name], f"{name}.{v.name}"
            assert v.causality == row.causality, where
            assert v.description == row.description, where
            if v.type == "Real":
                assert (v.unit or "") == row.unit, where
            else:
                assert not v.unit, where
            if v.causality == "parameter" and v.type in ("Real", "Integer"):
                for bound in ("min", "max"):
                    declared = getattr(v, bound)
                    expected = getattr(row, bound)
                    if expected is None:
                        assert declared is None, f"{where}.{bound}"
                    else:
                        assert declared is not None and float(declared) == float(expected), f"{where}.{bound}"


@pytest.mark.parametrize("fmu, variable, unit", [
    ("AdalineSmc", "u", "A"), ("AdalineSmc", "GB", "m/(A.s2)"), ("BeltDrive", "y", "m"),
    ("BeltDrive", "belt_force", "N"), ("MadalineSmc", "V1", "V"),
])
def test_units_of_key_variables(fmus, fmu, variable, unit):
    md = read_model_description(str(fmus[fmu]))
    assert {v.name: v.unit for v in md.modelVariables}[variable] == unit


def test_the_export_library_enters_through_a_module_that_only_imports_the_class(fmus):
    for name, path in fmus.items():
        with zipfile.ZipFile(path) as z:
            module = z.read("resources/slavemodule.txt").decode().strip()
            source = z.read(f"resources/{module}.py").decode()
        package = module.removesuffix("_entry")
        assert module == entry_module_name(package)
        assert source == entry_source(package, FMU_SOURCES[name].module, name)
        assert "class " not in source


def test_a_re_executed_entry_module_takes_the_reference_the_export_library_releases(tmp_path, monkeypatch):
    """What pythonfmu 0.7 does at fmi2Instantiate: sys.path gets the folder again, the module's
    source runs with separate locals, then one reference to the module's namespace is released."""
    package = tmp_path / "thing_pkg"
    (package / "fmu_runtime").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "fmu_runtime" / "__init__.py").write_text("")
    (package / "fmu_runtime" / "pythonfmu_entry.py").write_text(Path(reentered.__code__.co_filename).read_text())
    (package / "thing_fmu.py").write_text("class Thing:\n    pass\n")
    (tmp_path / "thing_pkg_entry.py").write_text(entry_source("thing_pkg", "thing_fmu", "Thing"))
    monkeypatch.setattr(sys, "path", [str(tmp_path)] + sys.path)
    module = importlib.import_module("thing_pkg_entry")
    try:
        namespace = vars(module)
        code = compile((tmp_path / "thing_pkg_entry.py").read_text(), "thing_pkg_entry", "exec")
        before = sys.getrefcount(namespace)
        sys.path.insert(0, str(tmp_path))
        local_namespace = {}
        exec(code, namespace, local_namespace)
        assert sys.getrefcount(namespace) == before + 1
        assert local_namespace["Thing"] is module.Thing       # the class, not a new one
        assert sys.path.count(str(tmp_path)) == 1
        ctypes.pythonapi.Py_DecRef(ctypes.py_object(namespace))   # what the export library does next
        assert sys.getrefcount(namespace) == before
        # a plain import runs it with locals() is globals(): nothing is taken
        assert not reentered(namespace, namespace)
    finally:
        for m in [m for m in sys.modules if m.startswith("thing_pkg")]:
            sys.modules.pop(m, None)
