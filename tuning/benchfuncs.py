"""Standard optimiser test functions, vectorised over populations ``X`` of shape (n, dim) -> (n,).

Bounds are the ones of the PSO benchmark standard of Bratton and Kennedy (2007, "Defining a standard for
particle swarm optimization"): Sphere [-100, 100], Rosenbrock [-30, 30], Rastrigin [-5.12, 5.12],
Griewank [-600, 600], Ackley [-32.768, 32.768]. Every minimum is f = 0, at x = 0 except Rosenbrock (x = 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tuning.optimizer import Bounds

__all__ = ["BenchFunction", "sphere", "rosenbrock", "rastrigin", "griewank", "ackley", "FUNCTIONS"]


def _pop(X: np.ndarray) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2:
        raise ValueError(f"X: expected a population of shape (n, dim), got {X.shape}")
    return X


def sphere(X: np.ndarray) -> np.ndarray:
    """``sum x_i^2``."""
    X = _pop(X)
    return np.sum(X * X, axis=1)


def rosenbrock(X: np.ndarray) -> np.ndarray:
    """``sum_{i<dim} 100 (x_{i+1} - x_i^2)^2 + (1 - x_i)^2`` (dim >= 2)."""
    X = _pop(X)
    if X.shape[1] < 2:
        raise ValueError(f"rosenbrock: needs dim >= 2, got {X.shape[1]}")
    a, b = X[:, :-1], X[:, 1:]
    return np.sum(100.0 * (b - a * a) ** 2 + (1.0 - a) ** 2, axis=1)


def rastrigin(X: np.ndarray) -> np.ndarray:
    """``10 dim + sum x_i^2 - 10 cos(2 pi x_i)``."""
    X = _pop(X)
    return 10.0 * X.shape[1] + np.sum(X * X - 10.0 * np.cos(2.0 * np.pi * X), axis=1)


def griewank(X: np.ndarray) -> np.ndarray:
    """``1 + sum x_i^2 / 4000 - prod cos(x_i / sqrt(i))``, i = 1..dim."""
    X = _pop(X)
    i = np.sqrt(np.arange(1, X.shape[1] + 1, dtype=np.float64))
    return 1.0 + np.sum(X * X, axis=1) / 4000.0 - np.prod(np.cos(X / i), axis=1)


def ackley(X: np.ndarray) -> np.ndarray:
    """``-20 exp(-0.2 sqrt(mean x_i^2)) - exp(mean cos(2 pi x_i)) + 20 + e``."""
    X = _pop(X)
    return (
        -20.0 * np.exp(-0.2 * np.sqrt(np.mean(X * X, axis=1)))
        - np.exp(np.mean(np.cos(2.0 * np.pi * X), axis=1))
        + 20.0
        + math.e
    )


@dataclass(frozen=True)
class BenchFunction:
    """A test function with its usual box and known minimum.

    Attributes
    ----------
    name : str
    func : callable
        Population function ``(n, dim) -> (n,)``.
    lo, hi : float
        Box per dimension.
    x_min : float
        Coordinate of the minimiser in every dimension.
    f_min : float
        Minimum value.
    """

    name: str
    func: Callable[[np.ndarray], np.ndarray]
    lo: float
    hi: float
    x_min: float
    f_min: float = 0.0

    def bounds(self, dim: int) -> Bounds:
        """The box in ``dim`` dimensions."""
        if dim < 1:
            raise ValueError(f"dim: expected an integer >= 1, got {dim}")
        return Bounds(np.full(dim, self.lo), np.full(dim, self.hi))

    def minimiser(self, dim: int) -> np.ndarray:
        """The known minimiser in ``dim`` dimensions."""
        return np.full(dim, self.x_min)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return self.func(X)


FUNCTIONS: dict[str, BenchFunction] = {
    f.name: f
    for f in (
        BenchFunction("sphere", sphere, -100.0, 100.0, 0.0),
        BenchFunction("rosenbrock", rosenbrock, -30.0, 30.0, 1.0),
        BenchFunction("rastrigin", rastrigin, -5.12, 5.12, 0.0),
        BenchFunction("griewank", griewank, -600.0, 600.0, 0.0),
        BenchFunction("ackley", ackley, -32.768, 32.768, 0.0),
    )
}
