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


def nearest(U: np.ndarray, E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from every row of U to its nearest row of E (both in the unit box), and that
    row's index: the one measure of "how far from a test" the protocol uses.

    The squares are summed input by input, in order: the same bits as numpy's sum over the
    last axis for up to 7 inputs (its pairwise summation starts at 8), 5-7 times faster
    (a 3-D array reduced over a short last axis is slow), which is most of a minimax design.
    """
    d2 = (U[:, None, 0] - E[None, :, 0]) ** 2
    for k in range(1, U.shape[1]):
        d2 += (U[:, None, k] - E[None, :, k]) ** 2
    owner = np.argmin(d2, axis=1)
    return np.sqrt(d2[np.arange(len(U)), owner]), owner  # sqrt is monotonic: the same bits


def nearest_tested(points: np.ndarray, X: np.ndarray, bounds: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Unit-box distance from every point of the box to its nearest test, and that test's index.

    The largest distance over the candidates is the fill distance of the design: no narrow peak
    farther than that from every test can have left a trace in the data, whatever the model
    says.
    """
    return nearest(to_unit(points, bounds), to_unit(X, bounds))


def maximin_design(first: np.ndarray, candidates: np.ndarray, n: int, bounds: np.ndarray
                   ) -> np.ndarray:
    """`first`, then n - 1 candidates each farthest (unit box) from every point chosen so far."""
    design = [np.asarray(first, dtype=float)]
    dist, _ = nearest_tested(candidates, np.array(design), bounds)
    for _ in range(n - 1):
        design.append(candidates[int(np.argmax(dist))])
        dist = np.minimum(dist, nearest_tested(candidates, design[-1][None], bounds)[0])
    return np.array(design)


def minimax_design(first: np.ndarray, candidates: np.ndarray, n: int, bounds: np.ndarray,
                   iterations: int = 100) -> np.ndarray:
    """n points of the box whose fill distance over `candidates` is as small as found.

    The fill distance is what the evidence rule asks of the tests, and a maximin design,
    which pushes its points onto the faces, is poor at it: 8 maximin points leave 0.33-0.49
    of the unit square uncovered, 8 minimax points 0.26 (the optimal covering of a square by
    8 discs has radius 0.2603). Two starts, the maximin design from `first` over the
    candidates and the same over the candidates drawn a tenth toward the centre (off the
    faces); from each, every point steps 1 / (k + 2) toward the farthest candidate of its
    Voronoi cell (Badoiu & Clarkson's minimum-enclosing-ball iteration); the best design seen
    is kept. Plain numpy on one thread in a fixed order (no k-means: its threads reduce in
    the order they finish), so a resumed campaign recomputes the same design.
    """
    b = as_bounds(bounds)
    U, u0, unit = to_unit(candidates, b), to_unit(first, b)[0], np.array([[0.0, 1.0]] * len(b))
    best, best_fill = U[:n], np.inf
    for shrink in (1.0, 0.8):
        C = maximin_design(0.5 + shrink * (u0 - 0.5), 0.5 + shrink * (U - 0.5), n, unit)
        for k in range(iterations):
            dist, owner = nearest(U, C)
            if dist.max() < best_fill:
                best, best_fill = C.copy(), dist.max()
            for i in range(n):
                cell = np.flatnonzero(owner == i)
                if cell.size:
                    C[i] += (U[cell[np.argmax(dist[cell])]] - C[i]) / (k + 2)
    return from_unit(best, b)
