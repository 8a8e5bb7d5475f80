"""Dense reference maximisation of an acquisition: a 100^3 grid, then L-BFGS-B from its best."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize


def dense_maximum(objective, dim: int = 3, per_axis: int = 100, n_polish: int = 20) -> float:
    axis = (np.arange(per_axis) + 0.5) / per_axis
    grid = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), -1).reshape(-1, dim)
    axis_edges = np.linspace(0.0, 1.0, 11)
    edges = np.stack(np.meshgrid(*([axis_edges] * dim), indexing="ij"), -1).reshape(-1, dim)
    grid = np.vstack([grid, edges])
    values = np.concatenate([objective.value(chunk) for chunk in np.array_split(grid, 50)])
    best = grid[np.argsort(-values)[:n_polish]]
    top = float(values.max())
    for start in best:
        res = minimize(
            lambda z: tuple(-a for a in _vg(objective, z)),
            start,
            jac=True,
            method="L-BFGS-B",
            bounds=[(0.0, 1.0)] * dim,
            options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 500},
        )
        top = max(top, float(objective.value(np.clip(res.x, 0, 1)[None])[0]))
    return top


def _vg(objective, z):
    v, g = objective.value_and_grad(z[None])
    return float(v[0]), g[0]
