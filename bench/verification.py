"""Verifications #1 and #2 of the paper over several seeds, offline (emulated lab HS + CS).

Prints, per config and seed, the number of HS tests and each found maximum relative to the
Monte Carlo maximum, then the worst case. Usage:
    python bench/verification.py [--seeds 10] [--configs config/verification2.yaml ...]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from sstp_ros.campaign import run_offline


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--configs", nargs="+", default=["config/verification2.yaml"])
    p.add_argument("--mc-cache", default="runs/cache")
    args = p.parse_args()
    for config in args.configs:
        rows = []
        for seed in range(args.seeds):
            with tempfile.TemporaryDirectory() as out:
                s = run_offline(config, Path(out) / "c", seed=seed, mc_cache=args.mc_cache)
            ratios = {k: round(v["found_over_mc"], 4) for k, v in s["mc_maxima"].items()}
            where = {k: (round(v["vp"], 3), round(v["tp"], 3)) for k, v in s["maxima"].items()}
            rows.append({"seed": seed, "n_tests": s["n_tests"], "stop": s["stop_reason"],
                         "found_over_mc": ratios, "at": where, "wall_s": round(s["wall_s"], 1)})
            print(json.dumps({"config": config, **rows[-1]}), flush=True)
        worst = {k: min(r["found_over_mc"][k] for r in rows) for k in rows[0]["found_over_mc"]}
        print(json.dumps({
            "config": config, "seeds": args.seeds,
            "n_tests_max": max(r["n_tests"] for r in rows),
            "n_tests_mean": sum(r["n_tests"] for r in rows) / len(rows),
            "worst_found_over_mc": worst,
            "within_2pct": sum(all(abs(v - 1) <= 0.02 for v in r["found_over_mc"].values())
                               for r in rows),
        }), flush=True)


if __name__ == "__main__":
    main()
