"""The Seismic Structural Testing Protocol (paper section 2.2) as an ask/tell loop.

The supervisor owns the (slow, physical) tests; this module only decides which one comes next.
Every decision is a pure function of (seed, X, Y, the stopping streak in the history), so a
campaign restored from disk with `SSTP.from_state` makes exactly the decisions the uninterrupted
campaign would have made.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .design import (
    SAMPLERS,
    as_bounds,
    from_unit,
    maximin_design,
    minimax_design,
    nearest_tested,
    sample,
    sample_unit,
)
from .rules import DESIGNS, RULE_DEFAULTS, STOPPING_RULES, initial_design_size, minimum_tests

if TYPE_CHECKING:  # the models load with their first fit (see `_surrogates`)
    from .kriging import Kriging


def _surrogates():
    """The Kriging stack (scikit-learn's kernels, the EI, the climb: ~0.25 s of CPU beyond
    the design's scipy.stats), loaded when the first model is fitted: the initial design, and
    so a campaign's first test, needs none of it, and a supervisor loads it while that test
    runs."""
    from .acquisition import maximise_ei
    from .kriging import Kriging
    from .refinement import FineScale, local_steps

    return Kriging, maximise_ei, FineScale, local_steps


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

    def unmet(self) -> list[dict]:
        """The stopping conditions that did not hold at the last decision (empty once the rule
        stopped the campaign; after a budget stop, what was still missing)."""
        return list(self.history[-1].get("unmet", [])) if self.history else []

    def maxima(self) -> dict[int, tuple[float, np.ndarray]]:
        """Best observed value of every response column and the x where it was observed."""
        return {j: (float(self.Y[i, j]), self.X[i].copy())
                for j, i in enumerate(np.argmax(self.Y, axis=0))}


class SSTP:
    """Steppable SSTP: `ask()` the next test (None once stopped), run it, `tell(x, y)`.

    Parameters
    ----------
    bounds : (d, 2) box of the ground-motion parameters.
    n_init : size of the initial design (the paper uses 4; "evidence": 4 d).
    seed : seeds the initial design, each iteration's candidate set and the Kriging multistarts.
    stopping : "evidence" (default) stops when, for every objective, EI/mu* < tol, every local
        maximum of the data is climbed (local EI below its noise-aware threshold, see
        `resolution` and `climb_noise`), the confidence-bound regret gap (max UCB over S
        minus max LCB over the tested points, over |mu*|, Makarova et al. 2022) is below
        `gap_tol`, no test lies more than `loo_z` leave-one-out stds above its leave-one-out
        prediction (Jones et al. 1998, one-sided) and every candidate lies within
        `fill_tol` of a test, on `patience` consecutive iterations after `min_tests` tests;
        once EI is spent it tests where that evidence is missing (climb first, then explore).
        "paper" stops the first time max_{j,x} EI_j/mu*_j < tol, exactly as published;
        "robust" (the previous default) needs
        EI/mu* < `robust_tol` on `patience` iterations and `min_tests` tests. A surrogate fitted
        to few points can be confidently wrong: EI alone stops on a broad decoy next to a
        narrow peak no test has come near (docs/protocol.md has the measurements).
    tol : the EI/mu* threshold (paper: 0.01).
    robust_tol : the EI/mu* threshold of the robust rule (default 0.4 tol).
    patience : consecutive iterations the rule must hold (robust: 4, evidence: 2).
    max_tests : hard budget of tests including the initial design (default 40, every rule).
    min_tests : never stop before this many tests (default 10 d; evidence: at least 25, the
        tests beyond what the evidence asks for explore).
    gap_tol, kappa : regret-gap threshold (relative to |mu*|) and the confidence multiplier of
        UCB/LCB = mu +- kappa sigma.
    loo_z : bound on (y - LOO mean) / LOO std at every tested point, counted where the rise
        exceeds tol |mu*| (`loo_z`; default 2: a test the smooth model under-predicts is often
        the shoulder of a narrow peak; 3 let decoy campaigns that had seen the peak stop).
    fill_tol : bound on the fill distance (unit box) of the tests over S (default 0.15 d: 0.3
        for (Vp, Tp), 0.45 in 3-D, which a maximin design meets with 14 and 19 tests; the
        previous 0.1 sqrt(2 d) took ~49 tests in 2-D, more than the budget).
    design : the initial design, "maximin" (evidence), "sobol" (paper, robust) or "minimax";
        see `initial_design`.
    boundary : add the 2^d corners and points on the 2 d faces to the candidate set S.
    explore_every : every k-th iteration after the initial design tests the candidate farthest
        from every tested point (unit box) instead of the EI maximiser (0: never).
    polish_every : once EI is spent, every k-th iteration of the evidence rule still tests EI's
        maximiser, as the published protocol keeps doing, instead of the missing evidence
        (0: never); the narrow basin of Goldstein-Price needs those polishing steps.
    theta_max : upper bound of the Kriging length scales (unit-box widths).
    resolution : the narrowest feature (unit box) the evidence rule looks for: a residual
        Kriging with length scales <= resolution, fitted to the global model's LOO residuals,
        asks around every test higher than its 2 d nearest tests how much the function could
        rise within 2 resolution of it (EI relative to that test, over |mu*|); None or 0: off
        (paper, robust).
    climb_noise : the climb is done once that local EI/|mu*| is below
        max(tol, climb_noise * noise sd / |mu*|), the noise sd from the nugget the climb's
        Kriging estimates (0: tol alone, as before issue 22).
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
        n_init: int | None = None,
        seed: int = 0,
        stopping: str = "evidence",
        tol: float = 0.01,
        *,
        design: str | None = None,
        max_tests: int | None = None,
        objectives: list[int] | None = None,
        min_tests: int | None = None,
        patience: int | None = None,
        robust_tol: float | None = None,
        gap_tol: float = 0.05,
        kappa: float = 2.0,
        loo_z: float = 2.0,
        fill_tol: float | None = None,
        boundary: bool | None = None,
        explore_every: int | None = None,
        polish_every: int | None = None,
        theta_max: float | None = None,
        resolution: float | None = None,
        climb_noise: float = 1.0,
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
        d = len(self.bounds)
        rule = RULE_DEFAULTS[stopping]
        n_init = initial_design_size(stopping, n_init, d)
        self.max_tests = 40 if max_tests is None else int(max_tests)
        if n_init < 2 or self.max_tests < n_init:
            raise ValueError(f"need n_init >= 2 and max_tests >= n_init, got n_init = {n_init}"
                             f", max_tests = {self.max_tests}")
        self.n_init, self.seed, self.stopping, self.tol = n_init, int(seed), stopping, tol
        self.objectives = None if objectives is None else [int(j) for j in objectives]
        self.min_tests = minimum_tests(stopping, min_tests, d)
        self.patience = int(patience if patience is not None
                            else 2 if stopping == "evidence" else 4)
        self.robust_tol = 0.4 * tol if robust_tol is None else float(robust_tol)
        if not 0 < self.robust_tol <= tol:
            raise ValueError("need 0 < robust_tol <= tol")
        self.gap_tol, self.kappa, self.loo_z = float(gap_tol), float(kappa), float(loo_z)
        self.fill_tol = 0.15 * d if fill_tol is None else float(fill_tol)
        self.boundary = rule["boundary"] if boundary is None else bool(boundary)
        self.design = rule["design"] if design is None else design
        if self.design not in DESIGNS:
            raise ValueError(f"design must be one of {DESIGNS}, got {self.design!r}")
        self.explore_every = int(rule["explore_every"] if explore_every is None
                                 else explore_every)
        self.polish_every = int(rule["polish_every"] if polish_every is None else polish_every)
        self.theta_max = float(rule["theta_max"] if theta_max is None else theta_max)
        resolution = rule["resolution"] if resolution is None else resolution
        self.resolution = float(resolution) if resolution else None
        self.climb_noise = float(climb_noise)
        if self.climb_noise < 0:
            raise ValueError(f"climb_noise must be >= 0, got {climb_noise}")
        self.n_candidates, self.sampler, self.n_refine = int(n_candidates), sampler, int(n_refine)
        self.min_distance = float(min_distance)
        self.kriging = {"theta_bounds": (1e-2, self.theta_max), **(kriging or {})}
        self._design: np.ndarray | None = None
        self.X = np.empty((0, d))
        self.Y: np.ndarray | None = None
        self.history: list[dict] = []
        self.models: dict[int, Kriging] = {}
        self.stop_reason: str | None = None

    @classmethod
    def from_state(cls, X: np.ndarray, Y: np.ndarray, history: list[dict] | None = None, *,
                   bounds: np.ndarray, **kwargs) -> SSTP:
        """Rebuild a campaign from its stored tests (and history, which carries the streaks)."""
        sstp = cls(bounds, **kwargs)
        for x, y in zip(np.atleast_2d(X), np.atleast_2d(Y), strict=True):
            sstp.tell(x, y)
        sstp.history = [dict(h) for h in (history or []) if h["n_tests"] <= len(sstp.X)]
        return sstp

    def initial_design(self) -> np.ndarray:
        """The n_init initial tests (n_init x d); `ask` serves them first.

        `design` "sobol": scrambled Sobol', as published; "maximin": a farthest-point design
        over the candidate set (with its corners and faces if `boundary`), from the first
        Sobol' point. Sobol' points never lie on a face, and 8 of them in 2-D leave parts of
        the faces 0.2-0.5 from any test (docs/protocol.md has what that costs on the decoy
        family). "minimax": the design of smallest fill distance found over the candidates
        (`minimax_design`): it meets the evidence rule's fill_tol with the design alone (8
        points: 0.26 in 2-D), where maximin needs ~14 tests; fewer tests on a smooth response,
        fewer decoys found (docs/protocol.md).
        """
        if self._design is None:
            seed = np.random.SeedSequence(self.seed)
            if self.design == "sobol":
                self._design = sample(self.n_init, self.bounds, "sobol", seed=seed)
            else:
                build = minimax_design if self.design == "minimax" else maximin_design
                self._design = build(sample(1, self.bounds, "sobol", seed=seed)[0],
                                     self.candidates(0), self.n_init, self.bounds)
        return self._design

    def candidates(self, n: int) -> np.ndarray:
        """The candidate set S of iteration n: space-filling points, plus corners and faces.

        Peaks on a face or near a corner are where a Sobol' set is thinnest (a candidate lies on
        a face with probability 0), and the real HS discrepancies peak on the Vp bound.
        """
        ss = np.random.SeedSequence([self.seed, n])
        S = sample(self.n_candidates, self.bounds, self.sampler, seed=ss)
        if not self.boundary:
            return S
        d = len(self.bounds)
        U = [np.array(np.meshgrid(*[[0.0, 1.0]] * d)).reshape(d, -1).T]
        face = sample_unit(max(self.n_candidates // (4 * d), 1), d,
                           seed=np.random.SeedSequence([self.seed, n, 0]))
        for i in range(d):
            for side in (0.0, 1.0):
                F = face.copy()
                F[:, i] = side
                U.append(F)
        return np.vstack([S, from_unit(np.vstack(U), self.bounds)])

    def _local_steps(self, j: int, n: int, model: Kriging, mu_star: float
                     ) -> tuple[list, float]:
        """Climb steps around the local maxima of response j and the climb's threshold.

        The rise next to a local maximum is judged by the global Kriging's mean with the
        uncertainty of a fine-scale residual process added: a Kriging with length scales
        <= resolution fitted to the global model's leave-one-out residuals (`FineScale`). A
        shoulder of a narrow peak that the global model explains badly gets a large residual
        and is climbed; on a smooth function the residuals are small and so is the climb.

        The threshold is noise-aware: a rise smaller than the measurement noise cannot be
        confirmed by another test, so the local EI/|mu*| only has to fall below
        max(tol, climb_noise * noise sd / |mu*|), the noise sd that of the nugget the fine
        model estimates (as BoFire sets its regret threshold from the noise variance).
        Without it, lab noise keeps the local EI of a noisy maximum above 1 % for ever.
        """
        Kriging, _, FineScale, local_steps = _surrogates()
        residual = self.Y[:, j] - model.loo_predictions()[0]
        fine = Kriging(bounds=self.bounds, random_state=np.random.SeedSequence(
            [self.seed, n, 1001 + j]), **{**self.kriging, "nugget": "estimate",
                                          "theta0": self.resolution,
                                          "theta_bounds": (1e-2, self.resolution)})
        fine.fit(self.X, residual)
        noise_sd = float(np.sqrt(fine.nugget_ * fine.sigma2_))
        threshold = max(self.tol, self.climb_noise * noise_sd / max(abs(mu_star), 1e-12))
        return local_steps(FineScale(model, fine), self.bounds, self.X, self.Y[:, j], mu_star,
                           radius=2 * self.resolution, min_distance=self.min_distance,
                           seed=np.random.SeedSequence([self.seed, n, 2001 + j])), threshold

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
        Kriging, maximise_ei, _, _ = _surrogates()
        candidates = self.candidates(n)
        fill, owner = nearest_tested(candidates, self.X, self.bounds)
        self.models, acquisitions, gaps, loo, ucb, local, climb_tol = {}, [], [], [], [], [], []
        for j in objectives:
            model = Kriging(bounds=self.bounds,
                            random_state=np.random.SeedSequence([self.seed, n, 1 + j]),
                            **self.kriging).fit(self.X, self.Y[:, j])
            self.models[j] = model
            a = maximise_ei(model, self.bounds, candidates, n_refine=self.n_refine,
                            exclude=self.X, min_distance=self.min_distance)
            acquisitions.append(a)
            mu, sd = model.predict(candidates, return_std=True)
            ucb.append(mu + self.kappa * sd)
            gaps.append(regret_gap(model, np.vstack([candidates, a.x, a.x_star]), self.X,
                                   a.mu_star, self.kappa))
            loo.append(loo_z(model, self.Y[:, j], atol=self.tol * abs(a.mu_star)))
            if self.resolution:
                steps, threshold = self._local_steps(j, n, model, a.mu_star)
                local.append(steps)
                climb_tol.append(threshold)
        log_ei = np.array([a.log_ei for a in acquisitions])
        k = int(np.argmax(log_ei))
        previous = next((h for h in self.history if h["n_tests"] == n - 1), None)
        met = bool(log_ei[k] < np.log(self.tol))
        robust_met = bool(log_ei[k] < np.log(self.robust_tol))
        streak = (previous["streak"] + 1 if previous else 1) if robust_met else 0
        loo_max = [float(np.max(z)) for z in loo]
        # the local maximum whose local EI exceeds its own (noise-aware) threshold most
        excess, climb = max(((steps[0].log_ei - np.log(t), steps[0])
                             for steps, t in zip(local, climb_tol, strict=True) if steps),
                            key=lambda e: e[0], default=(-np.inf, None))
        evidence = {"ei": met,
                    "climbed": bool(excess < 0.0),
                    "gap": bool(max(gaps) < self.gap_tol),
                    "loo": bool(max(loo_max) < self.loo_z),
                    "fill": bool(np.max(fill) <= self.fill_tol),
                    "min_tests": bool(n >= self.min_tests)}
        evidence_met = all(evidence.values())
        evidence_streak = ((previous.get("evidence_streak", 0) + 1 if previous else 1)
                           if evidence_met else 0)
        stop = {"paper": met,
                "robust": streak >= self.patience and n >= self.min_tests,
                "evidence": evidence_streak >= self.patience}[self.stopping]
        if stop:
            self.stop_reason = "criterion"
        elif n >= self.max_tests:
            self.stop_reason = "budget"
        else:
            self.stop_reason = None
        # Where EI has nothing left to say, test where the missing evidence is: the largest
        # possible rise next to a local maximum of the data, the box region farthest from every
        # test, the point of largest UCB, or the Voronoi cell of the test predicted worst.
        step, i = "ei", int(np.argmax(fill))
        if self.explore_every and (n - self.n_init) % self.explore_every == self.explore_every - 1:
            step = "explore"
        elif (self.stopping == "evidence" and met
              and [c for c, ok in evidence.items() if not ok] == ["min_tests"]):
            step = "explore"  # only the floor of tests is missing: it explores, not polishes
        elif (self.stopping == "evidence" and met and self.polish_every
              and (n - self.n_init) % self.polish_every == 0):
            step = "polish"  # EI's maximiser although EI is spent
        elif self.stopping == "evidence" and met:
            jg, jl = int(np.argmax(gaps)), int(np.argmax(loo_max))
            if not evidence["climbed"]:
                step = "climb"
            elif not evidence["fill"]:
                step = "explore"
            elif not evidence["gap"]:
                step, i = "ucb", int(np.argmax(ucb[jg]))
            elif not evidence["loo"]:
                cell = worst_predicted_cell(loo[jl], owner)
                step, i = "loo", int(cell[np.argmax(ucb[jl][cell])])
        x = (None if self.stop_reason else acquisitions[k].x if step in ("ei", "polish")
             else climb.x if step == "climb" else candidates[i])
        self.history = [h for h in self.history if h["n_tests"] < n]
        self.history.append({
            "n_tests": n,
            "objectives": objectives,
            "mu_star": [a.mu_star for a in acquisitions],
            "x_star": [a.x_star.tolist() for a in acquisitions],
            "max_norm_ei": np.exp(log_ei).tolist(),
            "log_norm_ei": log_ei.tolist(),
            "regret_gap": gaps,
            "local_maxima_log_ei": [[s.log_ei for s in steps] for steps in local],
            "climb_tol": climb_tol,
            "loo_max_z": loo_max,
            "fill_distance": float(np.max(fill)),
            "chosen_j": objectives[k] if step in ("ei", "polish") else None,
            "step": step,
            "chosen_x": None if x is None else x.tolist(),
            "hyperparameters": [_hyperparameters(self.models[j]) for j in objectives],
            "criterion_met": met,
            "robust_met": robust_met,
            "streak": streak,
            "evidence": evidence,
            "evidence_streak": evidence_streak,
            "rule": self.stopping,
            "limits": {"tol": self.tol, "robust_tol": self.robust_tol, "gap_tol": self.gap_tol,
                       "kappa": self.kappa, "loo_z": self.loo_z, "fill_tol": self.fill_tol,
                       "resolution": self.resolution, "climb_noise": self.climb_noise,
                       "min_tests": self.min_tests,
                       "patience": self.patience},
            "stop": self.stop_reason,
        })
        self.history[-1]["unmet"] = unmet_conditions(self.history[-1])
        return x

    def result(self) -> ProtocolResult:
        """Snapshot of the campaign (models are those of the last `ask`)."""
        objectives = list(self.models) if self.models else (self.objectives or [])
        return ProtocolResult(X=self.X.copy(), Y=self.Y.copy(), history=list(self.history),
                              models=dict(self.models), objectives=objectives,
                              stop_reason=self.stop_reason, bounds=self.bounds)


def climb_ei(entry: dict) -> list[float]:
    """Per objective, the largest local EI/mu* around a local maximum of its data (0: none, or
    the rule does not climb); the evidence rule climbs until every one is below tol."""
    local = entry.get("local_maxima_log_ei") or [[] for _ in entry["objectives"]]
    return [float(np.exp(max(c))) if c else 0.0 for c in local]


def unmet_conditions(entry: dict) -> list[dict]:
    """The stopping conditions of one history entry that did not hold, each with its value and
    limit (`holds` says how the two must compare): what a campaign stopped by its budget still
    lacked, rather than a bare "budget"."""
    lim = entry["limits"]
    rule = entry.get("rule", "evidence")
    ei = max(entry["max_norm_ei"])
    out = []

    def need(condition: str, value: float, holds: str, limit: float) -> None:
        out.append({"condition": condition, "value": float(value), "holds": holds,
                    "limit": float(limit)})

    if rule == "paper":
        if not entry["criterion_met"]:
            need("ei", ei, "<", lim["tol"])
        return out
    if rule == "robust":
        if entry["streak"] < lim["patience"]:
            need("robust_streak", entry["streak"], ">=", lim["patience"])
            if not entry["robust_met"]:
                need("ei", ei, "<", lim["robust_tol"])
        if entry["n_tests"] < lim["min_tests"]:
            need("min_tests", entry["n_tests"], ">=", lim["min_tests"])
        return out
    held = entry["evidence"]
    climb = climb_ei(entry)
    tols = entry.get("climb_tol") or [lim["tol"]] * len(climb)
    worst = max(range(len(climb)), key=lambda j: climb[j] / tols[j], default=None)
    values = {"ei": (ei, "<", lim["tol"]),
              "climbed": ((climb[worst], "<", tols[worst]) if worst is not None
                          else (0.0, "<", lim["tol"])),
              "gap": (max(entry["regret_gap"]), "<", lim["gap_tol"]),
              "loo": (max(entry["loo_max_z"]), "<", lim["loo_z"]),
              "fill": (entry["fill_distance"], "<=", lim["fill_tol"]),
              "min_tests": (entry["n_tests"], ">=", lim["min_tests"])}
    for condition, ok in held.items():
        if not ok:
            value, holds, limit = values[condition]
            need(condition, value, holds, limit)
    if not out and entry["evidence_streak"] < lim["patience"]:
        need("patience", entry["evidence_streak"], ">=", lim["patience"])
    return out


def regret_gap(model: Kriging, domain: np.ndarray, X: np.ndarray, mu_star: float, kappa: float,
               scale_floor: float = 1e-12) -> float:
    """(max UCB over `domain` - max LCB over the tested X) / |mu*| (Makarova et al. 2022).

    A bound on the simple regret of the best tested point while the model is right: it stays
    open wherever the surrogate is unsure that the box holds nothing better than the tests.
    """
    mu, sd = model.predict(domain, return_std=True)
    mu_t, sd_t = model.predict(X, return_std=True)
    return float((np.max(mu + kappa * sd) - np.max(mu_t - kappa * sd_t))
                 / max(abs(mu_star), scale_floor))


def loo_z(model: Kriging, y: np.ndarray, atol: float = 0.0) -> np.ndarray:
    """How far each test lies above its leave-one-out prediction, in LOO stds (Jones et al.
    1998 check |z| within 3 both ways). For a maximum only a test the model under-predicts is
    evidence against it (often the shoulder of a narrow peak); one it over-predicts (a steep
    corner far below mu*) is not. A rise below `atol` (tol |mu*|) counts 0: two tests next to
    each other at a maximum predict each other to a tiny LOO std."""
    mean, sd = model.loo_predictions()
    rise = y - mean
    return np.where(rise < atol, 0.0, rise / np.maximum(sd, np.finfo(float).tiny))


def worst_predicted_cell(z: np.ndarray, owner: np.ndarray) -> np.ndarray:
    """The candidates (indices) in the Voronoi cell of the test of largest `z` that has one:
    a test right next to another (a polished maximum) may own no candidate."""
    return next(cell for t in np.argsort(-z, kind="stable")
                if (cell := np.flatnonzero(owner == t)).size)


def _hyperparameters(model: Kriging) -> dict:
    return {"theta": model.theta_.tolist(), "nugget": model.nugget_, "sigma2": model.sigma2_,
            "beta": model.beta_.tolist(), "log_likelihood": float(model.log_likelihood_)}


def run_protocol(evaluate: Callable[[np.ndarray], np.ndarray], bounds: np.ndarray, *,
                 n_init: int | None = None, seed: int = 0, max_tests: int | None = None,
                 stopping: str = "evidence", tol: float = 0.01, **options) -> ProtocolResult:
    """Run a whole campaign: `evaluate(x) -> y[J]` is one HS+CS test returning discrepancies.

    `options` are the keyword arguments of `SSTP` (objectives, kriging, n_candidates, ...).
    """
    sstp = SSTP(bounds, n_init=n_init, seed=seed, stopping=stopping, tol=tol,
                max_tests=max_tests, **options)
    while (x := sstp.ask()) is not None:
        sstp.tell(x, evaluate(x))
    return sstp.result()
