"""``toptray sweep``: grid and CSV tasks, process pool, one row per (task, method), resumable."""

import csv

import pytest

from toptray import cli


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_grid_sweep_in_parallel_resumes(tmp_path, capsys):
    out = tmp_path / "sweep.csv"
    args = ["sweep", "--grid", "dx=0.2:0.4:2,dz=-0.1:0.1:2,radius=0.01", "--method", "scurve", "--method", "paper",
            "--out", str(out), "--jobs", "2"]
    assert cli.main(args) == 0
    first = rows(out)
    assert len(first) == 8 and {r["method"] for r in first} == {"scurve", "paper"}
    assert all(r["check_passed"] == "True" for r in first)
    # interrupted: drop two rows, run again: only those are redone
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:-2]))
    assert cli.main(args) == 0
    again = rows(out)
    assert len(again) == 8
    assert len({(r["dx"], r["dz"], r["method"]) for r in again}) == 8
    assert "2 " in capsys.readouterr().out.splitlines()[-1]


def test_csv_tasks_and_an_invalid_task_row(tmp_path, capsys):
    tasks = tmp_path / "tasks.csv"
    tasks.write_text("dx,dy,dz,radius\n0.3,0,0,0.008\n0.3,0,0,-1\n")
    out = tmp_path / "o.csv"
    assert cli.main(["sweep", "--tasks", str(tasks), "--method", "scurve", "--out", str(out), "--jobs", "1"]) == 0
    r = rows(out)
    assert [x["status"] for x in r] == ["feasible", "invalid"]
    assert "radius" in r[1]["message"]


@pytest.mark.parametrize("grid, needle", [
    ("dx=0.1:0.2", "is not a value or start:stop:n"),
    ("dq=0.1", "unknown grid key 'dq'"),
    ("dx=0.1:0.2:0", "integer number of points"),
    ("dx", "is not key=value"),
])
def test_bad_grid_exit_2(grid, needle, tmp_path, capsys):
    code = cli.main(["sweep", "--grid", grid, "--out", str(tmp_path / "x.csv")])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1


def test_an_output_with_other_columns_is_refused_and_left_as_it_was(tmp_path, capsys):
    """A table written with other columns (another version of toptray) would get rows that do
    not match its header: refused with exit 2 naming the file, before any plan, and unchanged."""
    out = tmp_path / "old.csv"
    old = "dx,dy,dz,method,status\n0.3,0,0,scurve,feasible\n"
    out.write_text(old)
    code = cli.main(["sweep", "--grid", "dx=0.3", "--method", "scurve", "--out", str(out), "--jobs", "1"])
    err = capsys.readouterr().err
    assert code == 2 and str(out) in err and "columns" in err and "Traceback" not in err
    assert out.read_text() == old


def test_a_variant_sweep_writes_its_columns_and_keeps_tilted_and_level_rows_apart(tmp_path, capsys, monkeypatch):
    """A ``--no-tilt`` sweep of optimal plans writes the columns robot, tray_offset, tilt, which
    are part of a row's key; a plain sweep (here ``--compile``, the same plans as compiled code)
    into that file writes them too, so the level and the tilted plan of a task are two rows of one
    file and neither resumes the other; a ``--no-tilt`` sweep is refused on a plain file (its
    rows could not say they are level)."""
    from toptray import paper_task, plan

    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path / "cache"))  # --compile compiles here, not in the user's cache

    out = tmp_path / "variants.csv"
    base = ["sweep", "--grid", "dx=0.2:0.3:2", "--method", "optimal", "--out", str(out), "--jobs", "1"]
    assert cli.main(base + ["--no-tilt"]) == 0
    assert cli.main(base + ["--compile"]) == 0
    assert cli.main(base + ["--no-tilt"]) == 0 and "nothing new" in capsys.readouterr().out
    assert cli.main(base) == 0 and "nothing new" in capsys.readouterr().out
    r = rows(out)
    assert list(r[0])[-3:] == ["robot", "tray_offset", "tilt"]
    assert sorted((x["dx"], x["tilt"]) for x in r) == [("0.2", "False"), ("0.2", "True"), ("0.3", "False"), ("0.3", "True")]
    assert all(x["status"] == "optimal" and x["check_passed"] == "True" and x["robot"] == "" for x in r)
    for dx in ("0.2", "0.3"):
        level, tilted = (next(float(x["duration"]) for x in r if x["dx"] == dx and x["tilt"] == t) for t in ("False", "True"))
        scurve = plan(paper_task().replace(delta=(float(dx), 0.0, 0.0)), "scurve").duration
        # the level optimum is the exact S-curve (0.2 %: the --no-tilt criterion of test_optimal);
        # tilting pays on a horizontal line
        assert abs(level / scurve - 1) <= 2e-3 and tilted < level
    # a sweep of analytic plans into the same file: no tilt cell (they have no such option)
    assert cli.main(["sweep", "--grid", "dx=0.2", "--method", "scurve", "--out", str(out), "--jobs", "1"]) == 0
    assert [x["tilt"] for x in rows(out) if x["method"] == "scurve"] == [""]

    plain = tmp_path / "plain.csv"
    assert cli.main([*base[:-4], "--out", str(plain), "--jobs", "1", "--compile"]) == 0
    assert list(rows(plain)[0])[-1] == "message"  # (--compile alone: no variant columns)
    assert cli.main([*base[:-4], "--out", str(plain), "--jobs", "1"]) == 0 and "nothing new" in capsys.readouterr().out
    before = plain.read_text()
    assert cli.main([*base[:-4], "--out", str(plain), "--jobs", "1", "--no-tilt"]) == 2
    assert "columns" in capsys.readouterr().err and plain.read_text() == before


def test_a_robot_sweep_plans_with_the_robot_options(tmp_path, capsys, monkeypatch):
    """``--robot panda --tray-offset D --no-tilt`` reach every plan of the sweep (a stand-in
    planner records them; the robot plans themselves are tested in test_robot_plan) and are
    written into the rows."""
    import toptray

    seen = []
    real = toptray.plan

    def fake(task, method, **options):
        seen.append((method, options))
        return real(task, "scurve")

    monkeypatch.setattr(toptray, "plan", fake)
    out = tmp_path / "robot.csv"
    args = ["sweep", "--grid", "dx=0.2,dz=-0.1:0.1:2", "--robot", "panda", "--tray-offset", "0.1", "--no-tilt",
            "--out", str(out), "--jobs", "1"]
    assert cli.main(args) == 0
    assert seen == [("optimal", {"tilt": False, "robot": "panda", "tray_offset": 0.1})] * 2
    assert {(x["robot"], x["tray_offset"], x["tilt"]) for x in rows(out)} == {("panda", "0.1", "False")}


@pytest.mark.parametrize("extra, needle", [
    (["--robot", "panda", "--method", "paper"], "apply to --method optimal, not 'paper'"),
    (["--no-tilt", "--method", "optimal", "--method", "scurve"], "apply to --method optimal, not 'scurve'"),
    (["--tray-offset", "0.1"], "--tray-offset applies to --robot panda"),
    (["--robot", "panda", "--tray-offset", "0.7"], "tray offset must be in [0, 0.5] m, got 0.7"),
])
def test_bad_variant_options_exit_2(extra, needle, tmp_path, capsys):
    code = cli.main(["sweep", "--grid", "dx=0.2", "--out", str(tmp_path / "x.csv"), *extra])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1
    assert not (tmp_path / "x.csv").exists()
