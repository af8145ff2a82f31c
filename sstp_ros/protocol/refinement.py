"""Climb every local maximum the data show before trusting that the best test is the maximum.

A narrow peak next to a broad decoy is usually *seen* by some test long before it is found: in
48 campaigns on 2-D functions of the decoy family (bench/decoy_family.py), 45 had a test within
two peak widths of the peak, yet only 22 found it (docs/protocol.md). The global Kriging, its
length scales fitted to the decoy, explains that test as a shoulder, and EI relative to the
decoy's higher maximum never goes back. Here each test that is higher than its neighbours gets
its own question, asked of a short-length-scale model: how much could the function rise within
`radius` of it? That is EI relative to the test's own value (not to the global maximum),
normalised by |mu*| like the protocol's EI, so one threshold serves both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .acquisition import log_normalised_ei
from .design import from_unit, nearest, sample_unit, to_unit


@dataclass
class LocalStep:
    """The best local-EI point around one data local maximum."""

    centre: int  # index of the tested point (a local maximum of the data)
    x: np.ndarray  # where the function could rise most above that test
    log_ei: float  # log(EI relative to y[centre] / |mu*|) at x


class FineScale:
    """The global Kriging's mean, with the variance of a fine-scale residual Kriging added:
    what the global model may be missing between the tests, as large as its own leave-one-out
    residuals say."""

    def __init__(self, coarse, fine) -> None:
        self.coarse, self.fine = coarse, fine

    def predict(self, X: np.ndarray, return_std: bool = True) -> tuple[np.ndarray, np.ndarray]:
        mu, sd = self.coarse.predict(X, return_std=True)
        return mu, np.hypot(sd, self.fine.predict(X, return_std=True)[1])


def data_local_maxima(U: np.ndarray, y: np.ndarray, k: int) -> np.ndarray:
    """Indices of the tests at least as high as each of their k nearest tests (unit box)."""
    if len(y) <= 1:
        return np.arange(len(y))
    dist = np.sqrt(((U[:, None, :] - U[None, :, :]) ** 2).sum(axis=-1))
    np.fill_diagonal(dist, np.inf)
    near = np.argsort(dist, axis=1)[:, : min(k, len(y) - 1)]
    return np.flatnonzero(np.all(y[:, None] >= y[near], axis=1))


def local_steps(model, bounds: np.ndarray, X: np.ndarray, y: np.ndarray, mu_star: float, *,
                radius: float, seed: np.random.SeedSequence, n_points: int = 512,
                min_distance: float = 1e-3, scale_floor: float = 1e-12) -> list[LocalStep]:
    """For every data local maximum i: the point within `radius` (unit box) of X[i] where EI
    relative to y[i] under `model` is largest, highest first.

    The candidates are a Sobol' ball around each centre (clipped to the box), so that the
    search is as fine near a narrow peak in 4-D as in 2-D.
    """
    U = to_unit(X, bounds)
    d = U.shape[1]
    ball = 2.0 * sample_unit(n_points, d, seed=seed) - 1.0
    ball = ball[np.linalg.norm(ball, axis=1) <= 1.0] * radius
    log_scale = np.log(max(abs(mu_star), scale_floor))
    steps = []
    for i in data_local_maxima(U, y, 2 * d):
        C = np.clip(U[i] + ball, 0.0, 1.0)
        C = C[nearest(C, U)[0] >= min_distance]
        if len(C) == 0:
            continue
        mu, sd = model.predict(from_unit(C, bounds), return_std=True)
        score = (log_normalised_ei(mu, sd, y[i], scale_floor)
                 + np.log(max(abs(y[i]), scale_floor)) - log_scale)
        best = int(np.argmax(score))
        steps.append(LocalStep(centre=int(i), x=from_unit(C[best], bounds)[0],
                               log_ei=float(score[best])))
    return sorted(steps, key=lambda s: -s.log_ei)

