"""Benchmarks that print figures (never asserted in tests: this machine is shared and noisy)."""

from __future__ import annotations

import os
import time

import numpy as np

from sstp_ros.config import ExperimentConfig
from sstp_ros.physics import restoring
from sstp_ros.physics.responses import RESPONSE_NAMES
from sstp_ros.physics.simulate import simulate


def bench_mc(cfg: ExperimentConfig, samples: int, seed: int = 0, check: int = 3) -> dict:
    """HS + CS for `samples` random (Vp, Tp) in one batch each; check a few against scalar runs."""
    rng = np.random.default_rng(seed)
    vp, tp = rng.uniform(*cfg.bounds.vp, samples), rng.uniform(*cfg.bounds.tp, samples)
    simulate(cfg, vp[:1], tp[:1], "hs")  # JIT (cached on disk after the first run)
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    hs = simulate(cfg, vp, tp, "hs").responses
    cs = simulate(cfg, vp, tp, "cs").responses
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    worst = 0.0
    for i in range(min(check, samples)):
        for model, batch in (("hs", hs), ("cs", cs)):
            one = simulate(cfg, vp[i], tp[i], model).responses
            for k in RESPONSE_NAMES:
                worst = max(worst, abs(one[k][0] - batch[k][i]) / abs(one[k][0]))
    steps = int(round(cfg.simulation.duration / cfg.simulation.dt))
    return {
        "samples": samples,
        "steps_per_sample": steps,
        "wall_s": wall,
        "cpu_s": cpu,
        "samples_per_s": samples / wall,
        "max_rel_diff_vs_scalar": worst,
        "numba_parallel": restoring.PARALLEL,
        "loadavg_1min": [load0, os.getloadavg()[0]],
    }
