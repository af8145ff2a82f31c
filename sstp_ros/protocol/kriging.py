"""Universal Kriging (paper eqs. 2-6) with the estimation choices UQLab makes.

Y(x) = f(x)^T beta + sigma^2 Z(x): beta by generalised least squares, sigma^2 in closed form, so
only the correlation hyperparameters (anisotropic length scales, optionally the nugget) are
optimised, on the concentrated (profile) likelihood or the closed-form leave-one-out error.
Inputs live in the unit box of `bounds` and y is standardised internally, so the optimiser's
bounds and starting points mean the same thing whatever the physical units; every reported
quantity is in original units. The correlation matrix is evaluated with scikit-learn's kernels.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations_with_replacement

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky, solve_triangular
from scipy.optimize import minimize
from sklearn.gaussian_process.kernels import RBF, Matern

from .design import as_bounds, sample_unit, to_unit

TRENDS = ("none", "constant", "linear", "quadratic")
CORRELATIONS = ("matern52", "gaussian")
OPTIMIZERS = ("ml", "loo", None)
_JITTERS = (0.0, 1e-12, 1e-10, 1e-8, 1e-6)


def regressors(U: np.ndarray, trend: str) -> np.ndarray:
    """Trend basis f(u) on unit-box inputs: [], [1], [1, u] or [1, u, u_i u_j (i <= j)]."""
    n, d = U.shape
    cols = []
    if trend != "none":
        cols.append(np.ones(n))
    if trend in ("linear", "quadratic"):
        cols.extend(U.T)
    if trend == "quadratic":
        cols.extend(U[:, i] * U[:, k] for i, k in combinations_with_replacement(range(d), 2))
    return np.column_stack(cols) if cols else np.empty((n, 0))


def _kernel(theta: np.ndarray, kind: str) -> Matern | RBF:
    return Matern(length_scale=theta, nu=2.5) if kind == "matern52" else RBF(length_scale=theta)


def correlation(U1: np.ndarray, U2: np.ndarray, theta: np.ndarray, kind: str) -> np.ndarray:
    """R(|u - u'|; theta) with one length scale per input (sklearn's length-scale convention)."""
    return _kernel(theta, kind)(U1, U2)


@dataclass
class _Fit:
    """Everything the GLS solution at one (theta, nugget) gives; y in standardised units."""

    L: np.ndarray  # lower Cholesky factor of R (+ nugget, + jitter)
    FtL: np.ndarray  # L^-1 F
    G: np.ndarray | None  # lower Cholesky factor of F^T R^-1 F
    beta: np.ndarray
    alpha: np.ndarray  # R^-1 (y - F beta)
    sigma2: float
    log_det: float
    jitter: float


class Kriging:
    """Kriging surrogate with a scikit-learn-like API (`fit`, `predict`).

    Parameters
    ----------
    trend : "constant" (ordinary Kriging, the paper's and UQLab's default), "linear",
        "quadratic", or "none" (simple Kriging with a known zero mean).
    correlation : "matern52" (UQLab's default) or "gaussian".
    nugget : relative nugget added to the diagonal of R (a fraction of sigma^2), or "estimate"
        to optimise it with the length scales; HS results are noisy, so it is never zero.
    optimizer : "ml" (concentrated log-likelihood), "loo" (closed-form leave-one-out error),
        or None to keep `theta0` fixed.
    n_starts : multistart L-BFGS-B runs; the first starts at `theta0`.
    bounds : (d, 2) box defining the unit-box scaling; default the data's range.
    theta0 : starting (or fixed) length scales in unit-box units; default 0.3 each.
    theta_bounds, nugget_bounds : search ranges (unit-box units, relative nugget).
    random_state : seed of the multistart points.
    """

    def __init__(
        self,
        trend: str = "constant",
        correlation: str = "matern52",
        nugget: float | str = 1e-6,
        optimizer: str | None = "ml",
        n_starts: int = 5,
        bounds: np.ndarray | None = None,
        theta0: np.ndarray | float | None = None,
        theta_bounds: tuple[float, float] = (1e-2, 1e1),
        nugget_bounds: tuple[float, float] = (1e-8, 1e-1),
        random_state: int | np.random.SeedSequence | None = None,
    ) -> None:
        if trend not in TRENDS:
            raise ValueError(f"trend must be one of {TRENDS}, got {trend!r}")
        if correlation not in CORRELATIONS:
            raise ValueError(f"correlation must be one of {CORRELATIONS}, got {correlation!r}")
        if optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {optimizer!r}")
        if nugget != "estimate" and not (isinstance(nugget, int | float) and nugget >= 0):
            raise ValueError(f"nugget must be a non-negative float or 'estimate', got {nugget!r}")
        self.trend = trend
        self.correlation = correlation
        self.nugget = nugget
        self.optimizer = optimizer
        self.n_starts = n_starts
        self.bounds = bounds
        self.theta0 = theta0
        self.theta_bounds = theta_bounds
        self.nugget_bounds = nugget_bounds
        self.random_state = random_state

    # ------------------------------------------------------------------ fitting
    def fit(self, X: np.ndarray, y: np.ndarray) -> Kriging:
        """Estimate beta, sigma^2 and the hyperparameters from the experimental design."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        y = np.asarray(y, dtype=float).ravel()
        if len(X) != len(y) or not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
            raise ValueError("X and y must be finite with one row of X per value of y")
        lo, hi = X.min(axis=0), X.max(axis=0)
        self.bounds_ = (as_bounds(self.bounds) if self.bounds is not None
                        else as_bounds(np.column_stack([lo, np.where(hi > lo, hi, lo + 1.0)])))
        self.U_ = to_unit(X, self.bounds_)
        self.F_ = regressors(self.U_, self.trend)
        if len(y) <= self.F_.shape[1]:
            raise ValueError(f"{len(y)} points cannot fit a {self.trend} trend")
        # Standardise y so theta/nugget bounds and the likelihood scale are unit-free; a
        # known-zero-mean model (trend "none") must not be centred.
        self.y_mean_ = 0.0 if self.trend == "none" else float(y.mean())
        spread = float(np.sqrt(np.mean((y - self.y_mean_) ** 2)))
        self.y_scale_ = spread if spread > 0 else 1.0
        self.y_ = (y - self.y_mean_) / self.y_scale_

        d = X.shape[1]
        theta0 = np.broadcast_to(np.asarray(0.3 if self.theta0 is None else self.theta0,
                                            dtype=float), (d,)).copy()
        nugget0 = 1e-4 if self.nugget == "estimate" else float(self.nugget)
        if self.optimizer is None:
            theta, nugget = theta0, nugget0
        else:
            theta, nugget = self._optimise(theta0, nugget0)
        self._set(theta, nugget)
        return self

    def _optimise(self, theta0: np.ndarray, nugget0: float) -> tuple[np.ndarray, float]:
        """Multistart L-BFGS-B in log10 space (analytic gradient for ML); a failed factorisation
        scores as very bad."""
        d = len(theta0)
        estimate = self.nugget == "estimate"
        box = [np.log10(self.theta_bounds)] * d
        if estimate:
            box.append(np.log10(self.nugget_bounds))
        box = np.array(box)
        first = np.log10(np.append(theta0, nugget0) if estimate else theta0)
        first = np.clip(first, box[:, 0], box[:, 1])
        others = box[:, 0] + sample_unit(max(self.n_starts - 1, 1), len(box), "lhs",
                                         self.random_state) * (box[:, 1] - box[:, 0])
        starts = np.vstack([first, others[: self.n_starts - 1]])

        def objective(p: np.ndarray) -> tuple[float, np.ndarray] | float:
            theta = 10.0 ** p[:d]
            nugget = 10.0 ** p[d] if estimate else nugget0
            ml = self.optimizer == "ml"
            try:
                fit = self._solve(theta, nugget)
            except LinAlgError:
                return (1e10, np.zeros_like(p)) if ml else 1e10
            if not ml:
                return self._loo_error(fit)
            return -self._ll(fit), -np.log(10.0) * self._ll_gradient(fit, theta, nugget, estimate)

        jac = self.optimizer == "ml"
        best = min((minimize(objective, s, jac=jac, method="L-BFGS-B", bounds=box)
                    for s in starts), key=lambda r: r.fun)
        theta = 10.0 ** best.x[:d]
        return theta, (10.0 ** best.x[d] if estimate else nugget0)

    def _solve(self, theta: np.ndarray, nugget: float) -> _Fit:
        """GLS solution (eqs. 3-4) at fixed hyperparameters, Cholesky with a jitter fallback."""
        n = len(self.y_)
        R = correlation(self.U_, self.U_, theta, self.correlation)
        R[np.diag_indices(n)] += nugget
        for jitter in _JITTERS:
            try:
                L = cholesky(R + jitter * np.eye(n), lower=True)
                break
            except LinAlgError:
                continue
        else:
            raise LinAlgError("correlation matrix not positive definite even with jitter")
        FtL = solve_triangular(L, self.F_, lower=True)
        ytL = solve_triangular(L, self.y_, lower=True)
        if self.F_.shape[1]:
            G = cholesky(FtL.T @ FtL, lower=True)
            beta = cho_solve((G, True), FtL.T @ ytL)
        else:
            G, beta = None, np.empty(0)
        resid = ytL - FtL @ beta
        return _Fit(L=L, FtL=FtL, G=G, beta=beta,
                    alpha=solve_triangular(L.T, resid, lower=False),
                    sigma2=float(resid @ resid) / n,
                    log_det=2.0 * float(np.sum(np.log(np.diag(L)))), jitter=jitter)

    @staticmethod
    def _ll(fit: _Fit) -> float:
        """Concentrated log-likelihood in standardised units (beta, sigma^2 profiled out)."""
        n = len(fit.alpha)
        return -0.5 * (n * np.log(max(fit.sigma2, 1e-300)) + fit.log_det
                       + n * (np.log(2 * np.pi) + 1.0))

    def _ll_gradient(self, fit: _Fit, theta: np.ndarray, nugget: float, estimate: bool
                     ) -> np.ndarray:
        """d(concentrated log-likelihood)/d ln(theta_k [, nugget]), analytic.

        beta and sigma^2 are at their optimum, so only R moves:
        0.5 (alpha^T dR alpha / sigma^2 - tr(R^-1 dR)), with dR from sklearn's kernel gradient.
        """
        _, dR = _kernel(theta, self.correlation)(self.U_, eval_gradient=True)
        if estimate:
            dR = np.concatenate([dR, nugget * np.eye(len(self.U_))[:, :, None]], axis=2)
        Rinv = cho_solve((fit.L, True), np.eye(len(fit.L)))
        quad = np.einsum("i,ijk,j->k", fit.alpha, dR, fit.alpha)
        return 0.5 * (quad / fit.sigma2 - np.einsum("ij,jik->k", Rinv, dR))

    def _q_matrix(self, fit: _Fit) -> np.ndarray:
        """Q = R^-1 - R^-1 F (F^T R^-1 F)^-1 F^T R^-1, the kernel of Dubrule's LOO formulas."""
        Linv = solve_triangular(fit.L, np.eye(len(fit.L)), lower=True)
        Q = Linv.T @ Linv
        if fit.G is not None:
            W = solve_triangular(fit.G, fit.FtL.T @ Linv, lower=True)
            Q -= W.T @ W
        return Q

    def _loo_error(self, fit: _Fit) -> float:
        """Mean squared closed-form LOO residual (standardised units)."""
        Q = self._q_matrix(fit)
        return float(np.mean((Q @ self.y_ / np.diag(Q)) ** 2))

    def _set(self, theta: np.ndarray, nugget: float) -> None:
        fit = self._solve(theta, nugget)
        if self.optimizer == "loo":
            # UQLab's CV estimate of sigma^2: LOO residuals standardised by their own variance
            # have unit mean square, so the predicted variances are calibrated on the data.
            Q = self._q_matrix(fit)
            fit.sigma2 = float(np.mean((Q @ self.y_) ** 2 / np.diag(Q)))
        self._fit = fit
        self.theta_ = np.asarray(theta, dtype=float)
        self.nugget_ = float(nugget)
        self.jitter_ = fit.jitter
        self.sigma2_ = fit.sigma2 * self.y_scale_**2
        beta = fit.beta * self.y_scale_
        if beta.size:
            beta[0] += self.y_mean_
        self.beta_ = beta
        self.log_likelihood_ = self._ll(fit) - len(self.y_) * np.log(self.y_scale_)

    def log_likelihood(self, theta: np.ndarray, nugget: float | None = None) -> float:
        """Concentrated log-likelihood (original units) of the fitted data at other parameters."""
        fit = self._solve(np.asarray(theta, dtype=float),
                          self.nugget_ if nugget is None else nugget)
        return self._ll(fit) - len(self.y_) * np.log(self.y_scale_)

    # --------------------------------------------------------------- prediction
    def predict(self, X: np.ndarray, return_std: bool = False
                ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Mean (eq. 5) and, optionally, the standard deviation from the full variance (eq. 6).

        The variance includes the trend-uncertainty term u^T (F^T R^-1 F)^-1 u, which is what
        keeps EI from trusting the fitted mean far from the data; the nugget is treated as
        observation noise, so it is not part of the predicted (latent) variance.
        """
        fit = self._fit
        U = to_unit(np.asarray(X, dtype=float), self.bounds_)
        r = correlation(U, self.U_, self.theta_, self.correlation)
        f = regressors(U, self.trend)
        mu = f @ fit.beta + r @ fit.alpha
        mu = mu * self.y_scale_ + self.y_mean_
        if not return_std:
            return mu
        v = solve_triangular(fit.L, r.T, lower=True)
        s = 1.0 - np.sum(v**2, axis=0)
        if fit.G is not None:
            w = solve_triangular(fit.G, fit.FtL.T @ v - f.T, lower=True)
            s += np.sum(w**2, axis=0)
        return mu, np.sqrt(np.maximum(s, 0.0) * self.sigma2_)

    def loo_predictions(self) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form (Dubrule 1983) leave-one-out mean and std at every design point.

        Hyperparameters and sigma^2 are held at their fitted values; the std is that of a new
        noisy observation (it includes the nugget), as the left-out value was one.
        """
        Q = self._q_matrix(self._fit)
        dq = np.diag(Q)
        resid = (Q @ self.y_) / dq
        mean = (self.y_ - resid) * self.y_scale_ + self.y_mean_
        return mean, np.sqrt(self.sigma2_ / dq)
