"""The tray-level NLP over compiled stage functions (toptray.ocp, derivatives "compiled" and
"cached"): the same values as CasADi's evaluation of the whole NLP bit for bit, so the same
plan; one set of libraries for every mesh size; the CLI's --compile reaches it."""

import json

import numpy as np
import pytest

from toptray import cli, paper_task, plan
from toptray.ocp import COMPILED_TRAY_FUNCTIONS, NP, TrayOCP, get_ocp


def run(args, capsys):
    code = cli.main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.fixture
def fresh_ocps():
    """No NLP built before the test is reused in it, and none built in it (with the test's cache
    folder or a spy) outlives it."""
    get_ocp.cache_clear()
    yield
    get_ocp.cache_clear()


def _outputs(fn, *args):
    out = fn(*args)
    return out if isinstance(out, tuple) else (out,)


def test_compiled_tray_functions_equal_casadis_and_serve_every_mesh(tmp_path, monkeypatch):
    """Compiled with the system's C compiler (compiled.FLAGS: one operation per statement in
    CasADi's order, no fused multiply-add), the stage functions give CasADi's values bit for
    bit: the constraints, their Jacobian (which CasADi derives from the whole SX graph, the
    compiled NLP from the stage Jacobian), the Hessian, the objective and its gradient, at random
    points. One compile serves N = 3 and 6 (the stage functions do not depend on N); once there,
    the libraries load without the compiler (CC set to a missing program), and
    derivatives="cached" uses them, CasADi's evaluation before they exist."""
    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path))
    before = TrayOCP(3, derivatives="cached")
    assert before.derivatives == "sx" and not list(tmp_path.glob("tray_stage_*.so"))
    fresh = TrayOCP(6, derivatives="compiled")
    assert fresh.derivatives == "compiled"
    assert len(list(tmp_path.glob("tray_stage_*.so"))) == len(COMPILED_TRAY_FUNCTIONS)  # (and the LDL library, toptray.linear_solver)
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    for N in (3, 6):
        ref, found = TrayOCP(N), TrayOCP(N, derivatives="cached")
        assert ref.derivatives == "sx" and found.derivatives == "compiled"
        rng = np.random.default_rng(N)
        w, p = rng.normal(size=ref.nw), rng.uniform(0.1, 1.0, size=NP)
        lam_f, lam_g = rng.uniform(0.1, 2.0), rng.normal(size=ref.ng)
        for name, args in (("nlp_g", (w, p)), ("nlp_jac_g", (w, p)), ("nlp_hess_l", (w, p, lam_f, lam_g)),
                           ("nlp_f", (w, p)), ("nlp_grad_f", (w, p))):
            mine = _outputs(found.solver.get_function(name), *args)
            theirs = _outputs(ref.solver.get_function(name), *args)
            for a, b in zip(mine, theirs, strict=True):
                assert a.sparsity().is_equal(b.sparsity()), name
                assert np.array_equal(a.full(), b.full()), name


def test_the_compiled_tray_plan_is_the_plan(tmp_path, monkeypatch, fresh_ocps):
    """compile=True: the paper's experiment planned over the compiled stage functions is the plan
    of CasADi's evaluation, every 1 kHz sample bit for bit, with the same solves; info says
    which evaluation was used."""
    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path))
    ref = plan(paper_task(), "optimal", compile=False)
    mine = plan(paper_task(), "optimal", compile=True)
    assert ref.info["derivatives"] == "sx" and mine.info["derivatives"] == "compiled"
    assert mine.ok and mine.duration == ref.duration
    assert [r["iterations"] for r in mine.info["rounds"]] == [r["iterations"] for r in ref.info["rounds"]]
    a, b = mine.trajectory.sample_1khz(), ref.trajectory.sample_1khz()
    for column in ("position", "velocity", "acceleration", "jerk", "rotation", "omega", "alpha"):
        assert np.array_equal(getattr(a, column), getattr(b, column)), column


def test_cli_compile_reaches_the_tray_nlp(monkeypatch, capsys, fresh_ocps):
    """toptray plan --compile builds the tray-level NLP with derivatives "compiled". The compiler
    is replaced by a spy that returns the functions unchanged (the compiled values are tested
    above), so this checks the wiring, and that nothing is written to the cache."""
    from toptray import compiled

    calls = []
    monkeypatch.setattr(compiled, "cached_or_compiled", lambda names, keys, build: calls.append(list(names)) or build())
    code, out, err = run(["plan", "--compile", "--json"], capsys)
    assert code == 0, err
    obj = json.loads(out)
    assert obj["check_passed"] and obj["info"]["derivatives"] == "compiled"
    # the same functions for both NLPs: the true-cruise one and the free-middle one
    # (toptray.planners.optimal, step 6)
    assert calls == [list(COMPILED_TRAY_FUNCTIONS)] * 2 and obj["info"]["middle"]["free"]


def test_cli_compile_without_a_compiler_exit_2(tmp_path, monkeypatch, capsys, fresh_ocps):
    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    code, out, err = run(["plan", "--compile"], capsys)
    assert code == 2 and out == ""
    assert "needs a working C compiler" in err and "no-such-compiler" in err and err.count("\n") == 1


def test_cli_compile_applies_to_the_optimal_method_only(capsys):
    code, out, err = run(["plan", "--method", "paper", "--compile"], capsys)
    assert code == 2 and out == ""
    assert "--compile and --linear-solver apply to --method optimal, not 'paper'" in err and err.count("\n") == 1


def test_by_default_the_tray_nlp_is_compiled_where_a_compiler_works(tmp_path, monkeypatch, fresh_ocps):
    """compile=None (toptray.planners.optimal.DEFAULT_DERIVATIVES, "auto"): with an empty cache
    and no working compiler the plan is CasADi's evaluation and the compile is not tried again
    for the next NLP of the process (the failure is remembered); with the compiler the libraries
    are compiled into the cache and the plan is made over them, bit for bit CasADi's."""
    from toptray import compiled

    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setattr(compiled, "_IF_POSSIBLE_FAILED", set())
    starts = []
    real_start = compiled._start
    monkeypatch.setattr(compiled, "_start", lambda *a, **k: starts.append(a[2]) or real_start(*a, **k))
    without = plan(paper_task(), "optimal", linear_solver="mumps")
    assert without.ok and without.info["derivatives"] == "sx"
    assert not list(tmp_path.glob("tray_stage_*.so"))
    # one attempt for the first NLP (a failed start of the compiler), none for the free-middle NLP
    assert len(starts) == 1 and len(compiled._IF_POSSIBLE_FAILED) == 1
    monkeypatch.delenv("CC")
    get_ocp.cache_clear()
    mine = plan(paper_task(), "optimal", linear_solver="mumps")
    assert mine.ok and mine.info["derivatives"] == "compiled"
    assert len(list(tmp_path.glob("tray_stage_*.so"))) == len(COMPILED_TRAY_FUNCTIONS)
    assert mine.duration == without.duration
    assert np.array_equal(mine.trajectory.sample_1khz().position, without.trajectory.sample_1khz().position)


def test_a_cache_that_cannot_be_written_falls_back_by_default_and_is_named_when_asked_for(
        tmp_path, monkeypatch, capsys, fresh_ocps):
    """TOPTRAY_CACHE below a regular file (no folder can be made there; root ignores file
    modes, so a read-only folder would not do): the default plan is made with CasADi's
    evaluation and MUMPS, what a machine without a compiler gets; --compile gives exit 2 naming
    the folder, not a traceback or another file's error."""
    from toptray import compiled

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("TOPTRAY_CACHE", str(blocker / "cache"))
    monkeypatch.setattr(compiled, "_IF_POSSIBLE_FAILED", set())
    res = plan(paper_task(), "optimal")
    assert res.ok and res.info["derivatives"] == "sx" and res.info["linear_solver"] == "mumps"
    code, out, err = run(["plan", "--compile"], capsys)
    assert code == 2 and out == "" and str(blocker / "cache") in err and "Traceback" not in err
