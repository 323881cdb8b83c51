"""The linear solver behind IPOPT's tray-level solves: MUMPS, or toptray's own sparse LDLᵀ.

Each IPOPT iteration factorizes the KKT matrix of the barrier problem,

.. math::

    K = \\begin{pmatrix} W + \\Sigma_x + \\delta_w I & J^T \\\\ J & -D_c \\end{pmatrix},

(W the Lagrangian's Hessian or its limited-memory BFGS approximation, Sigma the barrier terms,
J the constraint Jacobian, slacks included) and solves with it two to four times. On the
tray-level NLP (N = 15: 445 variables, 1190 constraints, K of order about 1650 with about
20000 nonzeros) MUMPS, the solver in CasADi's wheel, spends about 1.2 ms per factorization,
most of it fixed costs of a general-purpose multifrontal code on a matrix this small: about
two thirds of IPOPT's time (its timing statistics on the paper's experiment, 2026-12-23).

``"ldl"`` is a small C library (``toptray/native/kkt_ldl.c``) behind IPOPT's Pardiso calling
convention (IPOPT's ``linear_solver pardiso`` with ``pardisolib`` naming the library): a
minimum-degree ordering computed once per KKT pattern and process, an up-looking LDLᵀ
factorization without pivoting of K plus a static regularization of 1e-10 with the sign of
each diagonal entry (the quasi-definite form, so that no pivot order is needed), tiny pivots
replaced, the inertia from the signs of D (Sylvester's law), and iterative refinement of every
solve against K itself. Its header states the algorithm. It is IPOPT's linear solver by default
(``"auto"``): compiled with the system's C compiler (``$CC`` or ``cc``) into toptray's cache
(:mod:`toptray.compiled`) on first use, in well under a second, and MUMPS where no compiler
works; ``info["linear_solver"]`` says which.

Measured (2026-12-23, this 2-core VM, compiled stage functions both ways): the paper's
experiment with ``--true-cruise`` 36-38 ms of NLP instead of 61-66 ms with MUMPS (49 instead
of 72 ms with CasADi's evaluation), the same 23 + 3 iterations and T* (to 1e-14 relative); the
default plan 0.14 s instead of 0.26 s. On 68 tasks (48 grid tasks: six lines, r = 3-10 mm,
h = 0.15-0.3 m; 20 random) NLP time 35.0 -> 21.6 s (median ratio 0.66), 7 % more iterations,
the same statuses, T* equal to 1e-6 on 61 tasks and on the 7 others different local optima
(-0.02 % to +0.28 %, mean +0.004 % over all 68), as any change of rounding gives. The
exact-Hessian try with the adaptive barrier (IPOPT's "newton" try of a start, the third) keeps
MUMPS: from the cold guess of the paper's experiment it failed with the LDLᵀ (N = 6: the
1000-iteration cap; N = 15: restoration failed) where MUMPS took 244 and 290 iterations; a
static regularization of 1e-8 or 1e-12 failed on both, 1e-14 on N = 6 (N = 15: 178
iterations), and so did reporting tiny pivots to IPOPT as a singular matrix; the monotone
exact-Hessian try took the same 59 and 100 iterations with both. Since 2026-12-24 the symbolic
part of the factorization is done once in the analysis and the refinement's products are summed
per row: factorization 0.44 -> 0.35 ms, a refined solve 0.30 -> 0.22 ms on the paper
experiment's KKT matrices (docs/measurements.md). The refinement stops at a backward error of
1e-13 (REFINE_TOL; 1e-15 before 2026-12-24, when IPOPT still refined every solve once more
itself, see LDL_MIN_REFINEMENT_STEPS; IPOPT checks each solve's residual against its own 1e-10):
on the 88 tasks of toptray.ocp.NEAR_ATTEMPTS, run one after the other, NLP 15.2 -> 13.8 s
(median ratio 0.93), iterations -3.5 %, all optimal, T* +0.0014 % on average (-0.09 % to
+0.09 %); 1e-12 and 1e-11 gave 13.8 s too, with T* +0.0033 % and +0.0035 % on average. The
paper experiment's default plan: the same iterations and T*, its first solve 1-1.5 ms shorter.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

from .compiled import CompileError, _start, building_in_cache, cache_dir, cpu_identity, library_name

#: the linear solvers of :func:`toptray.ocp.get_ocp` (``"auto"``: ``"ldl"`` where the system's
#: C compiler builds it, else ``"mumps"``; see :func:`resolve`)
LINEAR_SOLVERS = ("auto", "mumps", "ldl")
#: the C source of the LDLᵀ library
SOURCE = Path(__file__).parent / "native" / "kkt_ldl.c"
#: its compiler flags (a plain C file: -O2 compiles it in a fraction of a second)
FLAGS = ("-O2", "-shared", "-fPIC")
LIBS = ("-lm", "-lpthread")


#: the flag of the library's variant that predicts the inertia of an iteration's unperturbed
#: KKT matrix (the header of kkt_ldl.c): where the iteration before needed IPOPT's Hessian
#: perturbation, the matrix is reported with a wrong inertia unfactorized, and IPOPT perturbs it
#: at once. Used for the tries of :data:`toptray.ocp.PREDICTED_INERTIA_TRIES` only (the
#: measurements there)
PREDICT_FLAGS = ("-DPREDICT_INERTIA=1",)


def _flags(predict: bool) -> tuple:
    """The compiler flags of the library (``predict``: of its variant with :data:`PREDICT_FLAGS`)."""
    return FLAGS + (PREDICT_FLAGS if predict else ())


def library_path(predict: bool = False) -> Path:
    """Where the compiled library (``predict``: its variant with :data:`PREDICT_FLAGS`) is (or
    would be) in the cache: named by a hash of the source and the flags
    (:func:`toptray.compiled.library_name`)."""
    key = SOURCE.read_bytes() + " ".join(_flags(predict) + LIBS).encode()
    return cache_dir() / library_name("kkt_ldl_predict" if predict else "kkt_ldl", key, cpu_identity())


def _loads(lib: Path) -> bool:
    """Whether ``lib`` loads and has the entry points IPOPT looks up (a file in the cache that
    does not, say one another machine's compiler wrote, is built again: IPOPT would otherwise
    reject every solve)."""
    try:
        so = ctypes.CDLL(str(lib))
        return all(hasattr(so, name) for name in ("pardisoinit", "pardiso", "pardiso_ipopt_newinterface"))
    except OSError:
        return False


def ldl_library(build: bool, predict: bool = False) -> Path | None:
    """The compiled LDLᵀ library (``predict``: its variant with :data:`PREDICT_FLAGS`): built
    into the cache first if it is missing (or does not load) and ``build``; None if it is
    missing and not ``build``. Raises :class:`~toptray.compiled.CompileError`."""
    lib = library_path(predict)
    if lib.exists() and _loads(lib):
        return lib
    if not build:
        return None
    cc = os.environ.get("CC", "cc")
    with building_in_cache() as tmp:
        part = tmp / lib.name
        proc = _start(cc, list(_flags(predict)), SOURCE, part, LIBS)
        _, err = proc.communicate()
        if proc.returncode != 0:
            raise CompileError(f"{cc} failed on {SOURCE.name}: {err.strip()[:200]}")
        if not _loads(part):
            raise CompileError(f"{cc} built {SOURCE.name}, but the library does not load")
        os.replace(part, lib)  # atomic, as for the stage functions
    return lib


#: IPOPT's refinement steps of the primal-dual system made after every solve with the LDLᵀ,
#: whatever its residual (IPOPT's default: 1; it still checks the residual of every solve and
#: refines as long as it is above ``residual_ratio_max``, 1e-10). The library refines each solve
#: against the unregularized K itself (to a backward error of 1e-13), so the step IPOPT adds is
#: one more solve that changes nothing but the rounding. Measured (2026-12-24, the paper's
#: experiment, compiled): the default plan's NLP 69 -> 58 ms, the same 23 + 3 + 53 iterations
#: and T* (1.268131 s); IPOPT's back solves in the free-middle re-solve 11 -> 5 ms
LDL_MIN_REFINEMENT_STEPS = 0


def ipopt_options(lib: Path | None) -> dict:
    """IPOPT's options for the LDLᵀ library ``lib`` (with :data:`LDL_MIN_REFINEMENT_STEPS`); none
    (MUMPS, IPOPT's default) for None."""
    if lib is None:
        return {}
    return {"ipopt.linear_solver": "pardiso", "ipopt.pardisolib": str(lib),
            "ipopt.min_refinement_steps": LDL_MIN_REFINEMENT_STEPS}


def resolve(linear_solver: str) -> Path | None:
    """The library IPOPT uses for the choice ``linear_solver`` (:data:`LINEAR_SOLVERS`), None for
    MUMPS: "ldl" builds it if need be (raises :class:`~toptray.compiled.CompileError` where it
    cannot); "auto" too, but falls back to MUMPS where it cannot. So the linear solver, and with
    it the plan, depends on whether the machine has a working C compiler, not on what the cache
    holds."""
    if linear_solver not in LINEAR_SOLVERS:
        raise ValueError(f"unknown linear solver {linear_solver!r}")
    if linear_solver == "mumps":
        return None
    try:
        return ldl_library(build=True)
    except CompileError:
        if linear_solver == "ldl":
            raise
        return None
