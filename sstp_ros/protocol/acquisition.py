"""Normalised expected improvement (paper eq. 9), evaluated in log space, and its maximisation.

EI_j(x)/mu*_j with mu*_j the predicted maximum over the candidates compares discrepancies of
different units on one scale. Plain EI underflows to exactly 0 over most of the domain once a
model is confident, so the argmax becomes a tie among zeros; log EI (Ament et al. 2023, "log-h")
stays finite and ordered everywhere, and the stopping test is log(EI/|mu*|) < log(tol).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.special import erfcx, log_ndtr

from .design import from_unit, nearest, to_unit

_C1 = 0.5 * np.log(2 * np.pi)  # log sqrt(2 pi)
_C2 = 0.5 * np.log(np.pi / 2)  # log sqrt(pi / 2)
_ASYMPTOTIC = -1.0 / np.sqrt(np.finfo(float).eps)


def _log1mexp(a: np.ndarray) -> np.ndarray:
    """log(1 - exp(a)) for a < 0 without cancellation (Maechler 2012)."""
    return np.where(a > -np.log(2.0), np.log(-np.expm1(a)), np.log1p(-np.exp(a)))


def log_h(z: np.ndarray) -> np.ndarray:
    """log(phi(z) + z Phi(z)), the log of EI/sigma at standardised improvement z.

    Three branches (Ament et al. 2023, eq. 9): direct for z > -1; an erfcx form for moderately
    negative z; the asymptote -z^2/2 - log sqrt(2 pi) - 2 log|z| where even that cancels.
    """
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    hi = z > -1.0
    mid = ~hi & (z > _ASYMPTOTIC)
    lo = ~hi & ~mid
    zh = z[hi]
    out[hi] = np.log(np.exp(-0.5 * zh**2 - _C1) + zh * np.exp(log_ndtr(zh)))
    zm = z[mid]
    out[mid] = -0.5 * zm**2 - _C1 + _log1mexp(np.log(erfcx(-zm / np.sqrt(2)) * np.abs(zm)) + _C2)
    zl = z[lo]
    out[lo] = -0.5 * zl**2 - _C1 - 2.0 * np.log(np.abs(zl))
    return out


def log_normalised_ei(mu: np.ndarray, sigma: np.ndarray, mu_star: float,
                      scale_floor: float = 1e-12) -> np.ndarray:
    """log(EI(x)/|mu*|) for maximisation, EI = (mu - mu*) Phi(z') + sigma phi(z').

    `scale_floor` guards |mu*| ~ 0 (a discrepancy that is zero everywhere so far): the divisor
    never drops below it, so EI is not blown up into an artificial winner. Points with sigma = 0
    get the smallest positive sigma, which ranks them by how far below mu* they are.
    """
    sigma = np.maximum(np.asarray(sigma, dtype=float), np.finfo(float).tiny)
    z = (np.asarray(mu, dtype=float) - mu_star) / sigma
    return np.log(sigma) + log_h(z) - np.log(max(abs(mu_star), scale_floor))


@dataclass
class Acquisition:
    """The maximiser of normalised EI for one model, and the predicted maximum it is relative to."""

    x: np.ndarray  # next test point maximising EI_j / |mu*_j|
    log_ei: float  # log(EI_j / |mu*_j|) at x
    x_star: np.ndarray  # where the predicted mean is largest
    mu_star: float  # mu*_j


def _local_max(fun: Callable[[np.ndarray], float], u0: np.ndarray) -> tuple[np.ndarray, float]:
    """Maximise fun over the unit box from u0 (L-BFGS-B, finite-difference gradient)."""
    res = minimize(lambda u: -fun(u), u0, method="L-BFGS-B", bounds=[(0.0, 1.0)] * len(u0))
    u = np.clip(res.x, 0.0, 1.0)
    return u, -float(res.fun)


def maximise_ei(model, bounds: np.ndarray, candidates: np.ndarray, *, n_refine: int = 3,
                exclude: np.ndarray | None = None, min_distance: float = 0.0,
                scale_floor: float = 1e-12) -> Acquisition:
    """Maximise normalised EI over `candidates` (n x d, in the box), then refine locally.

    mu* is first refined by maximising the mean from the best candidate, so that EI is taken
    relative to the model's maximum rather than to the candidate grid's. EI is then refined
    from its `n_refine` best candidates. Candidates and refined points closer than
    `min_distance` (unit-box Euclidean) to a row of `exclude` (already-tested points) are
    rejected: with a nugget, EI can stay positive on a tested point and retesting it adds
    little.
    """
    U = to_unit(candidates, bounds)
    mu, sd = model.predict(candidates, return_std=True)
    i_star = int(np.argmax(mu))

    def mean(u: np.ndarray) -> float:
        return float(model.predict(from_unit(u, bounds))[0])

    u_star, mu_star = _local_max(mean, U[i_star])
    if mu_star < mu[i_star]:
        u_star, mu_star = U[i_star], float(mu[i_star])

    def log_ei(u: np.ndarray) -> float:
        m, s = model.predict(from_unit(u, bounds), return_std=True)
        return float(log_normalised_ei(m, s, mu_star, scale_floor)[0])

    def admissible(u: np.ndarray) -> np.ndarray:
        if exclude is None or len(exclude) == 0 or min_distance <= 0:
            return np.ones(len(u), dtype=bool)
        return nearest(u, to_unit(exclude, bounds))[0] >= min_distance

    scores = log_normalised_ei(mu, sd, mu_star, scale_floor)
    scores[~admissible(U)] = -np.inf
    order = np.argsort(-scores)
    best_u, best = U[order[0]], float(scores[order[0]])
    for i in order[:n_refine]:
        if not np.isfinite(scores[i]):
            break
        u, val = _local_max(log_ei, U[i])
        if val > best and admissible(u[None])[0]:
            best_u, best = u, val
    return Acquisition(x=from_unit(best_u, bounds)[0], log_ei=best,
                       x_star=from_unit(u_star, bounds)[0], mu_star=mu_star)
