"""Monte Carlo on Dask against workers, beside the fork pool it replaced, in one run.

Prints, for the same random (Vp, Tp) batch of HS + CS runs: serial (in-process), the fork pool
the project used before Dask (``ProcessPoolExecutor`` over fork, kept here only as the
baseline), and local Dask clusters of 1..N worker processes: the first call (cluster start-up
included, what a one-off ``sstp mc-map`` pays) and a second call on the same cluster. Ratios:
speed-up against serial and Dask / fork pool (target: >= 0.9). Asserts nothing. Usage:
    python bench/parallel_speedup.py [--samples 4000] [--workers 1 2] [--scheduler ADDRESS]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from sstp_ros import parallel
from sstp_ros.config import load_experiment
from sstp_ros.physics.monte_carlo import monte_carlo, run_rows

MODELS = ("hs", "cs")


def fork_pool(cfg, vp, tp, workers: int) -> dict:
    """The replaced fork pool: one contiguous part per worker, forked workers."""
    parts = np.array_split(np.arange(vp.size), workers)
    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        futures = [pool.submit(run_rows, cfg, vp[p], tp[p], None, MODELS, 10_000)
                   for p in parts]
        results = [f.result() for f in futures]
    return {m: {k: np.concatenate([r[m][k] for r in results]) for k in results[0][m]}
            for m in MODELS}


def timed(fn) -> tuple[float, dict]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default=None, help="experiment YAML (default: the 2-DoF)")
    p.add_argument("--samples", type=int, default=4000)
    p.add_argument("--workers", type=int, nargs="+", default=[1, parallel.cpu_count()])
    p.add_argument("--scheduler", default=None, help="also time a Dask cluster at ADDRESS")
    args = p.parse_args()
    cfg = load_experiment(args.config)
    rng = np.random.default_rng(0)
    vp, tp = rng.uniform(*cfg.bounds.vp, args.samples), rng.uniform(*cfg.bounds.tp, args.samples)
    monte_carlo(cfg, vp[:2], tp[:2], workers=1)  # JIT (cached on disk after the first run)

    def row(name: str, wall: float, out: dict, **extra) -> dict:
        same = all(np.array_equal(out[m][k], serial[m][k]) for m in MODELS for k in out[m])
        r = {"run": name, "wall_s": round(wall, 2), "samples_per_s": round(args.samples / wall),
             "speedup_vs_serial": round(serial_s / wall, 2), "bits_equal_serial": same,
             "loadavg_1min": round(os.getloadavg()[0], 2), **extra}
        print(json.dumps(r), flush=True)
        return r

    serial_s, serial = timed(lambda: monte_carlo(cfg, vp, tp, workers=1))
    row("serial", serial_s, serial)
    for n in args.workers:
        if n < 2:
            continue
        fork_s, out = timed(lambda n=n: fork_pool(cfg, vp, tp, n))
        row(f"fork pool {n}", fork_s, out, workers=n)
        cold_s, out = timed(lambda n=n: monte_carlo(cfg, vp, tp, workers=n))
        row(f"dask local {n}, first call", cold_s, out, workers=n,
            dask_over_fork=round(fork_s / cold_s, 3))
        warm_s, out = timed(lambda n=n: monte_carlo(cfg, vp, tp, workers=n))
        row(f"dask local {n}, same cluster", warm_s, out, workers=n,
            dask_over_fork=round(fork_s / warm_s, 3))
    if args.scheduler:
        s, out = timed(lambda: monte_carlo(cfg, vp, tp, scheduler=args.scheduler))
        row(f"dask cluster {args.scheduler}", s, out)


if __name__ == "__main__":
    main()
