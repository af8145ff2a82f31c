"""Independent reference: the HS equations of motion as one ODE system for scipy's solve_ivp.

Written straight from SPEC sections 2-4 (not from the package's step functions), so agreement
with the step-by-step simulator is evidence, not a tautology.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


def reference_responses(M, C, K, B, iota, accel, bw: dict, duration: float) -> dict[str, float]:
    """Peak |du|, peak |r| and dissipated energy for one PS element (B is (1, n))."""
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    b = B[0]
    A, beta, gamma, nexp = bw["A"], bw["beta"], bw["gamma"], bw["n"]
    deg = bw.get("degradation")

    def f_of(s):
        if deg is None or s <= deg["du1"]:
            return 1.0
        if s <= deg["du2"]:
            return 1 - (1 - deg["alpha"]) * (s - deg["du1"]) / (deg["du2"] - deg["du1"])
        return deg["alpha"]

    def rhs(t, y):
        x, v, r, s = y[:n], y[n : 2 * n], y[2 * n], y[2 * n + 1]
        du, ddu = b @ x, b @ v
        dr = (A * f_of(s) - (beta * np.sign(ddu * r) + gamma) * abs(r) ** nexp) * ddu
        ds = abs(ddu) if (abs(du) >= s and du * ddu > 0) else 0.0
        a = Minv @ (-M @ iota * accel(t) - C @ v - K @ x - b * r)
        return np.concatenate([v, a, [dr, ds, r * ddu]])

    t_eval = np.linspace(0.0, duration, int(duration / 1e-3) + 1)
    sol = solve_ivp(
        rhs, (0.0, duration), np.zeros(2 * n + 3), method="DOP853", t_eval=t_eval,
        rtol=1e-10, atol=1e-12, max_step=2e-3,
    )
    assert sol.success, sol.message
    du = B[0] @ sol.y[:n]
    return {
        "peak_du": float(np.abs(du).max()),
        "peak_r": float(np.abs(sol.y[2 * n]).max()),
        "energy": float(sol.y[2 * n + 2, -1]),
    }
