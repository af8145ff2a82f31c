"""The Seismic Structural Testing Protocol (paper section 2.2) as an ask/tell loop.

The supervisor owns the (slow, physical) tests; this module only decides which one comes next.
Every decision is a pure function of (seed, X, Y, the stopping streak in the history), so a
campaign restored from disk with `SSTP.from_state` makes exactly the decisions the uninterrupted
campaign would have made.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .acquisition import maximise_ei
from .design import SAMPLERS, as_bounds, sample
from .kriging import Kriging

STOPPING_RULES = ("robust", "paper")


@dataclass
class ProtocolResult:
    """A finished (or interrupted) campaign: data, per-iteration decisions and final models."""

    X: np.ndarray
    Y: np.ndarray
    history: list[dict]
    models: dict[int, Kriging]
    objectives: list[int]
    stop_reason: str | None = None
    bounds: np.ndarray | None = field(default=None, repr=False)

    def maxima(self) -> dict[int, tuple[float, np.ndarray]]:
        """Best observed value of every response column and the x where it was observed."""
        return {j: (float(self.Y[i, j]), self.X[i].copy())
                for j, i in enumerate(np.argmax(self.Y, axis=0))}


class SSTP:
    """Steppable SSTP: `ask()` the next test (None once stopped), run it, `tell(x, y)`.

    Parameters
    ----------
    bounds : (d, 2) box of the ground-motion parameters.
    n_init : size of the scrambled-Sobol' initial design (the paper uses 4).
    seed : seeds the initial design, each iteration's candidate set and the Kriging multistarts.
    stopping : "paper" stops the first time max_{j,x} EI_j/mu*_j < tol, exactly as published;
        "robust" (default) needs max_{j,x} EI_j/mu*_j < `robust_tol` (default 0.4 tol) on
        `patience` (default 4) consecutive iterations and at least `min_tests` tests (default
        10 d, the usual size for a trustworthy Kriging fit). A surrogate fitted to few points can
        be confidently wrong (the paper's Verification #1 stops too early for two of its three
        discrepancies), and on a function with a narrow peak EI/mu* hovers at 0.3-1 % for many
        iterations before a test falls into the peak: one published-threshold dip is no proof
        of convergence, a sustained lower level is (docs/protocol.md has the measurements).
    tol : the EI/mu* threshold of the paper rule (paper: 0.01).
    robust_tol : the EI/mu* threshold of the robust rule (default 0.4 tol).
    patience : consecutive iterations the robust threshold must hold (default 4).
    max_tests : hard budget of tests including the initial design (default 40, both rules).
    objectives : indices j of the responses that drive the search (default: all); the paper's
        Verification #1 runs each discrepancy alone.
    n_candidates, sampler : size and kind ("sobol", "lhs", "random") of the candidate set S.
    n_refine : EI local refinements from the best candidates.
    min_distance : unit-box distance below which a point counts as already tested.
    kriging : keyword arguments of `Kriging` (trend, correlation, nugget, optimizer, ...).
    """

    def __init__(
        self,
        bounds: np.ndarray,
        n_init: int = 4,
        seed: int = 0,
        stopping: str = "robust",
        tol: float = 0.01,
        *,
        max_tests: int | None = None,
        objectives: list[int] | None = None,
        min_tests: int | None = None,
        patience: int = 4,
        robust_tol: float | None = None,
        n_candidates: int = 4096,
        sampler: str = "sobol",
        n_refine: int = 3,
        min_distance: float = 1e-3,
        kriging: dict | None = None,
    ) -> None:
        if stopping not in STOPPING_RULES:
            raise ValueError(f"stopping must be one of {STOPPING_RULES}, got {stopping!r}")
        if sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
        self.bounds = as_bounds(bounds)
        self.max_tests = 40 if max_tests is None else int(max_tests)
        if n_init < 2 or self.max_tests < n_init:
            raise ValueError("need n_init >= 2 and max_tests >= n_init")
        self.n_init, self.seed, self.stopping, self.tol = int(n_init), int(seed), stopping, tol
        self.objectives = None if objectives is None else [int(j) for j in objectives]
        self.min_tests = 10 * len(self.bounds) if min_tests is None else int(min_tests)
        self.patience = int(patience)
        self.robust_tol = 0.4 * tol if robust_tol is None else float(robust_tol)
        if not 0 < self.robust_tol <= tol:
            raise ValueError("need 0 < robust_tol <= tol")
        self.n_candidates, self.sampler, self.n_refine = int(n_candidates), sampler, int(n_refine)
        self.min_distance = float(min_distance)
        self.kriging = dict(kriging or {})
        d = len(self.bounds)
        self.X = np.empty((0, d))
        self.Y: np.ndarray | None = None
        self.history: list[dict] = []
        self.models: dict[int, Kriging] = {}
        self.stop_reason: str | None = None

    @classmethod
    def from_state(cls, X: np.ndarray, Y: np.ndarray, history: list[dict] | None = None, *,
                   bounds: np.ndarray, **kwargs) -> SSTP:
        """Rebuild a campaign from its stored tests (and history, which carries the streak)."""
        sstp = cls(bounds, **kwargs)
        for x, y in zip(np.atleast_2d(X), np.atleast_2d(Y), strict=True):
            sstp.tell(x, y)
        sstp.history = [dict(h) for h in (history or []) if h["n_tests"] <= len(sstp.X)]
        return sstp

    def initial_design(self) -> np.ndarray:
        """The n_init scrambled-Sobol' points (n_init x d); `ask` serves them first."""
        return sample(self.n_init, self.bounds, "sobol", seed=np.random.SeedSequence(self.seed))

    def tell(self, x: np.ndarray, y: np.ndarray) -> None:
        """Add one test result; y holds every response (all j are updated with every test)."""
        x = np.asarray(x, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        if x.shape != (len(self.bounds),) or not np.all(np.isfinite(x)):
            raise ValueError(f"x must be finite with {len(self.bounds)} entries")
        if not np.all(np.isfinite(y)) or (self.Y is not None and y.shape != self.Y.shape[1:]):
            raise ValueError("y must be finite with one value per response")
        self.X = np.vstack([self.X, x])
        self.Y = y[None] if self.Y is None else np.vstack([self.Y, y])
        self.stop_reason = None

    def ask(self) -> np.ndarray | None:
        """Next test point, or None when the stopping rule (or the budget) says stop.

        From n_init tests on, it refits every model and appends one history entry; calling it
        twice without a `tell` recomputes the same decision and replaces that entry.
        """
        n = len(self.X)
        if n < self.n_init:
            return self.initial_design()[n]
        objectives = self.objectives if self.objectives is not None else list(
            range(self.Y.shape[1]))
        ss = np.random.SeedSequence([self.seed, n])
        candidates = sample(self.n_candidates, self.bounds, self.sampler, seed=ss)
        self.models, acquisitions = {}, []
        for j in objectives:
            model = Kriging(bounds=self.bounds,
                            random_state=np.random.SeedSequence([self.seed, n, 1 + j]),
                            **self.kriging).fit(self.X, self.Y[:, j])
            self.models[j] = model
            acquisitions.append(maximise_ei(model, self.bounds, candidates,
                                            n_refine=self.n_refine, exclude=self.X,
                                            min_distance=self.min_distance))
        log_ei = np.array([a.log_ei for a in acquisitions])
        k = int(np.argmax(log_ei))
        met = bool(log_ei[k] < np.log(self.tol))
        robust_met = bool(log_ei[k] < np.log(self.robust_tol))
        previous = next((h for h in self.history if h["n_tests"] == n - 1), None)
        streak = (previous["streak"] + 1 if previous else 1) if robust_met else 0
        robust_ok = streak >= self.patience and n >= self.min_tests
        if (met and self.stopping == "paper") or (robust_ok and self.stopping == "robust"):
            self.stop_reason = "criterion"
        elif n >= self.max_tests:
            self.stop_reason = "budget"
        else:
            self.stop_reason = None
        x = None if self.stop_reason else acquisitions[k].x
        self.history = [h for h in self.history if h["n_tests"] < n]
        self.history.append({
            "n_tests": n,
            "objectives": objectives,
            "mu_star": [a.mu_star for a in acquisitions],
            "x_star": [a.x_star.tolist() for a in acquisitions],
            "max_norm_ei": np.exp(log_ei).tolist(),
            "log_norm_ei": log_ei.tolist(),
            "chosen_j": objectives[k],
            "chosen_x": None if x is None else x.tolist(),
            "hyperparameters": [_hyperparameters(self.models[j]) for j in objectives],
            "criterion_met": met,
            "robust_met": robust_met,
            "streak": streak,
            "stop": self.stop_reason,
        })
        return x

    def result(self) -> ProtocolResult:
        """Snapshot of the campaign (models are those of the last `ask`)."""
        objectives = list(self.models) if self.models else (self.objectives or [])
        return ProtocolResult(X=self.X.copy(), Y=self.Y.copy(), history=list(self.history),
                              models=dict(self.models), objectives=objectives,
                              stop_reason=self.stop_reason, bounds=self.bounds)


def _hyperparameters(model: Kriging) -> dict:
    return {"theta": model.theta_.tolist(), "nugget": model.nugget_, "sigma2": model.sigma2_,
            "beta": model.beta_.tolist(), "log_likelihood": float(model.log_likelihood_)}


def run_protocol(evaluate: Callable[[np.ndarray], np.ndarray], bounds: np.ndarray, *,
                 n_init: int = 4, seed: int = 0, max_tests: int | None = None,
                 stopping: str = "robust", tol: float = 0.01, **options) -> ProtocolResult:
    """Run a whole campaign: `evaluate(x) -> y[J]` is one HS+CS test returning discrepancies.

    `options` are the keyword arguments of `SSTP` (objectives, kriging, n_candidates, ...).
    """
    sstp = SSTP(bounds, n_init=n_init, seed=seed, stopping=stopping, tol=tol,
                max_tests=max_tests, **options)
    while (x := sstp.ask()) is not None:
        sstp.tell(x, evaluate(x))
    return sstp.result()
