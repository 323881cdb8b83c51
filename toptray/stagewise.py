r"""The derivatives of a stage-wise NLP assembled from per-stage functions.

A direct-collocation NLP in the stage-wise order w = (x_0, u_0, x_1, u_1, ..., x_K) with the
rows g = (gap_0, path_0, gap_1, path_1, ..., final), gap_k = x_{k+1} - step(x_k, u_k, p) and
path_k = stage_path(x_k, u_k, p), and the objective sum_k h_k + reg ||j_k||^2, has a Lagrangian
Hessian that is block diagonal and a constraint Jacobian that is block bidiagonal
(:func:`stage_part_derivatives`). Here they are assembled from one SX Hessian and one SX
Jacobian of a single stage, mapped over the stages, for ``nlpsol``'s ``hess_lag`` and ``jac_g``
options: the robot NLP (:mod:`toptray.robot.ocp`) uses both, the tray-level NLP
(:mod:`toptray.ocp`) the Hessian, which CasADi would otherwise derive from the whole NLP when
the solver is built.
"""

from __future__ import annotations

import inspect
import marshal

import casadi as ca
import numpy as np


def stage_derivatives(step, stage_path, final, reg: float, hessian_parts: dict | None = None) -> dict:
    """:func:`stage_part_derivatives` and :func:`final_derivatives` in one dict."""
    return {**stage_part_derivatives(step, stage_path, reg, hessian_parts), **final_derivatives(final)}


def final_derivatives(final) -> dict:
    """The last state's pieces of the NLP's derivatives (see :func:`stage_part_derivatives`):
    {"final_hess": (x, P, lam_end) -> upper triangle, "final_jac": (x, P) -> Jacobian in x}."""
    xs, P = ca.SX.sym("x", final.size1_in(0)), ca.SX.sym("P", final.size1_in(1))
    lam_end = ca.SX.sym("le", final.size1_out(0))
    return {
        "final_hess": ca.Function("final_hess", [xs, P, lam_end], [ca.triu(ca.hessian(ca.dot(lam_end, final(xs, P)), xs)[0])]),
        "final_jac": ca.Function("final_jac", [xs, P], [ca.jacobian(final(xs, P), xs)]),
    }


def stage_part_derivatives(step, stage_path, reg: float, hessian_parts: dict | None = None) -> dict:
    r"""The per-stage pieces of the NLP's derivatives, as SX functions of one stage.

    Stage k's variables z_k = (x_k, u_k) are contiguous in the stage-wise vector w and enter only
    the gap ``x_{k+1} - step(x_k, u_k)``, the path rows ``stage_path(x_k, u_k)`` and the jerk
    regularization ``reg ||j_k||^2`` of the objective; x_{k+1} enters the gap linearly, and the
    last state only the final rows ``final(x_K)``. So with the constraint multipliers
    (lambda_gap,k, lambda_path,k, lambda_end) and sigma for the objective, the Lagrangian's
    Hessian is block diagonal,

    .. math::

        \nabla^2_{ww} L = \mathrm{diag}\big(\nabla^2_{z_k}(-\lambda_{gap,k}^T step + \lambda_{path,k}^T path
        + \sigma\, reg\, \|j_k\|^2)\ (k < K),\ \nabla^2_{x_K} \lambda_{end}^T final\big),

    and the constraint Jacobian block bidiagonal: (-d step/dz_k; d path/dz_k) and the identity
    in x_{k+1} for stage k's rows, d final/dx_K for the last ones.

    Returns {"stage_hess": (x, u, P, lam_gap, lam_path, sigma) -> upper triangle,
    "stage_jac": (x, u, P) -> Jacobian in z}; the last state's pieces are
    :func:`final_derivatives`.

    ``hessian_parts`` {name: path rows}: the stage Hessian as a tuple of functions
    ``stage_hess_<name>`` of the same inputs instead, the Hessian of the Lagrangian's terms of
    those rows each (the gaps and the regularization in the first part), whose sum
    :func:`stagewise_hessian` takes: the same matrix up to the rounding of the sum. Each part's
    compiled code is then small enough to stay in the processor's cache while it is evaluated
    for every stage (see :func:`toptray.robot.ocp.hessian_parts`)."""
    nxs, nus = step.size1_in(0), step.size1_in(1)
    n_path, npar = stage_path.size1_out(0), step.size1_in(2)
    xs, us, P = ca.SX.sym("x", nxs), ca.SX.sym("u", nus), ca.SX.sym("P", npar)
    lam_gap, lam_path, sigma = ca.SX.sym("lg", nxs), ca.SX.sym("lp", n_path), ca.SX.sym("sigma")
    z = ca.vertcat(xs, us)
    args = [xs, us, P, lam_gap, lam_path, sigma]
    rows = stage_path(xs, us, P)
    if hessian_parts is None:
        lag = -ca.dot(lam_gap, step(xs, us, P)) + ca.dot(lam_path, rows) + sigma * reg * ca.sumsqr(us[:nus - 1])
        hess = ca.Function("stage_hess", args, [ca.triu(ca.hessian(lag, z)[0])])
    else:
        own = -ca.dot(lam_gap, step(xs, us, P)) + sigma * reg * ca.sumsqr(us[:nus - 1])  # gaps and regularization
        hess = []
        for i, (name, part_rows) in enumerate(hessian_parts.items()):
            idx = [int(r) for r in part_rows]
            lag = ca.dot(lam_path[idx], rows[idx]) + (own if i == 0 else 0)
            hess.append(ca.Function(f"stage_hess_{name}", args, [ca.triu(ca.hessian(lag, z)[0])]))
        hess = tuple(hess)
    return {
        "stage_hess": hess,
        "stage_jac": ca.Function("stage_jac", [xs, us, P], [ca.vertcat(-ca.jacobian(step(xs, us, P), z),
                                                                       ca.jacobian(rows, z))]),
    }


def mapped(fn: ca.Function, K: int, threads: int) -> ca.Function:
    """``fn`` evaluated for K stages: on ``threads`` threads, or one after the other (1)."""
    return fn.map(K, "serial") if threads == 1 else fn.map(K, "thread", threads)


def mapped_constraints(step: ca.Function, stage_path: ca.Function, w: ca.MX, P: ca.MX, K: int, threads: int = 1):
    """The constraints of the K-stage NLP in the stage-wise vector ``w`` = [x_0, u_0, ..., x_K]:
    stage k's gap x_{k+1} - step(x_k, u_k, P) followed by its path rows stage_path(x_k, u_k, P),
    for all k (column-major: [gap_0; path_0; gap_1; ...]), with both stage functions mapped
    over the stages (:func:`mapped`); and the last state x_K. Returns (g, x_K)."""
    nxs, nus = step.size1_in(0), step.size1_in(1)
    stride = nxs + nus
    Z = ca.reshape(w[:K * stride], stride, K)
    X, U = ca.horzcat(Z[:nxs, :], w[K * stride:]), Z[nxs:, :]
    Pm = ca.repmat(P, 1, K)
    gaps = X[:, 1:] - mapped(step, K, threads)(X[:, :-1], U, Pm)
    paths = mapped(stage_path, K, threads)(X[:, :-1], U, Pm)
    return ca.vec(ca.vertcat(gaps, paths)), X[:, K]


def _stage_sizes(d: dict) -> tuple[int, int, int, int, int]:
    """(state, input, parameter, path rows, final rows) sizes of :func:`stage_derivatives`."""
    h = d["stage_hess"][0] if isinstance(d["stage_hess"], tuple) else d["stage_hess"]
    return h.size1_in(0), h.size1_in(1), h.size1_in(2), h.size1_in(4), d["final_hess"].size1_in(2)


def stagewise_hessian(d: dict, K: int, threads: int = 2) -> ca.Function:
    """The Lagrangian's Hessian (upper triangle) of the K-stage NLP from the pieces ``d`` of
    :func:`stage_derivatives`: the stage Hessian evaluated for all stages at once (``map`` on
    ``threads`` threads; a tuple of parts, each for all stages in turn, summed), the blocks on
    the diagonal. Inputs (w, p, lam_f, lam_g) as ``nlpsol``'s ``hess_lag`` option. For the
    Panda (22 stages) this costs 0.4 of CasADi's Hessian of the whole MX graph."""
    nxs, nus, npar, n_path, n_end = _stage_sizes(d)
    stride, rows = nxs + nus, nxs + n_path
    w, Pm, lam_f = ca.MX.sym("w", K * stride + nxs), ca.MX.sym("p", npar), ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", K * rows + n_end)
    Z = ca.reshape(w[:K * stride], stride, K)
    LAM = ca.reshape(lam_g[:K * rows], rows, K)
    parts = d["stage_hess"] if isinstance(d["stage_hess"], tuple) else (d["stage_hess"],)
    args = (Z[:nxs, :], Z[nxs:, :], ca.repmat(Pm, 1, K), LAM[:nxs, :], LAM[nxs:, :], ca.repmat(lam_f, 1, K))
    blocks = sum((mapped(part, K, threads)(*args) for part in parts[1:]), mapped(parts[0], K, threads)(*args))
    H = ca.diagcat(*ca.horzsplit(blocks, stride), d["final_hess"](w[K * stride:], Pm, lam_g[K * rows:]))
    return ca.Function("nlp_hess_l", [w, Pm, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


def stagewise_jacobian(d: dict, K: int, w: ca.MX, P: ca.MX, g: ca.MX, threads: int = 2) -> ca.Function:
    """The constraint Jacobian of the K-stage NLP from the pieces ``d`` of
    :func:`stage_derivatives`: the stage Jacobian mapped over the stages, the gaps' identity in
    x_{k+1} a constant. Inputs and outputs (w, p) -> (g, jac_g_x) as ``nlpsol``'s ``jac_g``
    option, with ``g`` the NLP's constraint expression in ``w`` and ``P``."""
    nxs, nus, _, n_path, n_end = _stage_sizes(d)
    stride, rows = nxs + nus, nxs + n_path
    Z = ca.reshape(w[:K * stride], stride, K)
    blocks = mapped(d["stage_jac"], K, threads)(Z[:nxs, :], Z[nxs:, :], ca.repmat(P, 1, K))
    J = ca.diagcat(*ca.horzsplit(blocks, stride))  # the stage blocks, (rows x stride) each
    J = ca.vertcat(ca.horzcat(J, ca.MX(K * rows, nxs)),
                   ca.horzcat(ca.MX(n_end, K * stride), d["final_jac"](w[K * stride:], P)))
    r = np.concatenate([k * rows + np.arange(nxs) for k in range(K)])
    c = np.concatenate([(k + 1) * stride + np.arange(nxs) for k in range(K)])
    ident = ca.DM(ca.Sparsity.triplet(K * rows + n_end, K * stride + nxs, r.tolist(), c.tolist()), 1.0)
    return ca.Function("nlp_jac_g", [w, P], [g, J + ident], ["x", "p"], ["g", "jac_g_x"])


def no_final_rows(nxs: int, npar: int) -> ca.Function:
    """The ``final`` function of an NLP without final rows (the tray-level NLP: its end
    conditions are bounds): (x, P) -> a 0 x 1 vector, for :func:`stage_derivatives`."""
    return ca.Function("final", [ca.SX.sym("x", nxs), ca.SX.sym("P", npar)], [ca.SX(0, 1)])


def derivation_key(step, stage_path, reg: float, parts: dict | None = None) -> bytes:
    """What determines the stage functions and :func:`stage_part_derivatives`' functions of them:
    the serialized stage functions (6 ms; the derived Hessian's serialization takes 0.4 s),
    ``reg``, the Hessian's parts and the code deriving them; with CasADi's version
    (:func:`~toptray.compiled.library_name`) the cache key of their compiled libraries."""
    try:
        code = inspect.getsource(stage_part_derivatives).encode()
    except (OSError, TypeError):  # no source shipped: the compiled code object (with line numbers)
        code = marshal.dumps(stage_part_derivatives.__code__)
    return (step.serialize() + stage_path.serialize() + repr(float(reg)) + repr(parts)).encode() + code
