"""Explicit HS integrators: the displacement of step k+1 is known before the PS answers.

Neither needs the PS tangent during the test, which is what hybrid simulation requires:
- central difference (explicit Newmark, beta = 0, gamma = 1/2): conditionally stable;
- Chen & Ricles (2008) CR algorithm: explicit and unconditionally stable for linear and
  softening systems, with integration parameters from the initial (linearised) stiffness.
Both work on (n, ndof) batches: each row is an independent test, with the same bits as when
it runs alone (:func:`rowmul`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from sstp_ros.physics.structure import Structure


@njit(cache=True)
def rowmul(x: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``x @ a`` for (n, j) rows by a small (j, k) matrix, each entry summed in index order
    with no fused multiply-add: a row gets the same bits whatever n is. numpy's ``@`` does
    not promise that: OpenBLAS's kernels for n >= 2 fuse where its one-row path does not
    (seen on an AMD EPYC: 332 of 1200 entries differed in their last bits), and a Monte
    Carlo batch must equal its tests run one by one."""
    n, J = x.shape
    K = a.shape[1]
    out = np.empty((n, K))
    for i in range(n):
        for k in range(K):
            acc = x[i, 0] * a[0, k]
            for j in range(1, J):
                acc += x[i, j] * a[j, k]
            out[i, k] = acc
    return out


@dataclass(frozen=True, slots=True)
class NSState:
    u: np.ndarray  # (n, ndof) displacement [m]
    v: np.ndarray  # velocity [m/s]
    a: np.ndarray  # acceleration [m/s^2]


class _Explicit:
    def __init__(self, structure: Structure, dt: float):
        self.s = structure
        self.dt = dt
        self._Minv = np.linalg.inv(structure.M)
        # right-multiplied operands (rows times K^T), C-contiguous
        self._KT = np.ascontiguousarray(structure.K.T)
        self._CT = np.ascontiguousarray(structure.C.T)
        self._B = np.ascontiguousarray(structure.B)
        self._MinvT = np.ascontiguousarray(self._Minv.T)

    def start(self, n: int, force0: np.ndarray) -> NSState:
        """At rest with zero PS force; a0 from equilibrium with the ground force at t = 0."""
        z = np.zeros((n, self.s.n_dof))
        return NSState(z, z.copy(), rowmul(force0, self._MinvT))


class CentralDifference(_Explicit):
    def __init__(self, structure: Structure, dt: float):
        super().__init__(structure, dt)
        meff = structure.M + 0.5 * dt * structure.C
        self._Meff_invT = np.ascontiguousarray(np.linalg.inv(meff).T)

    def predict(self, st: NSState) -> np.ndarray:
        return st.u + self.dt * st.v + 0.5 * self.dt**2 * st.a

    def correct(self, st: NSState, u1: np.ndarray, r1: np.ndarray, f1: np.ndarray) -> NSState:
        """Close the step with the measured PS force r1 (n, m) and external force f1 (n, ndof)."""
        h = 0.5 * self.dt
        v_pred = st.v + h * st.a
        rhs = f1 - rowmul(u1, self._KT) - rowmul(r1, self._B) - rowmul(v_pred, self._CT)
        a1 = rowmul(rhs, self._Meff_invT)
        return NSState(u1, v_pred + h * a1, a1)


class ChenRicles(_Explicit):
    def __init__(self, structure: Structure, dt: float):
        super().__init__(structure, dt)
        s = structure
        lhs = 4 * s.M + 2 * dt * s.C + dt**2 * s.linear_stiffness
        self._alpha = 4 * np.linalg.solve(lhs, s.M)  # alpha1 = alpha2
        self._alphaT = np.ascontiguousarray(self._alpha.T)

    def predict(self, st: NSState) -> np.ndarray:
        return st.u + self.dt * st.v + self.dt**2 * rowmul(st.a, self._alphaT)

    def correct(self, st: NSState, u1: np.ndarray, r1: np.ndarray, f1: np.ndarray) -> NSState:
        v1 = st.v + self.dt * rowmul(st.a, self._alphaT)
        rhs = f1 - rowmul(u1, self._KT) - rowmul(r1, self._B) - rowmul(v1, self._CT)
        a1 = rowmul(rhs, self._MinvT)
        return NSState(u1, v1, a1)


INTEGRATORS = {"central_difference": CentralDifference, "chen_ricles": ChenRicles}


def make_integrator(name: str, structure: Structure, dt: float):
    try:
        return INTEGRATORS[name](structure, dt)
    except KeyError:
        known = sorted(INTEGRATORS)
        raise ValueError(f"unknown integrator {name!r}; choose from {known}") from None
