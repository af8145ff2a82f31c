"""Space-filling samples of a box and the unit-box scaling every model works in."""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import qmc

SAMPLERS = ("sobol", "lhs", "random")


def as_bounds(bounds: np.ndarray | list) -> np.ndarray:
    """Validate bounds as a (d, 2) float array with lower < upper in every dimension."""
    b = np.asarray(bounds, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or not np.all(b[:, 1] > b[:, 0]):
        raise ValueError(f"bounds must be (d, 2) with lower < upper, got {b.tolist()}")
    return b


def to_unit(X: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Map points of the box onto [0, 1]^d (length scales then mean the same in every input)."""
    b = as_bounds(bounds)
    return (np.atleast_2d(X) - b[:, 0]) / (b[:, 1] - b[:, 0])


def from_unit(U: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Inverse of `to_unit`."""
    b = as_bounds(bounds)
    return b[:, 0] + np.atleast_2d(U) * (b[:, 1] - b[:, 0])


Seed = int | np.random.SeedSequence | None


def sample_unit(n: int, d: int, method: str = "sobol", seed: Seed = None) -> np.ndarray:
    """n points of [0, 1]^d; Sobol' is scrambled with `seed` and drawn as a 2^m prefix.

    Drawing the next power of two and keeping the first n keeps Sobol' free of scipy's balance
    warning while staying a deterministic function of (n, d, seed).
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    rng = np.random.default_rng(seed)
    if method == "sobol":
        m = max(0, math.ceil(math.log2(n)))
        return qmc.Sobol(d, scramble=True, seed=rng).random_base2(m)[:n]
    if method == "lhs":
        return qmc.LatinHypercube(d, seed=rng).random(n)
    if method == "random":
        return rng.random((n, d))
    raise ValueError(f"sampler must be one of {SAMPLERS}, got {method!r}")


def sample(n: int, bounds: np.ndarray, method: str = "sobol", seed: Seed = None) -> np.ndarray:
    """n points of the box `bounds` (d x 2) drawn with `sample_unit`."""
    b = as_bounds(bounds)
    return from_unit(sample_unit(n, len(b), method, seed), b)
