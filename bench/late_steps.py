"""Why 1 kHz steps are late: the kernel's own events around each late step (ftrace).

Runs ``sstp bench loop --rate 1000`` while a private ftrace instance records scheduler,
interrupt and IPI events on every CPU; the NS writes each late step into that trace
(``SSTP_TRACE_MARKER``). A step is *stalled* when its own round trip (command sent ->
measurement in) exceeds the period; the other late steps left late, catching up after a stall.
For each stalled step, in its window, the tool finds

- the longest wake-up onto an idle CPU: a thread made runnable (``sched_waking``) and the
  moment that CPU ran it (``sched_switch``); an idle CPU polls (the NS's 0 us latency
  request), so this takes microseconds unless the vCPU was not running;
- the longest interrupt: a handler's entry to its exit (microseconds normally; milliseconds
  when the hypervisor takes the vCPU away mid-handler);
- the longest silence of a busy CPU beyond a timer tick (4 ms): not even the tick came, so
  the vCPU was not running.

A stall is put down to the machine when one of these covers at least half of it, else to
"software or unproven": our code, DDS, other processes, or the machine in ways these three
cannot prove. The split is conservative for the machine. Needs root (tracefs); the instance
is removed after.

    sudo python bench/late_steps.py [--duration 20] [--show 5] [--save trace.txt | --load trace.txt]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

TRACEFS = Path("/sys/kernel/tracing")
EVENTS = ("sched:sched_waking", "sched:sched_switch", "irq_vectors:*", "irq:irq_handler_entry",
          "irq:irq_handler_exit", "ipi:ipi_send_cpu")
LINE = re.compile(r"^\s*(?P<task>.+?)-(?P<pid>\d+)\s+\[(?P<cpu>\d+)\]\s+\S+\s+(?P<t>[\d.]+):"
                  r"\s+(?P<event>\w+):\s?(?P<rest>.*)$")
PERIOD_NS = 1_000_000
SPIN_NS = 300_000  # the NS busy-waits this long before each command's deadline
LEAD_IN_NS = 50_000_000
TICK_MS = 4.0  # CONFIG_HZ = 250 on this kernel: a busy CPU takes a tick at least this often


@dataclass
class Event:
    t_ns: int
    cpu: int
    name: str
    rest: str


@dataclass
class Stall:
    step: int
    length_ms: float  # window: command due (or sent, mid catch-up) -> measurement in
    wake_ms: float
    wake_what: str
    irq_ms: float
    irq_what: str
    silence_ms: float
    silence_what: str

    @property
    def machine(self) -> bool:
        return max(self.wake_ms, self.irq_ms, self.silence_ms) >= 0.5 * self.length_ms


def parse(text: str) -> tuple[list[Event], list[dict[str, int]]]:
    events, late = [], []
    for line in text.splitlines():
        m = LINE.match(line)
        if not m:
            continue
        t_ns = round(float(m["t"]) * 1e9)
        if m["event"] == "tracing_mark_write":
            f = m["rest"].split()
            if f[:3] == ["sstp", "late", "step"]:
                late.append({"step": int(f[3]), "send": int(f[5]), "arrival": int(f[7]),
                             "deadline": int(f[9])})
            continue
        events.append(Event(t_ns, int(m["cpu"]), m["event"], m["rest"]))
    return events, late


def running_at_start(lead_in: list[Event]) -> dict[int, str]:
    """Which task each CPU runs when a window opens (the last switch before it)."""
    running: dict[int, str] = {}
    for e in lead_in:
        if e.name == "sched_switch":
            running[e.cpu] = re.search(r"next_comm=(\S+)", e.rest)[1]
    return running


def longest_idle_wake(lead_in: list[Event], window: list[Event]) -> tuple[float, str]:
    """The longest wait of a thread woken onto an idle CPU until that CPU ran it.

    With the 0 us latency request an idle CPU polls, so it should switch within microseconds;
    a millisecond means the vCPU was not running. (A wait behind a busy CPU is not counted:
    that may be our own threads.)
    """
    running = running_at_start(lead_in)
    waking: dict[str, tuple[int, str, int]] = {}
    best = (0.0, "")
    for e in window:
        if e.name == "sched_waking":
            target = int(re.search(r"target_cpu=(\d+)", e.rest)[1])
            if running.get(target, "").startswith("swapper"):
                pid = re.search(r"pid=(\d+)", e.rest)[1]
                waking.setdefault(pid, (e.t_ns, re.search(r"comm=(\S+)", e.rest)[1], target))
        elif e.name == "sched_switch":
            running[e.cpu] = re.search(r"next_comm=(\S+)", e.rest)[1]
            pid = re.search(r"next_pid=(\d+)", e.rest)[1]
            if pid in waking:
                t0, comm, target = waking.pop(pid)
                wait = (e.t_ns - t0) * 1e-6
                if wait > best[0]:
                    best = (wait, f"{comm} woken onto idle cpu{target}, ran {wait:.2f} ms later")
    return best


def longest_irq(window: list[Event]) -> tuple[float, str]:
    entered: dict[int, Event] = {}
    best = (0.0, "")
    for e in window:
        if e.name.endswith("_entry") and not e.name.startswith("softirq"):
            entered[e.cpu] = e
        elif e.name.endswith("_exit") and e.cpu in entered:
            start = entered.pop(e.cpu)
            took = (e.t_ns - start.t_ns) * 1e-6
            if took > best[0]:
                best = (took, f"{start.name} on cpu{e.cpu} took {took:.2f} ms")
    return best


def longest_busy_silence(lead_in: list[Event], window: list[Event]) -> tuple[float, str]:
    """The longest stretch beyond one timer tick without any event on a busy CPU.

    A CPU running a task takes a tick every TICK_MS at the latest; a longer silence means
    the vCPU itself was not running. (Shorter ones prove nothing: that may be our code.)
    """
    running = running_at_start(lead_in)
    last: dict[int, int] = {}
    best = (0.0, "")
    for e in window:
        task = running.get(e.cpu, "")
        if e.cpu in last and task and not task.startswith("swapper"):
            quiet = (e.t_ns - last[e.cpu]) * 1e-6
            if quiet > TICK_MS and quiet > best[0]:
                best = (quiet, f"cpu{e.cpu} silent {quiet:.2f} ms (no tick) running {task}")
        last[e.cpu] = e.t_ns
        if e.name == "sched_switch":
            running[e.cpu] = re.search(r"next_comm=(\S+)", e.rest)[1]
    return best


def stalls(events: list[Event], late: list[dict[str, int]]) -> list[Stall]:
    """The late steps that start something: the first of a run of late steps (its window
    opens when its command was due, so a late wake-up of the NS counts too), and any whose
    own round trip exceeds the period (a second stall during a catch-up)."""
    import bisect

    times = [e.t_ns for e in events]
    late_steps = {s["step"] for s in late}
    out = []
    for s in sorted(late, key=lambda s: s["step"]):
        first = s["step"] - 1 not in late_steps
        if not first and s["arrival"] - s["send"] <= PERIOD_NS:
            continue  # left late, catching up after the stall before it
        start = s["deadline"] - PERIOD_NS - SPIN_NS if first else s["send"]
        i0, i1 = bisect.bisect_left(times, start), bisect.bisect_right(times, s["arrival"])
        lead_in = events[bisect.bisect_left(times, start - LEAD_IN_NS):i0]
        window = events[i0:i1]
        out.append(Stall(s["step"], (s["arrival"] - start) * 1e-6,
                         *longest_idle_wake(lead_in, window), *longest_irq(window),
                         *longest_busy_silence(lead_in, window)))
    return out


def late_steps_by_cause(late: list[dict[str, int]], found: list[Stall]) -> dict[str, int]:
    """Each late step counted with the stall it follows (a stall makes the next few steps
    late too: they leave at once and catch up ~0.8 ms per step)."""
    by_step = {s.step: s for s in found}
    counts = {"machine": 0, "unproven": 0}
    cause = "unproven"
    for step in sorted(s["step"] for s in late):
        if step in by_step:
            cause = "machine" if by_step[step].machine else "unproven"
        counts[cause] += 1
    return counts


def ftrace(path: Path, name: str, value: str) -> None:
    (path / name).write_text(value)


def record(duration: float) -> tuple[str, dict]:
    """One benchmark run under a private ftrace instance; (trace text, benchmark JSON)."""
    inst = TRACEFS / "instances" / f"sstp-late-steps-{os.getpid()}"
    inst.mkdir()
    try:
        ftrace(inst, "trace_clock", "mono")  # the NS's time.monotonic_ns stamps
        ftrace(inst, "buffer_size_kb", str(int(60_000 * max(duration, 1.0) / 20)))
        fd = os.open(inst / "set_event", os.O_WRONLY | os.O_APPEND)  # tracefs: no seek
        try:
            for event in EVENTS:
                os.write(fd, event.encode() + b"\n")
        finally:
            os.close(fd)
        ftrace(inst, "tracing_on", "1")
        env = {**os.environ, "SSTP_TRACE_MARKER": str(inst / "trace_marker")}
        run = subprocess.run([sys.executable, "-m", "sstp_ros.cli", "bench", "loop", "--rate",
                              "1000", "--duration", str(duration), "--json"], env=env,
                             capture_output=True, text=True, check=False)
        ftrace(inst, "tracing_on", "0")
        if run.returncode != 0:
            raise SystemExit(f"sstp bench loop failed ({run.returncode}): {run.stderr[-2000:]}")
        return (inst / "trace").read_text(), json.loads(run.stdout.splitlines()[-1])
    finally:
        ftrace(inst, "set_event", "")
        inst.rmdir()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--show", type=int, default=5, help="print this many of the worst stalls")
    ap.add_argument("--save", type=Path, help="also write the raw trace to this file")
    ap.add_argument("--load", type=Path, help="analyse a trace saved by --save; run nothing")
    args = ap.parse_args()
    if args.load:
        text = args.load.read_text()
    else:
        if not (TRACEFS / "instances").is_dir():
            raise SystemExit(f"no ftrace instances under {TRACEFS} (needs root and tracefs)")
        text, bench = record(args.duration)
        print(f"bench: {bench['late_steps']} late of {bench['steps']} steps "
              f"({bench['late_fraction']:.4f}), latency p50 {bench['latency_p50_ms']:.3f} ms")
        if args.save:
            args.save.write_text(text)
    events, late = parse(text)
    found = stalls(events, late)
    machine = [s for s in found if s.machine]
    print(f"{len(events)} kernel events, {len(late)} late steps marked")
    blame = late_steps_by_cause(late, found)
    print(f"stalls (first late step of a run, or a round trip > 1 ms): {len(found)}; put down "
          f"to the machine (a runnable thread not run, an interrupt stretched, or a busy CPU "
          f"silent past a tick, for at least half the stall): {len(machine)}")
    print(f"late steps in the wake of a stall put down to the machine: {blame['machine']}, "
          f"software or unproven: {blame['unproven']}")
    for s in sorted(found, key=lambda s: -s.length_ms)[:args.show]:
        print(f"  step {s.step}: {'machine' if s.machine else 'unproven'}, {s.length_ms:.2f} ms "
              f"from due to answered; wake-up: "
              f"{s.wake_what or '-'}; interrupt: {s.irq_what or '-'}; silence: "
              f"{s.silence_what or '-'}")


if __name__ == "__main__":
    main()
