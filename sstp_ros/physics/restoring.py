"""Restoring-force models of a PS element: linear, Bouc-Wen, Bouc-Wen with stiffness decay.

All models are rate independent, so a step is integrated along the elongation path from the
previous to the new displacement (linear in between), with RK4 sub-steps small compared with
the yield displacement. Arrays are (n, m): n independent tests (batch) by m PS elements. The
state carries the dissipated energy E' = r du' so that loop area is an output, not a guess.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sstp_ros.config import BoucWenConfig, LinearConfig


@dataclass(frozen=True, slots=True)
class SpecimenState:
    du: np.ndarray  # elongation [m]
    r: np.ndarray  # restoring force [N]
    s: np.ndarray  # running peak of |du| [m] (damage memory)
    energy: np.ndarray  # dissipated energy, integral of r d(du) [J]


def virgin_state(n: int, m: int) -> SpecimenState:
    z = np.zeros((n, m))
    return SpecimenState(z, z.copy(), z.copy(), z.copy())


class RestoringModel(Protocol):
    def advance(self, state: SpecimenState, du_new: np.ndarray) -> SpecimenState: ...


@dataclass(frozen=True)
class LinearElastic:
    k: np.ndarray  # (m,)

    def advance(self, state: SpecimenState, du_new: np.ndarray) -> SpecimenState:
        r = self.k * du_new
        energy = state.energy + 0.5 * (state.r + r) * (du_new - state.du)
        return SpecimenState(du_new, r, np.maximum(state.s, np.abs(du_new)), energy)


@dataclass(frozen=True)
class BoucWen:
    """r' = (A f(s) - (beta sign(du' r) + gamma) |r|^n) du'; f = 1 for the classical model."""

    A: np.ndarray
    beta: np.ndarray
    gamma: np.ndarray
    n: np.ndarray
    du1: np.ndarray  # inf when there is no degradation
    du2: np.ndarray
    alpha: np.ndarray
    max_substep: float = 0.02  # sub-step length as a fraction of the yield displacement

    @property
    def ultimate_force(self) -> np.ndarray:
        """Asymptotic force of the virgin spring under monotonic loading: (A/(beta+gamma))^(1/n)."""
        return (self.A / (self.beta + self.gamma)) ** (1.0 / self.n)

    def degradation(self, s: np.ndarray) -> np.ndarray:
        """f(s): 1 up to du1, linear down to alpha at du2, alpha beyond."""
        return 1.0 - self._slope * np.minimum(np.maximum(s - self._du1, 0.0), self._width)

    def __post_init__(self):
        # f(s) = 1 - slope * clip(s - du1, 0, width); slope = 0 for the classical model
        degrading = np.isfinite(self.du1)
        du1 = np.where(degrading, self.du1, 0.0)
        width = np.where(degrading, self.du2, 1.0) - du1
        object.__setattr__(self, "_du1", du1)
        object.__setattr__(self, "_width", np.where(degrading, width, 0.0))
        object.__setattr__(self, "_slope", np.where(degrading, (1 - self.alpha) / width, 0.0))
        object.__setattr__(self, "_linear_n", bool(np.all(self.n == 1.0)))

    def _rate(self, r, du, s0, step, sign_step):
        """d(r, E)/d(lambda) along du(lambda) = du0 + lambda * step."""
        f = self.degradation(np.maximum(s0, np.abs(du)))
        abs_r = np.abs(r) if self._linear_n else np.abs(r) ** self.n
        hyst = (self.beta * (sign_step * np.sign(r)) + self.gamma) * abs_r
        return (self.A * f - hyst) * step, r * step

    def advance(self, state: SpecimenState, du_new: np.ndarray) -> SpecimenState:
        total = du_new - state.du
        du_yield = self.ultimate_force / self.A
        n_sub = max(1, int(np.ceil(np.max(np.abs(total) / (self.max_substep * du_yield)))))
        h = total / n_sub
        sh = np.sign(h)
        r, e, du, s0 = state.r, state.energy, state.du, state.s
        for _ in range(n_sub):
            mid = du + 0.5 * h
            k1r, k1e = self._rate(r, du, s0, h, sh)
            k2r, k2e = self._rate(r + 0.5 * k1r, mid, s0, h, sh)
            k3r, k3e = self._rate(r + 0.5 * k2r, mid, s0, h, sh)
            k4r, k4e = self._rate(r + k3r, du + h, s0, h, sh)
            r = r + (k1r + 2 * k2r + 2 * k3r + k4r) / 6
            e = e + (k1e + 2 * k2e + 2 * k3e + k4e) / 6
            du = du + h
            s0 = np.maximum(s0, np.abs(du))
        return SpecimenState(du_new, r, np.maximum(s0, np.abs(du_new)), e)


def build_restoring(cfgs: Sequence[BoucWenConfig | LinearConfig]) -> BoucWen | LinearElastic:
    """One vectorised model over the m elements (they must share a model type)."""
    kinds = {c.type for c in cfgs}
    if len(kinds) != 1:
        raise ValueError(f"PS elements must share one restoring-model type, got {sorted(kinds)}")
    if kinds == {"linear"}:
        return LinearElastic(np.array([c.k for c in cfgs]))

    def col(get):
        return np.array([get(c) for c in cfgs], dtype=float)

    return BoucWen(
        A=col(lambda c: c.A),
        beta=col(lambda c: c.beta),
        gamma=col(lambda c: c.gamma),
        n=col(lambda c: c.n),
        du1=col(lambda c: c.degradation.du1 if c.degradation else np.inf),
        du2=col(lambda c: c.degradation.du2 if c.degradation else np.inf),
        alpha=col(lambda c: c.degradation.alpha if c.degradation else 1.0),
    )
