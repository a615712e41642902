"""Every FMU passes fmpy's validation and tells other tools units and dependencies."""

from __future__ import annotations

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu


def test_every_fmu_validates_with_no_message(fmus):
    assert {"AdalineSmc", "MadalineSmc", "BeltDrive", "Trajectory"} <= set(fmus)
    for name, path in fmus.items():
        assert validate_fmu(str(path)) == [], name


def test_outputs_declare_no_direct_feed_through_and_units(fmus):
    for name, path in fmus.items():
        md = read_model_description(str(path))
        assert md.outputs, name
        for unknown in md.outputs:
            assert unknown.dependencies == [], f"{name}.{unknown.variable.name}"
        reals = [v for v in md.modelVariables if v.type == "Real"]
        assert all(v.description for v in md.modelVariables), name
        assert any(v.unit for v in reals), name


@pytest.mark.parametrize("fmu, variable, unit", [
    ("AdalineSmc", "u", "A"), ("AdalineSmc", "GB", "m/(A.s2)"), ("BeltDrive", "y", "m"),
    ("BeltDrive", "belt_force", "N"), ("MadalineSmc", "V1", "V"),
])
def test_units_of_key_variables(fmus, fmu, variable, unit):
    md = read_model_description(str(fmus[fmu]))
    assert {v.name: v.unit for v in md.modelVariables}[variable] == unit
