"""Accuracy optimisation: correct synthesis parameters until the effector hits its target.

Interpolation synthesis is approximate: blending examples whose hand is at the grid nodes
puts the blended hand near, not at, the requested point (and limb-length enforcement moves
it again). The paper corrects the parameters iteratively. Here that is a damped
Gauss-Newton (Levenberg-Marquardt) solve, batched over N independent problems: each
iteration evaluates the model once for all N and, for the finite-difference Jacobian, p more
times (or, with ``method="broyden"``, only once after the first Jacobian, updating it by
rank-one Broyden steps). Parameters stay inside their bounds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Method", "Model", "SolveResult", "solve_params"]

Method = Literal["gauss-newton", "broyden"]
Model = Callable[[NDArray[np.float64]], ArrayLike]

# Marquardt damping: start small (nearly pure Gauss-Newton), x10 on a rejected step,
# /10 on an accepted one; the floor keeps J^T J + lambda D regular when a column vanishes.
_LAMBDA0 = 1e-3
_LAMBDA_MIN = 1e-9
_LAMBDA_MAX = 1e9
_DIAG_FLOOR = 1e-12


@dataclass(frozen=True)
class SolveResult:
    """Outcome of :func:`solve_params`, one row per problem.

    params: (N, p) corrected parameters (in the parameters' units), inside the bounds.
    residual: (N,) metres, distance between the model's effector and the target at ``params``.
    iterations: (N,) int, iterations the problem took (0 if the initial guess was good).
    converged: (N,) bool, ``residual <= tol``.
    """

    params: NDArray[np.float64]
    residual: NDArray[np.float64]
    iterations: NDArray[np.intp]
    converged: NDArray[np.bool_]


def _bounds(b: ArrayLike | None, p: int, fill: float, name: str) -> NDArray[np.float64]:
    if b is None:
        return np.full(p, fill)
    arr = np.asarray(b, dtype=np.float64)
    if arr.shape != (p,) or np.any(np.isnan(arr)):
        raise ValueError(f"Expected `{name}` to have shape ({p},) without NaN, got {arr.shape}")
    return arr


def _evaluate(model: Model, x: NDArray[np.float64], shape: tuple[int, int]) -> NDArray[np.float64]:
    f = np.asarray(model(x.copy()), dtype=np.float64)
    if f.shape != shape:
        raise ValueError(f"Expected the model to return shape {shape}, got {f.shape}")
    return f


def _jacobian(model: Model, x: NDArray[np.float64], f: NDArray[np.float64],
              lower: NDArray[np.float64], upper: NDArray[np.float64],
              step: float) -> NDArray[np.float64]:
    """Forward differences (N, m, p), stepping backwards where the upper bound is too close."""
    n, p = x.shape
    jac = np.empty((n, f.shape[1], p))
    for j in range(p):  # p model calls, each batched over all N problems
        h = step * np.maximum(1.0, np.abs(x[:, j]))
        h = np.where(x[:, j] + h > upper[j], -h, h)
        xj = x.copy()
        xj[:, j] += h
        jac[:, :, j] = (_evaluate(model, xj, f.shape) - f) / h[:, None]
    return jac


def solve_params(model: Model, target: ArrayLike, initial: ArrayLike | None = None,
                 lower: ArrayLike | None = None, upper: ArrayLike | None = None, *,
                 max_iter: int = 10, tol: float = 1e-4, method: Method = "gauss-newton",
                 step: float = 1e-4) -> SolveResult:
    """Find parameters whose synthesized effector position hits ``target``.

    model: maps params (N, p) to effector positions (N, m) metres, model space; it is called
        with the full batch every time, so row i is always problem i.
    target: (N, m) metres, model space (m = 3 for a hand position).
    initial: (N, p) starting parameters; default the target itself (needs p == m), the
        typical start when the parameters are the hand placement.
    lower, upper: (p,) bounds on the parameters, or None (unbounded); ±inf allowed.
    max_iter: iterations at most; tol: metres, a problem stops once its residual <= tol.
    method: "gauss-newton" (finite-difference Jacobian every iteration, p + 1 model calls)
        or "broyden" (one Jacobian, then rank-one updates, 1 model call an iteration).
    step: relative finite-difference step (times max(1, |param|)).
    Returns a :class:`SolveResult`. Every step is damped (Levenberg-Marquardt) and only
    accepted if it lowers that problem's residual, so residuals never increase.
    """
    tgt = np.asarray(target, dtype=np.float64)
    if tgt.ndim != 2 or tgt.shape[0] < 1 or tgt.shape[1] < 1:
        raise ValueError(f"Expected `target` to have shape (N, m), got {tgt.shape}")
    if not np.all(np.isfinite(tgt)):
        raise ValueError("Expected `target` to be finite")
    x0 = tgt if initial is None else np.asarray(initial, dtype=np.float64)
    if x0.ndim != 2 or x0.shape[0] != tgt.shape[0] or x0.shape[1] < 1:
        raise ValueError(f"Expected `initial` to have shape ({tgt.shape[0]}, p), got {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ValueError("Expected `initial` to be finite")
    n, p = x0.shape
    lo = _bounds(lower, p, -np.inf, "lower")
    hi = _bounds(upper, p, np.inf, "upper")
    if np.any(lo > hi):
        raise ValueError("Expected `lower` <= `upper`")
    if isinstance(max_iter, bool) or int(max_iter) != max_iter or max_iter < 0:
        raise ValueError(f"Expected `max_iter` to be an integer >= 0, got {max_iter}")
    if not (np.isfinite(tol) and tol > 0):
        raise ValueError(f"Expected `tol` to be a positive distance in metres, got {tol}")
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"Expected `step` to be > 0, got {step}")
    if method not in ("gauss-newton", "broyden"):
        raise ValueError(f"Unknown method {method!r}; use 'gauss-newton' or 'broyden'")

    x = np.clip(x0, lo, hi)
    f = _evaluate(model, x, tgt.shape)
    if not np.all(np.isfinite(f)):
        raise ValueError("The model returned non-finite effector positions at `initial`")
    r = f - tgt
    err = np.linalg.norm(r, axis=-1)
    lam = np.full(n, _LAMBDA0)
    iterations = np.zeros(n, dtype=np.intp)
    jac: NDArray[np.float64] | None = None
    eye = np.eye(p)

    for _ in range(int(max_iter)):
        active = err > tol
        if not active.any():
            break
        if jac is None or method == "gauss-newton":
            jac = _jacobian(model, x, f, lo, hi, step)
        jt = np.swapaxes(jac, -1, -2)                               # (N, p, m)
        jtj = jt @ jac                                              # (N, p, p)
        g = (jt @ r[..., None])[..., 0]                             # (N, p)
        diag = np.maximum(np.diagonal(jtj, axis1=-2, axis2=-1), _DIAG_FLOOR)
        a = jtj + lam[:, None, None] * diag[:, None, :] * eye
        delta = -np.linalg.solve(a, g[..., None])[..., 0]
        trial = np.where(active[:, None], np.clip(x + delta, lo, hi), x)
        f_new = _evaluate(model, trial, tgt.shape)
        r_new = f_new - tgt
        err_new = np.linalg.norm(r_new, axis=-1)
        ok = active & np.isfinite(err_new) & (err_new < err)
        if method == "broyden":
            # Rank-one secant update with the step actually taken (accepted or not).
            dx = trial - x
            dd = np.sum(dx * dx, axis=-1)
            use = active & np.all(np.isfinite(f_new), axis=-1) & (dd > 0)
            df = f_new - f
            resid = df - (jac @ dx[..., None])[..., 0]
            upd = resid[:, :, None] * dx[:, None, :] / np.where(use, dd, 1.0)[:, None, None]
            jac = jac + np.where(use[:, None, None], upd, 0.0)
        x = np.where(ok[:, None], trial, x)
        f = np.where(ok[:, None], f_new, f)
        r = np.where(ok[:, None], r_new, r)
        err = np.where(ok, err_new, err)
        lam = np.clip(np.where(ok, lam / 10.0, np.where(active, lam * 10.0, lam)),
                      _LAMBDA_MIN, _LAMBDA_MAX)
        iterations += active

    return SolveResult(params=x, residual=err, iterations=iterations, converged=err <= tol)
