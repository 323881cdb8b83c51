"""``toptray bench``: results folder, resumable tables, figures, metadata."""

import csv
import json

from toptray import cli
from toptray.bench import ResultTable


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_quick_bench_writes_tables_figures_meta_and_resumes(tmp_path, capsys):
    out = tmp_path / "res"
    assert cli.main(["bench", "--quick", "--out", str(out)]) == 0
    capsys.readouterr()
    for name in ("efficiency_map.csv", "experiment.csv", "meta.json", "efficiency_map_optimal.png", "efficiency_map_paper.png",
                 "sensitivity.csv", "sensitivity.png", "solver.csv", "solver.png", "robot_map.csv", "efficiency_map_robot.png",
                 "steep_lines.csv", "steep_lines.png"):
        assert (out / name).is_file(), name
    emap = rows(out / "efficiency_map.csv")
    assert len(emap) == 4
    # optimal is never slower than scurve and passes the check on every grid point
    for r in emap:
        assert r["optimal_check"] == "True" and float(r["optimal_reduction_pct"]) >= -0.1
    exp = {r["case"]: r for r in rows(out / "experiment.csv")}
    assert exp["r8_paper-as-printed"]["check"] == "False"  # Eq. 2 as printed is not feasible
    assert exp["r8_optimal"]["check"] == "True"
    # sensitivity: a looser limit never makes the optimum slower; the ratio column is against cold IPOPT
    sens = {(r["parameter"], float(r["value"])): r for r in rows(out / "sensitivity.csv")}
    for p in ("velocity", "acceleration"):
        assert float(sens[(p, 2.0)]["optimal_duration"]) <= float(sens[(p, 0.5)]["optimal_duration"]) * (1 + 1e-3)
    assert "tipping" in sens[("slenderness", 0.008)]["optimal_binds"]
    solver = {(r["solver"], r["start"]): r for r in rows(out / "solver.csv")}
    assert float(solver[("ipopt", "cold")]["ratio_vs_cold"]) == 1.0
    assert solver[("ipopt", "paper")]["check"] == "True"
    # robot map: the joint-space plan passes both checks; it can only add constraints, so it is
    # never faster than the tray-level optimum beyond the 0.5 % mesh effect of test_robot_plan
    (robot,) = rows(out / "robot_map.csv")
    assert robot["robot_check"] == "True"
    assert float(robot["robot_over_tray_pct"]) >= -0.5
    # and with the tray kept level it passes too, never faster than the S-curve (the level-tray
    # optimum; 2e-4 for the lean the level band allows, LEVEL_FASTER_TOL of test_robot_plan), and
    # slower than the tilting robot plan: tilting pays on the robot too (21.2 % on this 0.2 m line)
    assert robot["robot_level_check"] == "True"
    assert float(robot["robot_level_duration"]) >= float(robot["scurve_duration"]) * (1 - 2e-4)
    assert float(robot["robot_tilt_gain_pct"]) > 0
    # steep lines: on -80 deg the default plan keeps the cold start's optimum, 4.6 % faster than
    # its start chain without it (the same solve as the cold start alone: equal to rounding); on
    # a line that is not steep the default is that chain
    steep = {int(r["elevation_deg"]): r for r in rows(out / "steep_lines.csv")}
    assert steep[-80]["steep"] == "True" and steep[30]["steep"] == "False"
    for r in steep.values():
        assert r["default_status"] == r["paper_chain_status"] == "optimal"
        assert float(r["default_vs_paper_chain_pct"]) <= 0.0
    assert float(steep[-80]["default_duration"]) <= float(steep[-80]["cold_duration"]) * (1 + 1e-9)
    assert float(steep[30]["default_vs_paper_chain_pct"]) == 0.0
    # an interrupted run: drop the last finished case, run again: only it is redone
    lines = (out / "efficiency_map.csv").read_text().splitlines(keepends=True)
    (out / "efficiency_map.csv").write_text("".join(lines[:-1]))
    assert cli.main(["bench", "--quick", "--out", str(out), "--suite", "efficiency_map"]) == 0
    again = rows(out / "efficiency_map.csv")
    assert len(again) == 4 and len({(r["dx"], r["dz"]) for r in again}) == 4
    assert again[:3] == emap[:3]  # finished cases kept as they were
    runs = json.loads((out / "meta.json").read_text())["runs"]
    assert len(runs) == 2
    assert all(r["machine_probe_ms"] > 0 for r in runs)  # the machine's speed at each run's start


def test_result_table_drops_a_partial_last_line(tmp_path):
    """A run killed mid-write leaves an unterminated line: it is not a finished case."""
    table = ResultTable(str(tmp_path / "t.csv"), ["a", "b"], ["a"])
    table.append({"a": 1, "b": 2.5})
    with open(table.path, "a") as f:
        f.write("2,3")  # no newline: the write was interrupted
    assert table.done() == {("1",)}
    table.append({"a": 2, "b": 4.0})
    assert [r["b"] for r in table.rows()] == ["2.5", "4"]


def test_interleaved_plans_make_one_plan_of_each_variant_in_turn(monkeypatch):
    """The solve-time benchmarks time their variants in turn (a, b, a, b, ...), so that a drift
    of the machine's speed weighs on every variant alike; each gets its own medians."""
    import toptray
    from toptray.bench.solver import interleaved_plans

    order = []

    class Fake:
        def __init__(self, t):
            self.info = {"rounds": [{"solve_time": t}, {"solve_time": 1.0}]}

    def fake_plan(task, method, **opts):
        order.append(opts["tag"])
        return Fake(len(order))

    monkeypatch.setattr(toptray, "plan", fake_plan)
    out = interleaved_plans("task", {"a": {"tag": "a"}, "b": {"tag": "b"}}, 3)
    assert order == ["a", "b"] * 3
    # NLP times: the rounds' sum, 1 + (1, 3, 5) for a and 1 + (2, 4, 6) for b
    assert out["a"][1] == 4.0 and out["b"][1] == 5.0 and out["a"][0].info["rounds"][0]["solve_time"] == 5
