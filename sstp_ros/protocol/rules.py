"""The stopping rules' defaults and how their unmet conditions read: what a campaign config
is validated against and a report prints, without the engine's imports (scikit-learn,
scipy.stats: a second of a launcher's start)."""

from __future__ import annotations

STOPPING_RULES = ("evidence", "robust", "paper")
DESIGNS = ("maximin", "minimax", "sobol")

#: The acquisition each rule was measured with (docs/protocol.md); an argument left at None
#: takes its rule's value. "paper" and "robust" keep the published protocol (4 Sobol' tests, EI
#: over Sobol' candidates, length scales up to 10 box widths); "evidence" starts from a maximin
#: design over faces and corners, climbs every local maximum of the data and explores.
RULE_DEFAULTS = {
    "paper": {"n_init": 4, "design": "sobol", "boundary": False, "explore_every": 0,
              "polish_every": 0, "theta_max": 10.0, "resolution": None},
    "robust": {"n_init": 4, "design": "sobol", "boundary": False, "explore_every": 0,
               "polish_every": 0, "theta_max": 10.0, "resolution": None},
    "evidence": {"n_init": None, "design": "maximin", "boundary": True, "explore_every": 0,
                 "polish_every": 2, "theta_max": 1.0, "resolution": 0.1},
}


#: The evidence rule's floor of tests in any dimension (beside 10 d). The tests spent only to
#: reach it explore: on the decoy family (docs/protocol.md) the five beyond 10 d in 2-D found
#: peaks that had stayed 2-2.7 peak widths from every test; a smooth 2-D function still stops
#: on the evidence at ~26, before the budget of 40.
EVIDENCE_MIN_TESTS = 25


def minimum_tests(stopping: str, min_tests: int | None, d: int) -> int:
    """The floor of tests before a rule may stop: `min_tests` if given, else 10 d (evidence:
    at least `EVIDENCE_MIN_TESTS`)."""
    if min_tests is not None:
        return int(min_tests)
    return max(10 * d, EVIDENCE_MIN_TESTS) if stopping == "evidence" else 10 * d


def initial_design_size(stopping: str, n_init: int | None, d: int) -> int:
    """The initial design of a rule: `n_init` if given, else the rule's own (paper and
    robust: 4, as published), else 4 d."""
    n_init = RULE_DEFAULTS[stopping]["n_init"] if n_init is None else n_init
    return 4 * d if n_init is None else int(n_init)


def format_unmet(unmet: list[dict]) -> str:
    """One line: `fill 0.29 (needs <= 0.2), gap 0.081 (needs < 0.05)`."""
    return ", ".join(f"{u['condition']} {u['value']:.3g} (needs {u['holds']} {u['limit']:.3g})"
                     for u in unmet) or "none"
