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
