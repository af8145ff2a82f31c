"""Tests needed to reach 1 % regret, and tests at stop, for both stopping rules and seeds 0..9.

Run: python bench/protocol_testfunctions.py [--seeds 10] [--rules robust paper ...]  (prints
figures, asserts nothing). The problems (y = f_max - f >= 0) are the ones the protocol tests use.
"robust" and "paper" are the engine's defaults; "robust_v1" is the previous robust rule
(EI/mu* < tol on 3 consecutive iterations, 10 d tests); "budget30" runs EI for exactly 30 tests
(no criterion stop): what the acquisition achieves independently of any stopping rule.
"""

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from test_protocol import PROBLEMS, first_hit, problem  # noqa: E402

from sstp_ros.protocol import run_protocol  # noqa: E402

RULES = {
    "robust": {"stopping": "robust"},
    "robust_v1": {"stopping": "robust", "robust_tol": 0.01, "patience": 3},
    "paper": {"stopping": "paper"},
    "budget30": {"stopping": "robust", "min_tests": 30, "max_tests": 30},
}


def main(seeds: range = range(10), rules: tuple[str, ...] = tuple(RULES)) -> None:
    print("problem          rule      reached 1 % regret at (None = never)      "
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
            print(f"{name:<16} {rule:<9} {reached:2d}/{len(seeds)} {hits}  {stops}  {per_run:.1f}")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--rules", nargs="+", default=list(RULES), choices=list(RULES))
    args = p.parse_args()
    main(range(args.seeds), tuple(args.rules))
