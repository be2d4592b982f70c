"""A quadratic surrogate of the cost: the proposal an optimiser adds to its samples once per generation.

Adopted from the peer that won the optimiser comparison (issue 13, item 3): nevergrad's NGOpt, which in low
dimension runs CMA-ES under a "meta-model" (nevergrad ``MetaModel``, ``metamodel.learn_on_k_best``). The
idea, as used here:

1. Take the ``k = (n + 1)(n + 2) / 2`` best points evaluated so far: exactly as many as a full quadratic in
   ``n`` variables has coefficients, so the model interpolates them (least squares where they are
   degenerate).
2. Fit ``q(z) = c + b.z + sum_{i <= j} a_ij z_i z_j`` in coordinates centred on the points' mean and scaled
   by their spread, with the costs normalised to [0, 1].
3. Trust the model only if it ranks the ``k`` points strictly as the cost does (nevergrad's test; with as
   many points as coefficients the model interpolates them, so this refuses ties and degenerate designs).
4. Minimise it inside the box the ``k`` points span (a trust region: the model is an interpolant, not to
   be extrapolated), from the best point, by L-BFGS-B with the exact gradient.
5. Propose the minimiser only if the model predicts it better than the best point, and it is not one of
   the ``k`` points.

Where nevergrad minimises the model without bounds (Powell from the points' centre, its proposal then
clipped to the search box) this keeps it inside the points' box: an indefinite quadratic has no finite
minimum, and a proposal far outside the sampled region would be an extrapolation. Everything is
deterministic: the same points give the same proposal.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

__all__ = ["sample_size", "propose"]


def sample_size(n: int) -> int:
    """The points a quadratic in ``n`` variables needs: ``(n + 1)(n + 2) / 2`` (28 for the 6 PID gains)."""
    return (n + 1) * (n + 2) // 2


def _features(Z: np.ndarray) -> np.ndarray:
    """Rows ``[1, z_1 .. z_n, z_i z_j for i <= j]`` of the points ``Z`` (k, n)."""
    iu, ju = np.triu_indices(Z.shape[1])
    return np.hstack([np.ones((Z.shape[0], 1)), Z, Z[:, iu] * Z[:, ju]])


def propose(points: np.ndarray, costs: np.ndarray) -> np.ndarray | None:
    """The quadratic model's minimiser among ``points``, or None when the model is not to be trusted.

    Parameters
    ----------
    points : ndarray, shape (m, n)
        Evaluated points (any coordinates; the optimisers pass the unit box), m >= :func:`sample_size` (n).
    costs : ndarray, shape (m,)
        Their costs, finite.

    Returns
    -------
    ndarray of shape (n,) or None
        A point inside the box the best ``sample_size(n)`` points span, predicted better than the best of
        them; None when there are too few points, the costs are all equal, the model misranks the points,
        or it predicts no improvement.

    Raises
    ------
    ValueError
        Points not a 2-D array, or costs not one finite value per point.
    """
    X = np.asarray(points, dtype=np.float64)
    f = np.asarray(costs, dtype=np.float64)
    if X.ndim != 2:
        raise ValueError(f"points: expected shape (m, n), got {X.shape}")
    m, n = X.shape
    if f.shape != (m,) or not np.all(np.isfinite(f)):
        raise ValueError(f"costs: expected {m} finite values for the {m} points, got shape {f.shape}")
    k = sample_size(n)
    if m < k:
        return None
    best = np.argsort(f, kind="stable")[:k]
    X, f = X[best], f[best]
    if not f[-1] > f[0]:
        return None
    centre = X.mean(axis=0)
    scale = float(np.max(np.abs(X - centre)))
    if not scale > 0.0:
        return None
    Z = (X - centre) / scale
    y = (f - f[0]) / (f[-1] - f[0])
    design = _features(Z)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    fitted = design @ coef
    if not np.all(np.diff(fitted) > 0.0):  # the model must rank the points as the cost does
        return None
    b = coef[1 : n + 1]
    iu, ju = np.triu_indices(n)
    A = np.zeros((n, n))
    A[iu, ju] = coef[n + 1 :]
    H = A + A.T  # q(z) = c + b.z + z.A.z, gradient b + (A + A^T) z

    def model(z: np.ndarray) -> tuple[float, np.ndarray]:
        return float(coef[0] + b @ z + z @ A @ z), b + H @ z

    z_lo, z_hi = Z.min(axis=0), Z.max(axis=0)
    res = minimize(model, Z[0], jac=True, method="L-BFGS-B", bounds=np.column_stack([z_lo, z_hi]))
    z = np.clip(res.x, z_lo, z_hi)
    if not model(z)[0] < fitted[0]:
        return None
    if np.min(np.max(np.abs(Z - z), axis=1)) < 1e-9:  # a point already evaluated
        return None
    return centre + scale * z
