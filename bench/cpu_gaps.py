"""How often this machine takes a CPU away from a real-time thread (a small cyclictest).

One process per CPU, pinned, under SCHED_FIFO (normal scheduling where refused), reads the
monotonic clock in a busy loop for 0.8 ms, then sleeps 0.2 ms, so that kernel RT throttling
(95 % per second) never cuts in. A gap between two reads in a busy phase is time the CPU
was taken away: interrupts, kernel threads, or the hypervisor. This is the floor under any
1 kHz loop here, whatever its language: a step that needs both CPUs in turn loses the
deadline when a gap eats its slack.

    python bench/cpu_gaps.py [--duration 20]
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

BUSY_NS, SLEEP_S, GAP_NS = 800_000, 0.0002, 100_000


def measure(cpu: int, duration: float) -> dict[str, float]:
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        policy = "SCHED_FIFO 10"
    except OSError:
        policy = "SCHED_OTHER (FIFO refused)"
    gaps = []
    t_end = time.monotonic_ns() + int(duration * 1e9)
    while time.monotonic_ns() < t_end:
        last = time.monotonic_ns()
        phase_end = last + BUSY_NS
        while last < phase_end:
            now = time.monotonic_ns()
            if now - last > GAP_NS:
                gaps.append(now - last)
            last = now
        time.sleep(SLEEP_S)
    g = np.array(gaps, dtype=float) * 1e-6
    return {"cpu": cpu, "policy": policy, "gaps_over_0.1ms": int(g.size),
            "over_0.5ms": int(np.sum(g > 0.5)), "over_1ms": int(np.sum(g > 1.0)),
            "max_ms": float(g.max()) if g.size else 0.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    cpus = sorted(os.sched_getaffinity(0))
    with ProcessPoolExecutor(len(cpus)) as pool:
        rows = list(pool.map(measure, cpus, [args.duration] * len(cpus)))
    print(f"load {os.getloadavg()[0]:.2f}, {args.duration:.0f} s per CPU, busy 0.8 ms / "
          f"sleep 0.2 ms")
    for r in rows:
        print(f"cpu{r['cpu']} ({r['policy']}): gaps > 0.1 ms {r['gaps_over_0.1ms']}, "
              f"> 0.5 ms {r['over_0.5ms']}, > 1 ms {r['over_1ms']}, max {r['max_ms']:.2f} ms")


if __name__ == "__main__":
    main()
