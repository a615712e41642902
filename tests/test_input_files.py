"""Input files (``--input FILE.csv``): fmpy's format and interpolation rules, and every refusal in one line."""

from __future__ import annotations

import re

import numpy as np
import pytest
from fmpy.model_description import Item, ModelVariable, SimpleType
from fmpy.simulation import Input

from cosim.systems.inputs import InputFileError, interpolate, read_input_file


def _var(name, type="Real", causality="input", variability=None, items=None, lo=None, hi=None):
    variability = variability or ("continuous" if type == "Real" else "discrete")
    declared = SimpleType(name="Mode", type="Enumeration", items=[Item(n, str(v)) for n, v in items]) if items else None
    var = ModelVariable(name=name, valueReference=0, type=type, causality=causality, variability=variability,
                        declaredType=declared)
    var.min, var.max = lo, hi
    return var


#: one component of every input type, a parameter and an output
PLANT = {"u": _var("u"), "v": _var("v", lo="-2", hi="2"), "ud": _var("ud", variability="discrete"), "n": _var("n", "Integer"),
         "on": _var("on", "Boolean"), "label": _var("label", "String"),
         "mode": _var("mode", "Enumeration", items=[("off", 1), ("slow", 2), ("fast", 3)]),
         "k": _var("k", causality="parameter", variability="fixed"), "y": _var("y", causality="output")}


def _file(tmp_path, text, name="in.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --- interpolation: the numbers fmpy's Input sets --------------------------------------------
GRIDS = {
    "plain": [0.0, 0.5, 1.0, 2.0],
    "jumps": [0.0, 0.3, 0.3, 0.7, 1.0, 1.0, 1.5],
    "late start": [0.25, 0.25, 0.4, 1.2],
    "one row": [0.6],
}


@pytest.mark.parametrize("grid", GRIDS)
@pytest.mark.parametrize("discrete", [False, True])
@pytest.mark.parametrize("after_event", [True, False])
def test_interpolation_is_fmpys_bit_for_bit(grid, discrete, after_event):
    """At every point of a master's grid (before, on, between and after the file's times, at its
    repeated times), the values are those fmpy's Input.interpolate gives, bit for bit."""
    t = np.array(GRIDS[grid])
    rng = np.random.default_rng(len(t))
    values = rng.normal(size=len(t))
    if discrete:
        values = np.round(values * 3)
    # the master's grid t0 + k h (0.1 s), reaching past both ends of the file, and the file's own times
    points = np.concatenate([np.arange(-3, 22) * 0.1, t, t + 1e-12, t - 1e-12])
    ours = interpolate(t, values, points, discrete=discrete, after_event=after_event)
    theirs = np.array([Input.interpolate(p, t, values[None, :], discrete=discrete, after_event=after_event)[0][0]
                       for p in points])
    assert ours.tobytes() == theirs.tobytes()


def test_continuous_interpolated_discrete_held_jump_taken_after(tmp_path):
    """A continuous Real is linear between rows; a discrete input holds the last row at or before t;
    at a repeated time the row after the jump counts; the ends are held."""
    table = read_input_file(_file(tmp_path, "time,u,n,mode\n0,0,1,off\n1,10,2,fast\n1,20,3,slow\n2,0,4,2\n"))
    signals = table.bind({"P": PLANT})
    assert signals.names == ("P.u", "P.n", "P.mode")
    u, n, mode = signals.values_at(np.array([-1.0, 0.0, 0.25, 1.0, 1.5, 2.0, 3.0]))
    assert u.tolist() == [0.0, 0.0, 2.5, 20.0, 10.0, 0.0, 0.0]
    assert n.tolist() == [1, 1, 1, 3, 3, 4, 4]
    assert mode.tolist() == [1, 1, 1, 2, 2, 2, 2]
    assert n.dtype == np.int32 and u.dtype == np.float64


def test_every_type_from_its_cells(tmp_path):
    """Integer 3.0 is 3, Boolean 0/1/true/false, Enumeration by number or item name, String as written
    (RFC 4180 quotes), a discrete Real held; columns named by variable alone for a lone component."""
    text = 'time,n,on,mode,label,ud\n0,3.0,true,slow,"a, ""b""",1.5\n1,-2,0,3,plain,2.5\n'
    signals = read_input_file(_file(tmp_path, text)).bind({"P": PLANT})
    n, on, mode, label, ud = signals.values_at(np.array([0.0, 0.5, 1.0]))
    assert n.tolist() == [3, 3, -2]
    assert on.tolist() == [True, True, False]
    assert mode.tolist() == [2, 2, 3]
    assert label.tolist() == ['a, "b"', 'a, "b"', "plain"]
    assert ud.tolist() == [1.5, 1.5, 2.5]


def test_qualified_names_in_a_system(tmp_path):
    """In a system of two components a column is COMPONENT.VARIABLE; an input file may feed both."""
    table = read_input_file(_file(tmp_path, "time,A.u,B.n\n0,1,2\n"))
    signals = table.bind({"A": PLANT, "B": PLANT}, connected=["A.n"])
    assert signals.names == ("A.u", "B.n")
    with pytest.raises(InputFileError, match=r"column 'u' is not of the form COMPONENT.VARIABLE"):
        read_input_file(_file(tmp_path, "time,u\n0,1\n")).bind({"A": PLANT, "B": PLANT})


# --- refusals: one line naming the file, the line or column, the value and what is accepted -------
@pytest.mark.parametrize("text, message", [
    ("", r"in.csv: the file is empty"),
    ("\n\n", r"in.csv: the file is empty"),
    ("time,u\n", r"in.csv: the file has a header but no rows"),
    ("t,u\n0,1\n", r"in.csv, line 1: the first column is 't': the first column of an input file is time"),
    ("time\n0\n", r"in.csv, line 1: the header names no input"),
    ("time,u,u\n0,1,2\n", r"in.csv, line 1: the column 'u' is given twice"),
    ("time,u\n0,1\n1\n", r"in.csv, line 3: 1 cells, the header has 2"),
    ("time,u\n0,1\nsoon,2\n", r"in.csv, line 3: time 'soon' is not a number"),
    ("time,u\n0,1\n1,2\n0.5,3\n", r"in.csv, line 4: time 0.5 s is before the previous row's 1 s: the times of an "
                                  r"input file never decrease"),
])
def test_bad_files_refused(tmp_path, text, message):
    with pytest.raises(InputFileError, match=message) as info:
        read_input_file(_file(tmp_path, text))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text, message", [
    ("time,u\n0,1\n1,fast\n", r"in.csv, line 3: column 'u' holds 'fast': u is Real, give a finite number"),
    ("time,u\n0,nan\n", r"in.csv, line 2: column 'u' holds 'nan': u is Real, give a finite number"),
    ("time,n\n0,2.5\n", r"in.csv, line 2: column 'n' holds '2.5': n is Integer, give a whole number"),
    ("time,on\n0,yes\n", r"in.csv, line 2: column 'on' holds 'yes': on is Boolean, give 0, 1, true or false"),
    ("time,mode\n0,7\n", r"in.csv, line 2: column 'mode' holds '7': mode is Enumeration, give the number or the "
                         r"name of one of its items: off \(1\), slow \(2\), fast \(3\)"),
    ("time,k\n0,1\n", r"in.csv: column 'k' names P.k, whose causality is parameter, not input: the inputs are "
                      r"P.u, P.v, P.ud, P.n, P.on, P.label, P.mode"),
    ("time,v\n0,1\n1,2.5\n", r"in.csv, line 3: column 'v' holds 2.5, above its maximum 2 \(range -2 to 2\)"),
    ("time,y\n0,1\n", r"column 'y' names P.y, whose causality is output, not input"),
    ("time,speed\n0,1\n", r"in.csv: column 'speed' names no variable: the inputs are P.u"),
    ("time,u,P.u\n0,1,2\n", r"in.csv: columns 'u' and 'P.u' both give P.u"),
])
def test_columns_that_do_not_fit_refused(tmp_path, text, message):
    with pytest.raises(InputFileError, match=message) as info:
        read_input_file(_file(tmp_path, text)).bind({"P": PLANT})
    assert "\n" not in str(info.value)


def test_connected_input_refused(tmp_path):
    table = read_input_file(_file(tmp_path, "time,P.u\n0,1\n"))
    with pytest.raises(InputFileError, match=r"in.csv: column 'P.u': P.u is fed by a connection; an input file "
                                             r"gives values of unconnected inputs only"):
        table.bind({"P": PLANT, "Q": PLANT}, connected=["P.u"])


def test_missing_file_refused(tmp_path):
    with pytest.raises(InputFileError, match=r"--input '.*nothing.csv': cannot read it \(No such file"):
        read_input_file(tmp_path / "nothing.csv")


def test_the_initialisation_values_are_those_before_a_jump_at_the_start(tmp_path):
    """In initialisation mode fmpy sets the value before a jump at the start time; at the first step, after it."""
    signals = read_input_file(_file(tmp_path, "time,u,n\n0,0,0\n0.5,2,1\n0.5,4,1\n1,4,2\n")).bind({"P": PLANT})
    assert signals.initial_values(0.5) == {"P.u": 2.0, "P.n": 0}
    assert [v.tolist() for v in signals.values_at(np.array([0.5]))] == [[4.0], [1]]
    assert isinstance(signals.initial_values(0.5)["P.n"], int)


@pytest.mark.parametrize("text, message", [
    ("", r"in.csv: the file is empty: give a header row time,NAME,\.\.\. and a row per time"),
    ("time,m_load\n0,1\n", r"in.csv: column 'm_load' names BeltDrive.m_load, whose causality is parameter, not "
                           r"input: the inputs are BeltDrive.i_ref"),
    ("time,BeltDrive.i_ref\n0,1\n0.5,high\n", r"in.csv, line 3: column 'BeltDrive.i_ref' holds 'high': "
                                              r"BeltDrive.i_ref is Real, give a finite number"),
    ("time,i_ref\n0.2,1\n0.1,2\n", r"in.csv, line 3: time 0.1 s is before the previous row's 0.2 s"),
])
def test_cosim_run_refuses_a_bad_input_file_in_one_line_before_the_run(fmus, tmp_path, capsys, text, message):
    """``cosim run BeltDrive.fmu --input in.csv``: one line, exit 2, no output folder made."""
    from cosim.cli import main
    code = main(["run", str(fmus["BeltDrive"]), "--input", str(_file(tmp_path, text)), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and re.search(message, err), err
    assert not (tmp_path / "o").exists()
