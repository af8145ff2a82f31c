"""Offline hybrid simulation: the NS step function closed with an in-process PS.

`simulate` runs the HS model (degrading specimen, optionally through the emulated actuator with
noise) or the CS model (classical Bouc-Wen), for one (Vp, Tp) or a whole batch of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sstp_ros.config import AT2Config, ExperimentConfig
from sstp_ros.physics.actuator import ActuatorFault
from sstp_ros.physics.compensation import NoCompensation, make_compensator
from sstp_ros.physics.emulator import EmulatedPS
from sstp_ros.physics.ground_motion import Pulse, StepMotion, read_at2
from sstp_ros.physics.responses import ResponseTracker
from sstp_ros.physics.structure import Structure
from sstp_ros.physics.substructure import NumericalSubstructure
from sstp_ros.physics.tracking import tracking_criteria


def time_grid(cfg: ExperimentConfig) -> np.ndarray:
    n_steps = int(round(cfg.simulation.duration / cfg.simulation.dt))
    return np.arange(n_steps + 1) * cfg.simulation.dt


def ground_motion(cfg: ExperimentConfig, vp=None, tp=None) -> StepMotion:
    """The test's ground acceleration on its step grid, evaluated lazily (what the NS uses)."""
    gm = cfg.ground_motion
    n_steps = time_grid(cfg).size - 1
    if isinstance(gm, AT2Config):
        motion = read_at2(Path(gm.file), gm.scale)
    elif vp is None or tp is None:
        raise ValueError("a pulse ground motion needs vp and tp")
    else:
        motion = Pulse.of(vp, tp, gm.gamma_p, gm.nu, gm.t0)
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


def run_hybrid(
    ns: NumericalSubstructure, ps: EmulatedPS, record: bool = False, compensator=None,
    tracking: bool = False,
) -> SimulationResult:
    """Close the NS with the PS step by step, as the nodes do over DDS.

    The integrator's target goes through the compensator (none by default) to become the
    command; ``tracking`` computes the RTHS tracking criteria of target vs measured.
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
        per_test = [tracking_criteria(history["target"][i, 1:], history["du"][i, 1:], ns.dt)
                    for i in range(n)]
        crit = {k: np.array([c[k] for c in per_test]) for k in per_test[0]}
    if not record:
        history = {}
    return SimulationResult(tracker.summary(), ns.n_steps, history, crit)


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
) -> SimulationResult:
    """One test per (vp, tp) pair (arrays allowed): 'hs' = degrading specimen, 'cs' = classical.

    ideal=False runs the HS through the configured actuator plant and transducer noise, and
    the configured delay compensation (``compensation=False`` switches it off);
    ``tracking`` adds the RTHS tracking criteria J1-J3 to the result.
    """
    if model not in ("hs", "cs"):
        raise ValueError(f"model must be 'hs' or 'cs', got {model!r}")
    structure = Structure.from_config(cfg)
    ag = ground_motion(cfg, vp, tp)
    ns = NumericalSubstructure(structure, cfg.simulation.integrator, cfg.simulation.dt, ag)
    lab = not ideal and model == "hs"
    ps = EmulatedPS.from_config(cfg, model, ideal=not lab, n=ag.n, seed=seed)
    comp = None
    if lab and compensation:
        comp = make_compensator(cfg.compensation, cfg.simulation.dt, (ag.n, structure.n_act))
    return run_hybrid(ns, ps, record, comp, tracking)
