"""The CLI contract: flags, JSON keys, CSV layout, exit codes, no partial files."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from toptray import check_csv, cli
from toptray.model import Cylinder, Task

JSON_KEYS = {"method", "duration", "solve_time", "max_cop_ratio", "min_normal_force", "max_friction_ratio", "max_tilt_deg"}


def run(args, capsys):
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("method", ["scurve", "paper"])
@pytest.mark.parametrize(
    "delta",
    [
        [0.5, 0.0, 0.0],
        [0.3, 0.0, 0.15],
        [0.3, 0.0, -0.2],
        [0.2, 0.3, 0.1],
        [0.0, 0.0, 0.3],
    ],
)
def test_plan_json_and_csv(method, delta, tmp_path, capsys):
    out_csv = tmp_path / "plan.csv"
    code, out, err = run(["plan", "--method", method, "--delta", *map(str, delta), "--start", "0.1", "-0.2", "0.3", "--json", "--out", str(out_csv)], capsys)
    assert code == 0, err
    obj = json.loads(out)
    assert JSON_KEYS <= obj.keys()
    assert obj["method"] == method
    assert obj["max_cop_ratio"] <= 1 + 1e-6  # the analytic plans' bound (test_planners.ANALYTIC_COP_TOL)
    data = np.loadtxt(out_csv, delimiter=",", skiprows=1)
    header = out_csv.read_text().splitlines()[0].split(",")
    assert header[:8] == ["t", "x", "y", "z", "qw", "qx", "qy", "qz"]
    t = data[:, 0]
    assert t[0] == 0 and t[-1] == obj["duration"]
    # times k ms written to 17 digits, positions to 15 (the last sample measured within 4e-16
    # of the target): round-off only
    np.testing.assert_allclose(np.diff(t)[:-1], 1e-3, rtol=1e-9)
    np.testing.assert_allclose(data[0, 1:4], [0.1, -0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(data[-1, 1:4], np.add([0.1, -0.2, 0.3], delta), atol=1e-12)
    task = Task(np.array(delta), Cylinder(0.008, 0.2), start=np.array([0.1, -0.2, 0.3]))
    assert check_csv(out_csv, task).passed


@pytest.mark.parametrize("delta", [[0.5, 0.0, 0.0], [0.2, 0.3, 0.1], [0.0, 0.0, -0.3]])
def test_optimal_json_and_csv(delta, tmp_path, capsys):
    out_csv = tmp_path / "opt.csv"
    code, out, err = run(["plan", "--method", "optimal", "--delta", *map(str, delta), "--json", "--out", str(out_csv)], capsys)
    assert code == 0, err
    obj = json.loads(out)
    assert JSON_KEYS <= obj.keys() and obj["status"] == "optimal"
    # the planner's own acceptance (optimal.TIGHTEN_TARGET): a plan above it is tightened and
    # re-solved (these lines measured 0.99971, 0.99971 and 0 on the vertical line)
    assert obj["max_cop_ratio"] <= 1 + 1e-6
    assert {"iterations", "n_variables", "return_status", "nlp_residuals", "middle"} <= obj["info"].keys()
    assert obj["info"]["converged"] is True
    assert check_csv(out_csv, Task(np.array(delta), Cylinder(0.008, 0.2))).passed


def test_optimal_options(capsys):
    code, out, err = run(["plan", "--no-tilt", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["max_tilt_deg"] == 0.0
    for args, needle in ((["--mesh", "1"], "mesh"), (["--method", "paper", "--no-tilt"], "optimal"),
                         (["--solver", "snopt"], "snopt"), (["--warm-start", "hot"], "hot")):
        code, out, err = run(["plan", *args], capsys)
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1


def test_a_mesh_given_is_never_refined(monkeypatch, capsys):
    """--mesh pins the mesh: the planner gets refine=False (the default plan may refine, see
    tests/test_optimal.py); a robot plan has no such option and still runs on its own mesh."""
    import toptray.api as api

    seen = {}

    def fake_plan(task, method, **options):
        seen.update(options)
        raise api.InvalidInput("stop here")

    monkeypatch.setattr(api, "plan", fake_plan)
    run(["plan", "--mesh", "12"], capsys)
    assert seen["N"] == 12 and seen["refine"] is False
    seen.clear()
    run(["plan"], capsys)
    assert "refine" not in seen and "N" not in seen
    seen.clear()
    run(["plan", "--robot", "panda", "--mesh", "6"], capsys)
    assert seen["N"] == 6 and "refine" not in seen


def test_default_is_the_paper_experiment_with_summary(capsys, tmp_path):
    code, out, err = run(["plan", "--plot", str(tmp_path / "p.png")], capsys)
    assert code == 0, err
    assert "method optimal" in out and "check     passed" in out and "baseline  paper" in out
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_the_summary_says_what_the_middle_is_and_true_cruise_keeps_it(capsys):
    """The summary's "middle" line: the free-middle plan against the true-cruise optimum, the
    duration and the percentage the same as the JSON's (printed to 4 and 2 decimals);
    --true-cruise: no free-middle solve, info["middle"] says so and the summary has no such
    line."""
    code, out, err = run(["plan", "--json"], capsys)
    assert code == 0, err
    obj = json.loads(out)
    mid = obj["info"]["middle"]
    code, out, err = run(["plan"], capsys)
    assert code == 0, err
    (line,) = [x for x in out.splitlines() if x.startswith("  middle")]
    T0 = mid["true_cruise_duration"]
    if mid["free"]:
        assert f"{100 * (obj['duration'] / T0 - 1):+.2f} % against the true cruise ({T0:.4f} s)" in line
    else:
        assert "a true cruise" in line and f"({T0:.4f} s)" in line
    code, out, err = run(["plan", "--true-cruise", "--json"], capsys)
    assert code == 0, err
    obj = json.loads(out)
    assert obj["info"]["middle"] == {"free": False} and obj["check_passed"]
    assert all(r["start"] != "free middle" for r in obj["info"]["rounds"])
    assert obj["duration"] == pytest.approx(T0, rel=1e-12)  # (the same solve: rounding only)
    code, out, err = run(["plan", "--true-cruise"], capsys)
    assert code == 0 and "  middle" not in out


def test_check_command(tmp_path, capsys):
    f = tmp_path / "a.csv"
    assert run(["plan", "--out", str(f), "--json"], capsys)[0] == 0
    code, out, _ = run(["check", str(f), "--json"], capsys)
    assert code == 0 and json.loads(out)["passed"]
    # the same file judged for a thinner object fails (exit 3)
    code, out, _ = run(["check", str(f), "--radius", "0.005", "--json"], capsys)
    assert code == 3 and not json.loads(out)["passed"]


BAD = [
    (["--radius", "0"], "radius"),
    (["--radius", "-1"], "radius"),
    (["--height", "nan"], "height"),
    (["--mass", "0"], "mass"),
    (["--friction", "-0.1"], "friction"),
    (["--delta", "0", "0", "0"], "delta"),
    (["--delta", "nan", "0", "0"], "delta"),
    (["--delta", "1", "2"], "delta"),
    (["--delta", "a", "0", "0"], "'a'"),
    (["--method", "fast"], "fast"),
    (["--margin", "1"], "margin"),
    (["--margin", "-0.1"], "margin"),
    (["--max-jerk", "0"], "jerk"),
    (["--max-velocity", "inf"], "velocity"),
    (["--max-angular-acceleration", "-9"], "angular acceleration"),
    (["--out", "/nonexistent-dir/x.csv"], "nonexistent-dir"),
    (["--bogus"], "bogus"),
]


@pytest.mark.parametrize("args,needle", BAD)
def test_bad_input_exit_2_one_line(args, needle, capsys):
    code, out, err = run(["plan", *args], capsys)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err


def test_failed_check_exit_3_and_no_file(monkeypatch, tmp_path, capsys):
    """Fault injection: a planner that returns a plan for a much wider object."""
    from toptray import api
    from toptray.planners.scurve_planner import plan_scurve

    def bad_planner(task):
        return plan_scurve(task.replace(body=Cylinder(3 * task.body.radius, task.body.height)))

    monkeypatch.setitem(api.PLANNERS, "scurve", bad_planner)
    out_csv = tmp_path / "plan.csv"
    code, out, err = run(["plan", "--method", "scurve", "--out", str(out_csv), "--plot", str(tmp_path / "p.png")], capsys)
    assert code == 3
    assert len(err.strip().splitlines()) == 1 and "check" in err
    assert list(tmp_path.iterdir()) == []


def test_installed_entry_point_runs():
    """The console script as a user runs it (fresh interpreter)."""
    exe = os.path.join(os.path.dirname(sys.executable), "toptray")
    cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "toptray.cli"]
    p = subprocess.run([*cmd, "plan", "--method", "scurve", "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["duration"] > 0
    p = subprocess.run([*cmd, "plan", "--radius", "-3"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    h = subprocess.run([*cmd, "plan", "--help"], capture_output=True, text=True, timeout=120)
    assert h.returncode == 0 and "--delta" in h.stdout and "exit codes" in h.stdout.lower()


def test_api_rejects_unknown_options():
    from toptray import InvalidInput, paper_task, plan

    with pytest.raises(InvalidInput, match="N"):
        plan(paper_task(), "paper", N=3)
