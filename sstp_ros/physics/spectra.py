"""Linear elastic response spectra (pseudo-acceleration), vectorised over records and periods.

Newmark average-acceleration (unconditionally stable, no period error to speak of at
dt/T <= 0.05) on every (record, period) oscillator at once.
"""

from __future__ import annotations

import numpy as np


def pseudo_acceleration_spectrum(
    ag: np.ndarray, dt: float, periods: np.ndarray, zeta: float = 0.05
) -> np.ndarray:
    """Sa(T) = w^2 max|u| for u'' + 2 zeta w u' + w^2 u = -ag; ag (n, T) -> (n, len(periods))."""
    ag = np.atleast_2d(ag)
    w = 2 * np.pi / np.asarray(periods, float)[None, :]
    c, k = 2 * zeta * w, w**2
    k_eff = k + 2 * c / dt + 4 / dt**2
    u = np.zeros((ag.shape[0], w.shape[1]))
    v = u.copy()
    a = np.broadcast_to(-ag[:, :1], u.shape).copy()  # at rest: u'' = -ag(0)
    peak = u.copy()
    for i in range(1, ag.shape[1]):
        p = -ag[:, i : i + 1] + (4 / dt**2 * u + 4 / dt * v + a) + c * (2 / dt * u + v)
        u_new = p / k_eff
        v_new = 2 / dt * (u_new - u) - v
        a = 4 / dt**2 * (u_new - u) - 4 / dt * v - a
        u, v = u_new, v_new
        np.maximum(peak, np.abs(u), out=peak)
    return k * peak
