"""FMU variables by name: qualified names, value conversion and ranges, typed get and set.

What a user gives (a float, an int, a name of an Enumeration item or of a :data:`VALUE_NAMES`
value, a string) becomes the value of the variable's FMI 2.0 type here, or a
:class:`~cosim.errors.ConfigurationError` that names the variable and what it accepts.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Any, Sequence

from fmpy.fmi2 import FMU2Slave

from cosim.errors import ConfigurationError, shown
from cosim.master.coupling import Linear, ValueMap
from plant_models.trajectory import SHAPES


def _qualified(name: str) -> tuple[str, str]:
    comp, dot, var = name.partition(".")
    if not dot or not comp or not var:
        raise ConfigurationError(f"{name!r} is not a variable name of the form COMPONENT.VARIABLE")
    return comp, var


#: the FMI 2.0 types whose values are whole numbers (an Enumeration's is its item's number)
_DISCRETE = ("Integer", "Enumeration", "Boolean")


def _checked_transform(label: str, sv, dv, transform):
    """The transform of the connection ``label`` from ``sv`` to ``dv`` (None for none or an identity
    Linear), or ConfigurationError naming what the connection's types do not allow.

    Without a transform the types must be the same. A :class:`Linear` feeds a Real from a Real, an
    Integer or an Enumeration; a :class:`ValueMap` connects Integer, Enumeration and Boolean
    variables, its values of the source's and the destination's types (into a Boolean from
    another type only with ``unmapped="error"``).
    """
    types = f"{sv.type} {label.partition(' -> ')[0]} -> {dv.type} {label.partition(' -> ')[2]}"
    if transform is None:
        if sv.type != dv.type:
            hint = ("a Linear transform" if dv.type == "Real" and sv.type in ("Integer", "Enumeration") else
                    "a ValueMap" if sv.type in _DISCRETE and dv.type in _DISCRETE else None)
            raise ConfigurationError(f"{label}: {types} connects different types"
                                     + (f": give the connection {hint}" if hint else ""))
        return None
    if isinstance(transform, Linear):
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                   for x in (transform.factor, transform.offset)):
            raise ConfigurationError(f"{label}: {transform!r} needs a finite factor and offset")
        if dv.type != "Real" or sv.type not in ("Real", "Integer", "Enumeration"):
            raise ConfigurationError(f"{label}: {types}: a Linear transform feeds a Real input from a Real, "
                                     f"Integer or Enumeration output")
        return None if transform.is_identity else transform
    if isinstance(transform, ValueMap):
        if sv.type not in _DISCRETE or dv.type not in _DISCRETE:
            raise ConfigurationError(f"{label}: {types}: a ValueMap connects Integer, Enumeration and Boolean "
                                     f"variables")
        for side, var, values in (("source", sv, [a for a, _ in transform.pairs]),
                                  ("destination", dv, [b for _, b in transform.pairs])):
            for v in values:
                if not (isinstance(v, bool) if var.type == "Boolean" else
                        isinstance(v, int) and not isinstance(v, bool) and INT32[0] <= v <= INT32[1]):
                    wanted = "true or false" if var.type == "Boolean" else "whole numbers (a C int)"
                    raise ConfigurationError(f"{label}: the ValueMap's {side} value {v!r} is not a {var.type} "
                                             f"value: give {wanted}")
        if dv.type == "Boolean" and sv.type != "Boolean" and transform.unmapped == "keep":
            raise ConfigurationError(f"{label}: {types}: an unmapped {sv.type} value is no Boolean: give the "
                                     f"ValueMap unmapped='error' (or map every value)")
        return transform
    raise ConfigurationError(f"{label}: the transform {transform!r} is not a cosim.master.coupling.Linear or ValueMap")


def no_such_variable(comp: str, kind: str, var: str, valid: Sequence[str], model: str, path) -> str:
    """The message for a name the component's FMU lacks: the valid names and the closest of them; for a
    file named like one of the project's FMUs that holds another model, what the file holds."""
    from cosim.fmus.sources import FMU_SOURCES

    path = Path(path)
    if model != path.stem and path.stem in FMU_SOURCES:
        return (f"{comp} has no {kind} {var!r}: its FMU file {str(path)!r} holds the model {model!r}, "
                f"not {path.stem!r}, and {model!r} has no such variable")
    if not valid:
        return f"{comp} has no {kind} {var!r}: the model {model!r} has no {kind} at all"
    return f"{comp} has no {kind} {var!r}: valid names are {', '.join(valid)}{_closest(var, valid)}"


def _closest(name: str, valid: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for the valid name closest to a misspelt one, else ``""``."""
    close = difflib.get_close_matches(name, list(valid), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


#: Integer parameters whose values have names: (FMU model name, variable) -> the names, the
#: value of a name being its index. Overrides and experiments may give the name or the integer;
#: the FMU gets the integer (SSP hosts such as OMSimulator refuse String parameters).
VALUE_NAMES: dict[tuple[str, str], tuple[str, ...]] = {
    ("Trajectory", "shape"): SHAPES,
}


def _named(qname: str, value, names: Sequence[str]) -> int:
    """The code of a named Integer value (a name or one of the integers), or a one-line ConfigurationError."""
    return _choice(qname, value, [(name, code) for code, name in enumerate(names)])


def _choice(qname: str, value, items: Sequence[tuple[str, int]]) -> int:
    """The code of one of ``items`` (name, code), given by its name or its code, or ConfigurationError."""
    codes = dict(items)
    if isinstance(value, str) and value.strip() in codes:
        return codes[value.strip()]
    try:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ValueError
        code = int(value, 10) if isinstance(value, str) else int(value)
        if code in codes.values():
            return code
    except (TypeError, ValueError):
        pass
    accepted = ", ".join(f"{name} ({code})" for name, code in items)
    raise ConfigurationError(f"{qname} = {value!r} is not a known value: give one of {accepted}")


#: the range of an fmi2Integer (a C int)
INT32 = (-2**31, 2**31 - 1)


def _convert(qname: str, var, value, model: str | None = None):
    """A start value of the variable's FMI type within its declared range, or ConfigurationError.

    ``model`` is the FMU's model name: an Integer in :data:`VALUE_NAMES` also takes its names. An
    Enumeration takes an item's name or its number. The range is the variable's ``min`` and ``max``
    (else its declared type's).
    """
    t = var.type
    names = VALUE_NAMES.get((model, var.name)) if t == "Integer" else None
    if names is not None:
        return _in_range(qname, var, _named(qname, value, names))
    if t == "Enumeration":
        items = getattr(getattr(var, "declaredType", None), "items", None) or []
        return _in_range(qname, var, _choice(qname, value, [(item.name, int(item.value)) for item in items]))
    converted = _of_type(t, value)
    if converted is None:
        accepted = {"Real": "a finite number", "Integer": f"a whole number from {INT32[0]} to {INT32[1]}",
                    "Boolean": "true or false", "String": "a string"}.get(t, t)
        raise ConfigurationError(f"{qname} = {shown(value)}: {qname} is {t}, give {accepted}")
    return _in_range(qname, var, converted) if t in ("Real", "Integer") else converted


def _of_type(t: str, value):
    """``value`` as a Real (finite float), Integer (int32), Boolean or String; None if it is none."""
    try:
        if t == "Real":
            if isinstance(value, bool):
                return None
            v = float(value)
            return v if math.isfinite(v) else None
        if t == "Integer":
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                return None
            code = int(value) if not isinstance(value, str) else int(value, 10)
            return code if INT32[0] <= code <= INT32[1] else None   # an fmi2Integer is a C int: it would wrap
        if t == "Boolean":
            if isinstance(value, str):
                return {"true": True, "1": True, "yes": True, "on": True,
                        "false": False, "0": False, "no": False, "off": False}.get(value.strip().lower())
            return bool(value) if value in (0, 1, True, False) else None
        if t == "String":
            return str(value)
    except (TypeError, ValueError, OverflowError):      # OverflowError: an int beyond a double's range
        pass
    return None


def _number(x) -> str:
    """A number as a user wrote it: 2 for 2.0, 0.3 for 0.3."""
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e16:
        return str(int(x))
    return repr(x)


def declared_range(var) -> tuple[Any, Any]:
    """The ``min`` and ``max`` of a Real, Integer or Enumeration variable (else of its declared type), of
    the variable's Python type; None where none is declared (or it is no number)."""
    kind = float if var.type == "Real" else int
    bounds = []
    for side in ("min", "max"):
        text = getattr(var, side, None)
        if text is None:
            text = getattr(getattr(var, "declaredType", None), side, None)
        try:
            bounds.append(None if text is None else kind(float(text)) if kind is int else kind(text))
        except (TypeError, ValueError):
            bounds.append(None)
    return bounds[0], bounds[1]


def _in_range(qname: str, var, value):
    """``value`` if it lies within the variable's declared range, else ConfigurationError naming the range
    (in the variable's unit, if it declares one other than 1)."""
    lo, hi = declared_range(var)
    if (lo is None or value >= lo) and (hi is None or value <= hi):
        return value
    unit = getattr(var, "unit", None) or getattr(getattr(var, "declaredType", None), "unit", None)
    unit = f" {unit}" if unit and unit != "1" else ""
    span = f" (range {_number(lo)} to {_number(hi)}{unit})" if lo is not None and hi is not None else ""
    below = lo is not None and value < lo
    raise ConfigurationError(f"{qname} = {_number(value)}{unit} is {'below its minimum' if below else 'above its maximum'} "
                             f"{_number(lo if below else hi)}{unit}{span}")


def start_value_refusal(var) -> str | None:
    """Why FMI 2.0 lets no host give ``var`` a start value, or None if it does.

    A host may set, before initialisation, parameters (variability fixed or tunable), inputs, and
    variables with ``initial`` exact or approx (an output with initial exact, for one).
    """
    if var.variability == "constant":
        return "is a constant" + (f" (its value {var.start} is fixed by the FMU)" if var.start is not None else "")
    if var.causality == "independent":
        return "is the independent variable (time): give the start time instead"
    if var.causality == "calculatedParameter":
        return "is a calculatedParameter: the FMU computes it from its parameters"
    if var.causality in ("parameter", "input") or var.initial in ("exact", "approx"):
        return None
    return f"is {_article(var.causality)} {var.causality} the FMU calculates (initial=\"{var.initial or 'calculated'}\")"


def _article(word: str) -> str:
    return "an" if word[:1].lower() in "aeiou" else "a"


def _fmi_type(var) -> str:
    """The FMI 2.0 access functions' type of a variable: an Enumeration is an Integer."""
    return "Integer" if var.type == "Enumeration" else var.type


def _get_value(slave: FMU2Slave, var):
    """One variable's value, of its Python type (float, int, bool, str)."""
    t = _fmi_type(var)
    value = getattr(slave, f"get{t}")([var.valueReference])[0]
    if t == "Boolean":
        return bool(value)
    if t == "String":
        return value.decode("utf-8", "replace") if value is not None else ""
    return value


def _set_value(slave: FMU2Slave, var, value) -> None:
    """Set one variable of any FMI 2.0 type."""
    t = _fmi_type(var)
    kind = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[t]
    getattr(slave, f"set{t}")([var.valueReference], [kind(value)])
