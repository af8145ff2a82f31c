"""The three scalar PS responses of a test: peak |du|, peak |r|, dissipated energy.

Computed incrementally from the measured (du, r) stream, so the offline simulator, the NS node
and a bag re-analysis all get them the same way, without storing histories for Monte Carlo.
Energy is the trapezoidal integral of r d(du) (the hysteresis loop area).
"""

from __future__ import annotations

import numpy as np

RESPONSE_NAMES = ("peak_du", "peak_r", "energy")


class ResponseTracker:
    def __init__(self, n: int, m: int):
        self.peak_du = np.zeros((n, m))
        self.peak_r = np.zeros((n, m))
        self.energy = np.zeros((n, m))
        self._du = np.zeros((n, m))
        self._r = np.zeros((n, m))

    def update(self, du: np.ndarray, r: np.ndarray) -> None:
        np.maximum(self.peak_du, np.abs(du), out=self.peak_du)
        np.maximum(self.peak_r, np.abs(r), out=self.peak_r)
        self.energy += 0.5 * (self._r + r) * (du - self._du)
        self._du, self._r = du, r

    def summary(self) -> dict[str, np.ndarray]:
        """(n,) arrays: worst element for the peaks, total over elements for the energy."""
        return {
            "peak_du": self.peak_du.max(axis=1),
            "peak_r": self.peak_r.max(axis=1),
            "energy": self.energy.sum(axis=1),
        }


def responses_from_history(du: np.ndarray, r: np.ndarray) -> dict[str, float]:
    """Responses of one recorded test from (T, m) histories starting after rest."""
    du, r = np.atleast_2d(du), np.atleast_2d(r)
    tracker = ResponseTracker(1, du.shape[1])
    for k in range(du.shape[0]):
        tracker.update(du[k][None], r[k][None])
    return {key: float(v[0]) for key, v in tracker.summary().items()}
