"""Real-time settings of a node process, from the environment (set by the launcher).

``SSTP_RT_CPU``: pin the process to this CPU (os.sched_setaffinity); ``SSTP_RT_FIFO``: run it
under SCHED_FIFO at this priority (os.sched_setscheduler). Applied in ``main`` before
``rclpy.init`` so every thread (DDS receive threads, executors) inherits them. Where the
system refuses (no CAP_SYS_NICE, a single CPU), the process runs on and the refusal is kept
as a note for the node to report, never an error.
"""

from __future__ import annotations

import os

NOTES: list[str] = []
APPLIED: dict[str, int] = {}


def apply_from_env() -> list[str]:
    cpu, prio = os.environ.get("SSTP_RT_CPU", ""), os.environ.get("SSTP_RT_FIFO", "")
    if cpu:
        try:
            os.sched_setaffinity(0, {int(cpu)})
            APPLIED["cpu"] = int(cpu)
        except (OSError, ValueError, AttributeError) as exc:
            NOTES.append(f"cpu affinity {cpu!r} refused ({exc})")
    if prio:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(prio)))
            APPLIED["fifo_priority"] = int(prio)
        except (OSError, ValueError, AttributeError) as exc:
            NOTES.append(f"SCHED_FIFO {prio!r} refused ({exc}); normal scheduling")
    return NOTES


def lower_main_thread() -> None:
    """Run the calling (main) thread one SCHED_FIFO priority below the rest of the process.

    Called once the DDS threads and the data-path thread exist (they keep the configured
    priority). The main thread runs the main node's executor (timers, services, diagnostics):
    at equal FIFO priority on the same CPU it ran to completion before a waiting step could
    (FIFO does not time-slice); under normal scheduling it could be preempted while holding
    the GIL, and a step then waited for the GIL behind other processes' time slices. One
    priority lower it never preempts a step and is never preempted while a step waits for it.
    """
    prio = APPLIED.get("fifo_priority")
    if prio is None:
        return
    lower = max(os.sched_get_priority_min(os.SCHED_FIFO), prio - 1)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(lower))  # 0 = this thread
        APPLIED["main_thread_priority"] = lower
    except OSError as exc:
        NOTES.append(f"main thread kept FIFO {prio} ({exc})")


def launcher_env(role: str, time_scale: float) -> dict[str, str]:
    """Env for a node of an HS test: real time pins NS and PS to different CPUs, FIFO 10.

    ``SSTP_RT=0`` disables it, ``SSTP_RT=all`` applies it to lock-step runs too.
    """
    mode = os.environ.get("SSTP_RT", "1")  # 0: never, 1: real time only, all: lock-step too
    if mode == "0" or (time_scale <= 0 and mode != "all"):
        return {}
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    env = {"SSTP_RT_FIFO": os.environ.get("SSTP_RT_FIFO", "10")}
    if len(cpus) >= 2 and role in ("ns", "ps"):
        env["SSTP_RT_CPU"] = str(cpus[0] if role == "ns" else cpus[1])
    return env
