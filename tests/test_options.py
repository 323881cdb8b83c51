"""Planner options as Python callers pass them: a bad value is InvalidInput naming it (the CLI's
argparse types its flags; the Python API must not leak a TypeError from inside a solve)."""

import math

import numpy as np
import pytest

from toptray import InvalidInput, paper_task, plan
from toptray import options as opt


def test_integer_takes_integral_numbers_only():
    assert opt.integer("N", np.int64(3), 2) == 3 and isinstance(opt.integer("N", np.int64(3), 2), int)
    for bad in (True, 1.5, 3.0, "3", None, 1):
        with pytest.raises(InvalidInput, match=r"N must be an integer >= 2, got "):
            opt.integer("N", bad, 2)


def test_flag_takes_bools_only():
    assert opt.flag("tilt", np.bool_(False)) is False
    for bad in ("yes", "no", 1, None):
        with pytest.raises(InvalidInput, match=r"tilt must be True or False, got "):
            opt.flag("tilt", bad)


def test_choice_real_and_time_limit():
    assert opt.choice("solver", "ipopt", ("ipopt", "fatrop")) == "ipopt"
    with pytest.raises(InvalidInput, match=r"solver must be ipopt or fatrop, got \['ipopt'\]"):
        opt.choice("solver", ["ipopt"], ("ipopt", "fatrop"))
    assert opt.real_in("tray offset", np.float32(0.25), 0.0, 0.5, "m") == 0.25
    for bad in (-0.1, math.nan, math.inf, "0.1", True):
        with pytest.raises(InvalidInput, match=r"tray offset must be in \[0, 0.5\] m, got "):
            opt.real_in("tray offset", bad, 0.0, 0.5, "m")
    assert opt.time_limit(None) == math.inf and opt.time_limit(np.int32(5)) == 5.0
    for bad in ("5", -1.0, 0, math.nan, True):
        with pytest.raises(InvalidInput, match=r"time limit must be a number of seconds > 0 \(or None\), got "):
            opt.time_limit(bad)


BAD_OPTIONS = [
    ("N", 1.5, "mesh size N"), ("N", "15", "mesh size N"), ("interior", None, "interior points"),
    ("max_rounds", -1, "max rounds"), ("max_rounds", "x", "max rounds"), ("iteration_budget", None, "iteration budget"),
    ("solver", None, "solver"), ("warm_start", ["paper"], "warm start"), ("tilt", "no", "tilt"), ("roll", None, "roll"),
    ("refine", 1, "refine"), ("time_limit", "5", "time limit"),
]
ROBOT_BAD_OPTIONS = [
    ("N", None, "mesh size N"), ("interior", 1.5, "interior points"), ("n_cruise", 0, "cruise intervals"),
    ("max_rounds", -1, "max rounds"), ("tray_offset", "x", "tray offset"), ("tray_offset", None, "tray offset"),
    ("warm_start", ["paper"], "warm start"), ("tilt", "yes", "tilt"), ("compile", "yes", "compile"),
    ("time_limit", -1.0, "time limit"), ("start_q", "x", "start configuration"),
]


@pytest.mark.parametrize("name,value,needle", BAD_OPTIONS)
def test_a_bad_tray_level_option_is_invalid_input_naming_it(name, value, needle):
    with pytest.raises(InvalidInput, match=f"^{needle}") as exc:
        plan(paper_task(), "optimal", **{name: value})
    assert repr(value) in str(exc.value)


@pytest.mark.parametrize("name,value,needle", ROBOT_BAD_OPTIONS)
def test_a_bad_robot_option_is_invalid_input_naming_it(name, value, needle):
    with pytest.raises(InvalidInput, match=f"^{needle}") as exc:
        plan(paper_task(), "optimal", robot="panda", **{name: value})
    assert repr(value) in str(exc.value)


@pytest.mark.parametrize("task,method", [(None, "optimal"), ({"dx": 0.5}, "optimal"), (paper_task(), ["optimal"])])
def test_a_bad_task_or_method_is_invalid_input(task, method):
    with pytest.raises(InvalidInput, match="task must be a toptray.Task|unknown method"):
        plan(task, method)


@pytest.mark.parametrize("body,limits,needle", [("cyl", None, "body must be a toptray.Cylinder, got str"),
                                                (None, None, "body must be a toptray.Cylinder, got NoneType"),
                                                (0, "x", "body must be a toptray.Cylinder, got int"),
                                                (1, "x", "limits must be a toptray.Limits, got str")])
def test_a_task_checks_the_types_of_its_body_and_limits(body, limits, needle):
    from toptray import Cylinder, Limits, Task

    body = Cylinder(0.008, 0.2) if body == 1 else body
    with pytest.raises(InvalidInput, match=needle):
        Task(np.array([0.5, 0.0, 0.0]), body, limits=Limits() if limits is None else limits)
