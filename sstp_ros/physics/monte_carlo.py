"""Monte Carlo batches of offline HS/CS tests, split over worker processes.

Every (Vp, Tp) row is an independent test and `simulate` gives a row the same bits whatever
batch it is in, so cutting a batch into contiguous chunks, one per CPU, changes no result.
Processes, not threads: the time loop is Python and numpy per step, and numba's ``prange``
put a barrier in every step (one descheduled thread on this shared 2-core machine made a
batch 30x slower); processes meet once, at the end.

Workers are forked (they inherit the compiled kernels: no start-up cost). Forking a process
that runs other threads (an rclpy node's executor, DDS) can deadlock the child, so such a
caller gets the serial path.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from sstp_ros.config import ExperimentConfig
from sstp_ros.physics.responses import RESPONSE_NAMES
from sstp_ros.physics.simulate import simulate

Responses = dict[str, np.ndarray]  # (n,) per response name


def default_workers() -> int:
    """One worker per CPU this process may run on; 1 where forking is unsafe (threads)."""
    if threading.active_count() > 1:
        return 1
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1


def _run_chunk(cfg: ExperimentConfig, vp: np.ndarray, tp: np.ndarray,
               models: Sequence[str], chunk: int) -> dict[str, Responses]:
    """All models for these rows, `chunk` rows per vectorised batch (bounds the memory)."""
    out = {m: {k: np.empty(vp.size) for k in RESPONSE_NAMES} for m in models}
    for start in range(0, vp.size, chunk):
        sl = slice(start, start + chunk)
        for model in models:
            res = simulate(cfg, vp[sl], tp[sl], model=model, ideal=True).responses
            for k in RESPONSE_NAMES:
                out[model][k][sl] = res[k]
    return out


def monte_carlo(
    cfg: ExperimentConfig, vp, tp, models: Sequence[str] = ("hs", "cs"),
    workers: int | None = None, chunk: int = 10_000,
) -> dict[str, Responses]:
    """Responses {model: {name: (n,)}} of ideal offline tests at the (vp, tp) pairs."""
    vp, tp = np.broadcast_arrays(np.atleast_1d(np.asarray(vp, float)),
                                 np.atleast_1d(np.asarray(tp, float)))
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ValueError(f"workers = {workers} must be >= 1")
    parts = [p for p in np.array_split(np.arange(vp.size), min(workers, vp.size)) if p.size]
    if len(parts) <= 1:
        return _run_chunk(cfg, vp, tp, models, chunk)
    with ProcessPoolExecutor(len(parts), mp_context=multiprocessing.get_context("fork")) as pool:
        futures = [pool.submit(_run_chunk, cfg, vp[p], tp[p], models, chunk) for p in parts]
        results = [f.result() for f in futures]
    return {m: {k: np.concatenate([r[m][k] for r in results]) for k in RESPONSE_NAMES}
            for m in models}
