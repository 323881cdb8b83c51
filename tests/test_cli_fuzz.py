"""CLI fuzzing: generated invalid argument combinations each give exit 2 and one line on
stderr that names the bad value (or its flag), never a traceback and never a plan.

The cases are the product of every flag with values outside its domain (non-numbers, NaN,
infinities, zero, negative, wrong counts, out of range) and of conflicting flags, each in
several otherwise-valid contexts. All are rejected before any planning, so the whole set runs
in seconds.
"""

import itertools

import pytest

from toptray import cli

POSITIVE = ["--radius", "--height", "--mass", "--friction", "--max-velocity", "--max-acceleration", "--max-jerk",
            "--max-angular-velocity", "--max-angular-acceleration", "--max-angular-jerk"]
BAD_POSITIVE = ["nan", "inf", "-inf", "-1", "0", "abc", "1e999", "-0.0", "", "0x"]

PLAN_CASES = []
for flag, value in itertools.product(POSITIVE, BAD_POSITIVE):
    PLAN_CASES.append(([flag, value], [flag, value]))
for value in ["-0.1", "1", "1.5", "nan", "inf", "abc"]:
    PLAN_CASES.append((["--margin", value], ["--margin", value]))
for vals in (["0", "0", "0"], ["nan", "0", "0"], ["0.1", "inf", "0"], ["a", "b", "c"], ["1e999", "0", "0"], ["-inf", "1", "1"]):
    PLAN_CASES.append((["--delta", *vals], ["--delta", *vals]))
PLAN_CASES.append((["--delta", "0.1", "0.2"], ["--delta"]))
for vals in (["nan", "0", "0"], ["0", "inf", "0"], ["x", "0", "0"]):
    PLAN_CASES.append((["--start", *vals], ["--start", *vals]))
for value in ["1", "0", "-3", "2.5", "abc"]:
    PLAN_CASES.append((["--mesh", value], ["--mesh", value]))
for value in ["0", "-1", "nan", "inf", "abc"]:
    PLAN_CASES.append((["--time-limit", value], ["--time-limit", value]))
for flag, value in (("--method", "bogus"), ("--solver", "snopt"), ("--warm-start", "hot"), ("--robot", "ur5")):
    PLAN_CASES.append(([flag, value], [value]))
CONFLICTS = [
    (["--method", "scurve", "--no-tilt"], ["--no-tilt"]),
    (["--method", "paper", "--true-cruise"], ["--true-cruise"]),
    (["--method", "paper", "--mesh", "10"], ["--mesh"]),
    (["--method", "scurve", "--solver", "fatrop"], ["--solver"]),
    (["--method", "paper", "--warm-start", "cold"], ["--warm-start"]),
    (["--method", "scurve", "--time-limit", "5"], ["--time-limit"]),
    (["--robot", "panda", "--method", "paper"], ["paper"]),
    (["--robot", "panda", "--method", "scurve"], ["scurve"]),
    (["--robot", "panda", "--start", "0", "0", "0"], ["--start"]),
    (["--robot", "panda", "--solver", "fatrop"], ["fatrop"]),
    (["--start-q", "0", "0", "0", "-1", "0", "1", "0"], ["--start-q"]),
    (["--tray-offset", "0.05"], ["--tray-offset"]),
    (["--robot", "panda", "--start-q", "0", "0", "0", "-1", "0", "1"], ["--start-q"]),
    (["--robot", "panda", "--start-q", "0", "0", "0", "0.5", "0", "1", "0"], ["q4 = 0.5"]),
    (["--robot", "panda", "--start-q", "nan", "0", "0", "-1", "0", "1", "0"], ["nan"]),
    (["--robot", "panda", "--tray-offset", "-0.1"], ["-0.1"]),
    (["--robot", "panda", "--tray-offset", "nan"], ["nan"]),
    (["--out", "/nonexistent-dir/plan.csv"], ["/nonexistent-dir"]),
    (["--plot", "/nonexistent-dir/plan.png"], ["/nonexistent-dir"]),
    (["--out", "/"], ["/"]),
    (["--frobnicate"], ["--frobnicate"]),
    (["--radius"], ["--radius"]),
]
PLAN_CASES += CONFLICTS
CONTEXTS = [[], ["--json"], ["--method", "optimal", "--json"]]

OTHER_CASES = [
    ([], ["command"]),
    (["frobnicate"], ["frobnicate"]),
    (["check"], ["FILE.csv"]),
    (["check", "/nonexistent.csv"], ["/nonexistent.csv"]),
    (["check", "/nonexistent.csv", "--radius", "-1"], ["-1"]),
    (["check", "/etc/hostname"], ["/etc/hostname"]),
    (["check", "/etc/hostname", "--robot", "kuka"], ["kuka"]),
    (["verify", "/nonexistent.csv", "--radius", "0.008", "--height", "0.2"], ["/nonexistent.csv"]),
    (["verify", "/nonexistent.csv", "--height", "0.2"], ["--radius"]),
    (["verify", "x.csv", "--radius", "0.008", "--height", "nan"], ["nan"]),
    (["verify", "x.csv", "--radius", "abc", "--height", "0.2"], ["abc"]),
    (["sweep", "--out", "o.csv"], ["--tasks"]),
    (["sweep", "--grid", "dx=0.1", "--tasks", "t.csv", "--out", "o.csv"], ["--tasks"]),
    (["sweep", "--tasks", "/nonexistent.csv", "--out", "o.csv"], ["/nonexistent.csv"]),
    (["sweep", "--grid", "dx=0.1", "--out", "o.csv", "--jobs", "0"], ["0"]),
    (["sweep", "--grid", "dx=0.1", "--out", "o.csv", "--method", "bogus"], ["bogus"]),
    (["sweep", "--grid", "dx=0.1", "--out", "/nonexistent-dir/o.csv"], ["/nonexistent-dir"]),
    (["bench", "--suite", "bogus"], ["bogus"]),
    (["bench", "--out", "/etc/hostname"], ["/etc/hostname"]),
]
for spec, named in (("", "empty"), ("dx", "dx"), ("dq=1", "dq"), ("dx=a", "a"), ("dx=0:1", "0:1"), ("dx=0:1:0", "0"),
                    ("dx=0:1:2.5", "2.5"), ("dx=0:1:x", "x"), ("dx=1:2:3:4", "1:2:3:4"), (",,", "empty"), ("radius=0:1:-2", "-2"),
                    ("=1", "''")):
    OTHER_CASES.append((["sweep", "--grid", spec, "--out", "o.csv"], [named]))

CASES = [(["plan", *ctx, *argv], named) for argv, named in PLAN_CASES for ctx in CONTEXTS] + OTHER_CASES


def _spellings(named):
    """A flag may be named as given or as its quantity (--max-angular-jerk: "angular jerk
    limit"); a value as given or as Python prints it (1e999: inf)."""
    out = set()
    for n in named:
        n = n.lower()
        out.add(n)
        if n.startswith("--"):
            out.add(n[2:].replace("-", " ").replace("max ", ""))
        try:
            out.add(repr(float(n)))
        except ValueError:
            pass
    return out


def test_enough_cases():
    assert len(CASES) >= 200


@pytest.mark.filterwarnings("error::UserWarning", "error::RuntimeWarning")  # a warning would be a second line
@pytest.mark.parametrize("argv,named", CASES, ids=[" ".join(a)[:80] for a, _ in CASES])
def test_invalid_input_is_one_line_exit_2(argv, named, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and out == ""
    assert any(n in lines[0].lower() for n in _spellings(named)), (named, lines[0])
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("argv", [["check", "/etc/hostname"], ["plan", "--radius", "nan"], ["sweep", "--grid", "dx=a", "--out", "o.csv"]])
def test_real_process_stderr_is_one_line(argv, tmp_path):
    """The same in a real process: no warnings, no usage dump, on the real stderr."""
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "toptray.cli", *argv], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and p.stdout == "", p.stderr
