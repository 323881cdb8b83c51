"""toptray's sparse LDLᵀ behind IPOPT's Pardiso interface (toptray.linear_solver,
toptray/native/kkt_ldl.c): against LAPACK (numpy) on KKT matrices of IPOPT's form, called the
way IPOPT calls it; planned with, the paper's experiment against MUMPS; the CLI's choice."""

import ctypes
import json

import numpy as np
import pytest

from toptray import cli, paper_task, plan
from toptray.compiled import CompileError
from toptray.linear_solver import ldl_library
from toptray.ocp import get_ocp


@pytest.fixture(scope="module")
def ldl():
    try:
        path = ldl_library(build=True)
    except CompileError as exc:
        pytest.skip(f"no C compiler: {exc}")
    return LdlCalls(ctypes.CDLL(str(path)))


class LdlCalls:
    """The library's entry points with IPOPT's arguments (phase 11, 22, 33, -1; mtype -2; the
    upper triangle in 1-based CSR)."""

    def __init__(self, lib):
        self.lib = lib
        self.pt = (ctypes.c_void_p * 64)()
        self.iparm = (ctypes.c_int * 64)()
        self.dparm = (ctypes.c_double * 64)()
        err = ctypes.c_int(0)
        mtype, solver = ctypes.c_int(-2), ctypes.c_int(0)
        lib.pardisoinit(self.pt, ctypes.byref(mtype), ctypes.byref(solver), self.iparm, self.dparm, ctypes.byref(err))
        assert err.value == 0

    def call(self, phase, K_upper, rhs=None):
        n = K_upper.shape[0]
        rows, cols = np.nonzero(np.triu(K_upper))
        order = np.lexsort((cols, rows))
        rows, cols = rows[order], cols[order]
        self._keep = (
            np.ascontiguousarray(K_upper[rows, cols], dtype=np.float64),
            np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))]).astype(np.int32) + 1,
            (cols + 1).astype(np.int32),
        )
        a, ia, ja = self._keep
        b = np.zeros((1, n)) if rhs is None else np.array(np.atleast_2d(rhs.T), dtype=np.float64, order="C")  # (a copy: overwritten)
        x = np.zeros_like(b)
        ints = [ctypes.c_int(v) for v in (1, 1, -2, phase, n, 0, b.shape[0], 0)]
        err = ctypes.c_int(0)
        dp = ctypes.POINTER(ctypes.c_double)
        ip = ctypes.POINTER(ctypes.c_int)
        self.lib.pardiso(self.pt, *(ctypes.byref(v) for v in ints[:5]), a.ctypes.data_as(dp), ia.ctypes.data_as(ip),
                         ja.ctypes.data_as(ip), ctypes.byref(ints[5]), ctypes.byref(ints[6]), self.iparm,
                         ctypes.byref(ints[7]), b.ctypes.data_as(dp), x.ctypes.data_as(dp), ctypes.byref(err),
                         self.dparm)
        return err.value, b.T

    def solve(self, K, rhs):
        """Analysis, factorization, solve: (solution, (positive, negative) eigenvalues)."""
        for phase in (11, 22):
            err, _ = self.call(phase, K)
            assert err == 0
        inertia = (self.iparm[21], self.iparm[22])
        err, x = self.call(33, K, rhs)
        assert err == 0
        return x, inertia

    def free(self, n):
        self.call(-1, np.eye(n))


def backward_error(K, x, b):
    norm = np.max(np.sum(np.abs(K), axis=1))
    return np.max(np.abs(K @ x - b)) / (norm * np.max(np.abs(x)) + np.max(np.abs(b)))


def kkt(rng, n, m, indefinite=False, zero_diagonal_primal=0):
    """IPOPT's augmented system [[W + Sigma, J^T], [J, 0]] (W sparse, stage-like bands; Sigma
    barrier terms from 1e-6 to 1e6; some primal rows with no diagonal at all)."""
    W = np.zeros((n, n))
    for i in range(n):
        for j in range(i, min(n, i + 4)):
            W[i, j] = W[j, i] = rng.normal()
    W += np.diag(np.abs(W).sum(axis=1) + 1.0) if not indefinite else 0.0
    W += np.diag(10.0 ** rng.uniform(-6, 6, size=n))
    for i in rng.choice(n, size=zero_diagonal_primal, replace=False):
        W[i, i] = 0.0
    J = np.zeros((m, n))
    for r in range(m):
        cols = rng.choice(n, size=5, replace=False)
        J[r, cols] = rng.normal(size=5)
    return np.block([[W, J.T], [J, np.zeros((m, m))]])


@pytest.mark.parametrize("seed", range(6))
def test_ldl_solves_kkt_systems_like_lapack_and_counts_their_inertia(ldl, seed):
    """K x = b solved with a backward error |K x - b|_inf / (|K|_inf |x|_inf + |b|_inf) below
    1e-12 (the library refines each solve against K itself to 1e-13 in the same measure; the
    factor 10 for numpy's own rounding of the residual), and as numpy.linalg.solve (LAPACK's LU
    with partial pivoting) to within 1e-11 cond(K) relative (two backward-stable solutions
    differ by at most about cond(K) times their backward errors, here up to 1e-13, times a
    factor of the matrix's order for the norms); the inertia (IPOPT's
    iparm[21], iparm[22]) equals the count of the signs of numpy's eigenvalues, for positive
    definite and for indefinite Hessian blocks (the second is what IPOPT's inertia correction
    relies on), with and without primal rows that have no diagonal entry. Two right-hand sides
    at once."""
    rng = np.random.default_rng(seed)
    n, m = 60, 25
    K = kkt(rng, n, m, indefinite=seed % 2 == 1, zero_diagonal_primal=3 if seed >= 4 else 0)
    eig = np.linalg.eigvalsh(K)
    assume_regular = np.min(np.abs(eig)) > 1e-6
    assert assume_regular, "test matrix too close to singular"
    b = rng.normal(size=(n + m, 2))
    x, inertia = ldl.solve(K, b)
    assert backward_error(K, x, b) <= 1e-12
    ref = np.linalg.solve(K, b)
    assert np.max(np.abs(x - ref)) <= 1e-11 * np.linalg.cond(K) * np.max(np.abs(ref))
    assert inertia == (int(np.sum(eig > 0)), int(np.sum(eig < 0)))
    ldl.free(n + m)


def test_ldl_reuses_its_ordering_for_a_pattern_and_not_for_another(ldl):
    """Two matrices of one pattern (the ordering cached after the first analysis) and one of
    another, analysed in turn: each solved to a backward error below 1e-12 (as above)."""
    rng = np.random.default_rng(7)
    A = kkt(rng, 40, 15)
    B = A.copy()
    B[np.nonzero(A)] *= rng.uniform(0.5, 2.0, size=np.count_nonzero(A))
    B = np.triu(B) + np.triu(B, 1).T
    C = kkt(rng, 40, 15)
    for K in (A, B, C, A):
        b = rng.normal(size=55)
        x, _ = ldl.solve(K, b)
        assert backward_error(K, x[:, 0], b) <= 1e-12
        ldl.free(55)


@pytest.fixture(scope="module")
def ldl_predicting():
    try:
        path = ldl_library(build=True, predict=True)
    except CompileError as exc:
        pytest.skip(f"no C compiler: {exc}")
    return LdlCalls(ctypes.CDLL(str(path)))


def eigen_inertia(K):
    eig = np.linalg.eigvalsh(K)
    return int(np.sum(eig > 0)), int(np.sum(eig < 0))


@pytest.mark.parametrize("predicting", [False, True])
def test_the_predicting_ldl_reports_a_new_matrix_after_a_retried_one_unfactorized(ldl, ldl_predicting, predicting):
    """IPOPT's sequence of calls (kkt_ldl.c, PREDICT_INERTIA): an iteration's matrix K1 (an
    indefinite Hessian block) and its retry K1 + delta I on the Hessian block (only the diagonal
    changed) are factorized, with the inertia of numpy's eigenvalues; the next iteration's K2
    (the entries off the diagonal changed, the same pattern), after an iteration of two calls,
    is reported by the predicting variant with all eigenvalues negative and not factorized,
    yet solved with a backward error below 1e-12 (as in the test above: it is factorized
    first); its retry K2 + delta I, and a new matrix after an iteration of one call, are
    factorized again with their true inertia. The plain library reports every matrix's true
    inertia."""
    lib = ldl_predicting if predicting else ldl
    rng = np.random.default_rng(3)
    n, m = 60, 25
    K1 = kkt(rng, n, m, indefinite=True)
    shift = np.diag(np.r_[np.full(n, 10.0 * np.max(np.abs(K1))), np.zeros(m)])

    def changed(K):
        B = K.copy()
        B[np.nonzero(K)] *= rng.uniform(0.5, 2.0, size=np.count_nonzero(K))
        return np.triu(B) + np.triu(B, 1).T

    K2 = changed(K1)
    K3 = changed(K2)
    K4 = changed(K3)
    assert eigen_inertia(K1)[1] > m, "test matrix: its unperturbed inertia must be wrong"
    assert lib.call(11, K1)[0] == 0
    expected = [(K1, False), (K1 + shift, False), (K2, True), (K2 + shift, False), (K3, True), (K4, False)]
    for K, predicted in expected:
        assert lib.call(22, K)[0] == 0
        inertia = (lib.iparm[21], lib.iparm[22])
        if predicted and predicting:
            assert inertia == (0, n + m)
            b = rng.normal(size=n + m)
            err, x = lib.call(33, K, b)
            assert err == 0 and backward_error(K, x[:, 0], b) <= 1e-12
        else:
            assert inertia == eigen_inertia(K)
    lib.free(n + m)


def test_the_paper_experiment_with_the_ldl_is_the_mumps_plan():
    """The paper's experiment planned with toptray's LDLᵀ and with MUMPS: both optimal and
    verified at 1 kHz, the same number of iterations in each round and the same T* to 1e-9
    relative (IPOPT's tolerance of 1e-9 on both solves of the same local optimum; measured:
    4e-15)."""
    try:
        ldl_library(build=True)
    except CompileError as exc:
        pytest.skip(f"no C compiler: {exc}")
    mine = plan(paper_task(), "optimal", linear_solver="ldl", free_middle=False)
    ref = plan(paper_task(), "optimal", linear_solver="mumps", free_middle=False)
    assert mine.info["linear_solver"] == "ldl" and ref.info["linear_solver"] == "mumps"
    assert mine.status.value == ref.status.value == "optimal" and mine.check.passed and ref.check.passed
    assert [r["iterations"] for r in mine.info["rounds"]] == [r["iterations"] for r in ref.info["rounds"]]
    assert abs(mine.duration / ref.duration - 1) <= 1e-9


def run(args, capsys):
    code = cli.main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.mark.parametrize("args, says", [
    (["--solver", "fatrop", "--linear-solver", "ldl"], "linear solver 'ldl' is IPOPT's"),
    (["--method", "paper", "--linear-solver", "mumps"], "apply to --method optimal, not 'paper'"),
    (["--robot", "panda", "--linear-solver", "mumps"], "--linear-solver mumps applies to tray-level plans"),
])
def test_cli_linear_solver_out_of_place_exit_2(args, says, capsys):
    code, out, err = run(["plan", *args], capsys)
    assert code == 2 and out == "" and says in err and err.count("\n") == 1


def test_without_a_compiler_auto_is_mumps_and_ldl_exit_2(tmp_path, monkeypatch, capsys):
    """With an empty cache and no working compiler the default falls back to MUMPS (the plan is
    made and says so); asking for ldl is a one-line error naming the compiler."""
    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    get_ocp.cache_clear()
    try:
        code, out, err = run(["plan", "--true-cruise", "--json"], capsys)
        assert code == 0, err
        assert json.loads(out)["info"]["linear_solver"] == "mumps"
        code, out, err = run(["plan", "--linear-solver", "ldl"], capsys)
        assert code == 2 and out == "" and "no-such-compiler" in err and err.count("\n") == 1
    finally:
        get_ocp.cache_clear()


def test_a_library_in_the_cache_that_does_not_load_is_built_again(tmp_path, monkeypatch):
    """A truncated file under the library's name (a crashed copy, another machine's build) is
    not handed to IPOPT, which would reject every solve: it is built again, and then loads."""
    from toptray import linear_solver

    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path))
    path = linear_solver.library_path()
    path.write_bytes(b"\x7fELF truncated")
    assert linear_solver.ldl_library(build=False) is None
    try:
        built = linear_solver.ldl_library(build=True)
    except CompileError as exc:
        pytest.skip(f"no C compiler: {exc}")
    assert built == path and ctypes.CDLL(str(built)).pardiso
