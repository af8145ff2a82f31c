"""Offline hybrid simulation: the NS step function closed with an in-process PS.

`simulate` runs the HS model (degrading specimen, optionally through the emulated actuator with
noise) or the CS model (classical Bouc-Wen), for one (Vp, Tp) or a whole batch of them; a 3-D
campaign also varies the pulse's gamma_p per test (default: the config's).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sstp_ros.core.config import AT2Config, ExperimentConfig, RecordConfig
from sstp_ros.physics.actuator import ActuatorFault
from sstp_ros.physics.compensation import NoCompensation, make_compensator
from sstp_ros.physics.emulator import EmulatedPS
from sstp_ros.physics.ground_motion import Pulse, StepMotion, read_at2, read_record
from sstp_ros.physics.responses import ResponseTracker
from sstp_ros.physics.rths_criteria import j4_reference
from sstp_ros.physics.stability import StabilityGuard, StabilityTrip, guard_enabled
from sstp_ros.physics.structure import Structure
from sstp_ros.physics.substructure import NumericalSubstructure
from sstp_ros.physics.tracking import tracking_criteria


def time_grid(cfg: ExperimentConfig) -> np.ndarray:
    n_steps = int(round(cfg.simulation.duration / cfg.simulation.dt))
    return np.arange(n_steps + 1) * cfg.simulation.dt


def ground_motion(cfg: ExperimentConfig, vp=None, tp=None, gamma_p=None, tests: int = 1,
                  ) -> StepMotion:
    """The test's ground acceleration on its step grid, evaluated lazily (what the NS uses);
    ``gamma_p`` (scalar or per test) replaces the config's; a recorded motion for ``tests``
    tests side by side."""
    gm = cfg.ground_motion
    n_steps = time_grid(cfg).size - 1
    if isinstance(gm, RecordConfig):
        motion = read_record(gm).copies(tests)
    elif isinstance(gm, AT2Config):
        motion = read_at2(Path(gm.file), gm.scale).copies(tests)
    elif vp is None or tp is None:
        raise ValueError("a pulse ground motion needs vp and tp")
    else:
        motion = Pulse.of(vp, tp, gm.gamma_p if gamma_p is None else gamma_p, gm.nu, gm.t0)
    return StepMotion(motion, cfg.simulation.dt, n_steps)


def ground_acceleration(cfg: ExperimentConfig, vp=None, tp=None) -> np.ndarray:
    """(n, n_steps + 1) ground acceleration on the test's time grid (figures, checks)."""
    return ground_motion(cfg, vp, tp).full()


@dataclass
class SimulationResult:
    responses: dict[str, np.ndarray]  # (n,) each: peak_du [m], peak_r [N], energy [J]
    steps: int
    history: dict[str, np.ndarray] = field(default_factory=dict)  # (n, T+1, m) when recorded
    # (n,) each: J1_delay_ms, J2_rms_pct, J3_peak_pct of target vs measured displacement
    tracking: dict[str, np.ndarray] = field(default_factory=dict)
    # (n,) each: the stability indicator's peak and its first step past the threshold (-1:
    # never), when a guard watched the tests
    stability: dict[str, np.ndarray] = field(default_factory=dict)


def run_hybrid(
    ns: NumericalSubstructure, ps: EmulatedPS, record: bool = False, compensator=None,
    tracking: bool = False, guard: StabilityGuard | None = None,
    reference: np.ndarray | None = None,
) -> SimulationResult:
    """Close the NS with the PS step by step, as the nodes do over DDS.

    The integrator's target goes through the compensator (none by default) to become the
    command; ``tracking`` computes the RTHS tracking criteria of target vs measured (J4
    against ``reference``, (n, T + 1, m), when given). A
    ``guard`` watches every step as the NS node's does; an enabled one that trips holds the
    PS and raises :class:`~sstp_ros.physics.stability.StabilityTrip`.
    """
    n, m = ns.state.u.shape[0], ns.structure.n_act
    comp = compensator or NoCompensation((n, m))
    tracker = ResponseTracker(n, m)
    keep = record or tracking
    hist = {"target": [], "command": [], "du": [], "r": []} if keep else None
    if keep:
        zero = np.zeros((n, m))
        for v in hist.values():
            v.append(zero)
    while not ns.done:
        target = ns.next_command()
        cmd = comp.command(target)
        reason = ps.check_command(cmd)
        if reason:
            ps.hold()
            raise ActuatorFault(f"step {ns.k + 1}: {reason}")
        du, r = ps.respond(cmd)
        comp.observe(cmd, du)
        tracker.update(du, r)
        ns.close_step(r)
        if guard is not None:
            reason = guard.update(ns.k, target, du, r, ns.state.v)
            if reason:
                ps.hold()
                raise StabilityTrip(f"step {ns.k}: {reason}")
        if keep:
            hist["target"].append(target)
            hist["command"].append(cmd)
            hist["du"].append(du)
            hist["r"].append(r)
    history, crit = {}, {}
    if keep:
        history = {k: np.stack(v, axis=1) for k, v in hist.items()}  # (n, T+1, m)
        history["t"] = np.arange(ns.n_steps + 1) * ns.dt
    if tracking:
        per_test = [tracking_criteria(history["target"][i, 1:], history["du"][i, 1:], ns.dt,
                                      None if reference is None else reference[i, 1:])
                    for i in range(n)]
        crit = {k: np.array([c[k] for c in per_test]) for k in per_test[0]}
    if not record:
        history = {}
    stability = {} if guard is None else {"max": guard.indicator.max_value.copy(),
                                          "exceeded_step": guard.trip_step.copy()}
    return SimulationResult(tracker.summary(), ns.n_steps, history, crit, stability)


def simulate(
    cfg: ExperimentConfig,
    vp=None,
    tp=None,
    model: str = "hs",
    ideal: bool = True,
    seed: int | None = 0,
    record: bool = False,
    tracking: bool = False,
    compensation: bool = True,
    gamma_p=None,
    clock: float = 1.0,
    stability: bool | None = None,
    tests: int = 1,
) -> SimulationResult:
    """One test per (vp, tp) pair (arrays allowed): 'hs' = degrading specimen, 'cs' = classical.

    ``gamma_p`` (scalar or one per test) replaces the config's pulse gamma_p.
    ideal=False runs the HS through the configured actuator plant and transducer noise, and
    the configured delay compensation (``compensation=False`` switches it off);
    ``tracking`` adds the RTHS tracking criteria J1-J3 and the FEI to the result, and J4 for
    linear specimens. ``tests``: a recorded motion run by that many tests side by side (an
    uncertain plant's draws seed + i). ``clock``: wall seconds
    of the PS per second of the structure (a lab at time scale S: each NS step takes dt S, a
    rate-dependent specimen feels velocity / S, the actuator's lag and delay are in wall
    time); 1, the structure's own time, gives the bits of a run without it. ``stability``:
    the stability guard ends a test past its threshold (True), only watches (False), or is
    left out (None, the default, unless the config's ``stability.guard`` is on).
    """
    if model not in ("hs", "cs"):
        raise ValueError(f"model must be 'hs' or 'cs', got {model!r}")
    lab = not ideal and model == "hs"
    ag = ground_motion(cfg, vp, tp, gamma_p, tests)
    structure = Structure.from_config(cfg, ag.n, ideal=not lab)
    ns = NumericalSubstructure(structure, cfg.simulation.integrator, cfg.simulation.dt, ag)
    ps = EmulatedPS.from_config(cfg, model, ideal=not lab, n=ag.n, seed=seed,
                                dt=cfg.simulation.dt * clock)
    comp = None
    if lab and compensation:
        comp = make_compensator(cfg.compensation, cfg.simulation.dt, (ag.n, structure.n_act),
                                clock)
    if stability is None and guard_enabled(cfg.stability, real_time=False):
        stability = True
    guard = (None if stability is None else
             StabilityGuard(structure, cfg.simulation.dt, cfg.stability, stability, ag.n))
    reference = j4_reference(cfg, ns) if tracking else None
    return run_hybrid(ns, ps, record, comp, tracking, guard, reference)


def simulate_servo(
    cfg: ExperimentConfig,
    vp=None,
    tp=None,
    time_scale: float = 1.0,
    ideal: bool = False,
    seed: int | None = 0,
    compensation: bool = True,
    latency_ticks: int | Sequence[int] = 0,
    stalls: tuple[tuple[int, int], ...] = (),
    timeout: float = 2.0,
) -> tuple[SimulationResult, dict[str, float]]:
    """One real-time test offline: the NS, the PS's servo clock and the emulated lab per tick.

    The same models as a real-time test over DDS (``servo.ServoLoop`` on the PS's servo
    thread), with the transport replaced by a rule: the NS's next target reaches the PS
    ``latency_ticks`` servo ticks after the measurement that triggered it (0: before the next
    tick; a sequence: step k's is ``latency_ticks[k % len]``, the jitter of a real loop), and
    nothing arrives during a stall ``(first tick, ticks)``. Returns the result (as
    :func:`simulate`, with tracking) and the servo counters.
    """
    from sstp_ros.physics.servo import ServoClock, ServoLoop, servo_settings

    settings = servo_settings(cfg, time_scale, timeout)
    structure = Structure.from_config(cfg, ideal=ideal)
    ns = NumericalSubstructure(structure, cfg.simulation.integrator, cfg.simulation.dt,
                               ground_motion(cfg, vp, tp))
    lab = not ideal
    ps = EmulatedPS.from_config(cfg, "hs", ideal=ideal, seed=seed, dt=settings.wall_period)
    m = structure.n_act
    comp = (make_compensator(cfg.compensation, cfg.simulation.dt, (1, m), time_scale)
            if lab and compensation else NoCompensation((1, m)))
    loop = ServoLoop(ServoClock(settings, np.zeros(m)), ps, ps.limits)
    tracker = ResponseTracker(1, m)
    targets, measured = [], []
    stalled = set()
    for first, length in stalls:
        stalled.update(range(first, first + length))
    latencies = np.atleast_1d(np.asarray(latency_ticks, dtype=int))
    tick, send_at, cmd = 0, 0, None
    counters: dict[str, float] = {}

    def close(answers: list, first_tick: int) -> bool:
        """Close the answered step; the NS's next target is due ``latency`` after first_tick."""
        nonlocal cmd, send_at, counters
        for _tag, du, r in answers:
            du, r = du.reshape(1, m), r.reshape(1, m)
            comp.observe(cmd, du)
            tracker.update(du, r)
            ns.close_step(r)
            measured.append(du[0])
            counters = loop.clock.counters()  # up to the last answer, not the idle tail
            cmd, send_at = None, first_tick + latencies[ns.k % len(latencies)]
        return bool(answers)

    while not ns.done:
        # between ticks: the target due arrives; a late one is answered at once
        while not ns.done:
            if cmd is None:
                target = ns.next_command()
                cmd = comp.command(target)
                targets.append(target[0])
            if send_at < 0 or tick < send_at or tick in stalled:
                break
            loop.clock.push(cmd[0], ns.k + 1)
            send_at = -1  # sent; the next one waits for this step's answer
            if not close(loop.take(), tick):
                break
        if ns.done:
            break
        close(loop.tick(), tick + 1)
        tick += 1
        if loop.clock.timed_out:
            raise ActuatorFault(f"step {ns.k + 1}: servo timed out (no target)")
    reference = j4_reference(cfg, ns)
    crit = tracking_criteria(np.array(targets), np.array(measured), ns.dt,
                             None if reference is None else reference[0, 1:len(measured) + 1])
    result = SimulationResult(tracker.summary(), ns.n_steps, {},
                              {k: np.array([v]) for k, v in crit.items()})
    return result, counters


def drive_servo(cfg: ExperimentConfig, targets: np.ndarray, time_scale: float,
                ideal: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The HS specimen on the servo clock along a given target stream (T, m), one target per
    NS step, each sent when the previous was answered: the measured (du, r), (T, m) each.

    No structure: what a specimen feels from the clock alone (a damper at time scale S sees
    the targets' velocity / S)."""
    from sstp_ros.physics.servo import ServoClock, ServoLoop, servo_settings

    settings = servo_settings(cfg, time_scale, timeout=0.0)
    ps = EmulatedPS.from_config(cfg, "hs", ideal=ideal, dt=settings.wall_period)
    targets = np.asarray(targets, dtype=float)
    loop = ServoLoop(ServoClock(settings, np.zeros(targets.shape[1])), ps, ps.limits)
    du, r = np.empty_like(targets), np.empty_like(targets)
    for k, target in enumerate(targets):
        loop.clock.push(target, k + 1)
        answers = []
        while not answers:
            answers = loop.tick()
        du[k], r[k] = answers[0][1], answers[0][2]
    return du, r
