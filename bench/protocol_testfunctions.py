"""Tests needed to reach 1 % regret, and tests at stop, for both stopping rules and seeds 0..9.

Run: python bench/protocol_testfunctions.py  (prints figures, asserts nothing). The problems
(y = f_max - f >= 0) are the ones the protocol tests use. "budget30" runs EI for exactly 30
tests (no criterion stop): what the acquisition achieves independently of any stopping rule.
"""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from test_protocol import PROBLEMS, first_hit, problem  # noqa: E402

from sstp_ros.protocol import run_protocol  # noqa: E402

RULES = {
    "robust": {"stopping": "robust"},
    "paper": {"stopping": "paper"},
    "budget30": {"stopping": "robust", "min_tests": 30, "max_tests": 30},
}


def main(seeds: range = range(10), rules: tuple[str, ...] = tuple(RULES)) -> None:
    print("problem          rule    reached 1 % regret at (None = never)      "
          "tests at stop            s/run")
    for name in PROBLEMS:
        evaluate, bounds, y_max = problem(name)
        for rule in rules:
            hits, stops = [], []
            t0 = time.perf_counter()
            for seed in seeds:
                res = run_protocol(evaluate, bounds, seed=seed, **RULES[rule])
                hits.append(first_hit(res.Y, y_max))
                stops.append(len(res.X))
            reached = sum(h is not None for h in hits)
            per_run = (time.perf_counter() - t0) / len(seeds)
            print(f"{name:<16} {rule:<8} {reached:2d}/{len(seeds)} {hits}  {stops}  {per_run:.1f}")


if __name__ == "__main__":
    main()
