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
from sstp_ros.physics.emulator import EmulatedPS
from sstp_ros.physics.ground_motion import Pulse, read_at2
from sstp_ros.physics.responses import ResponseTracker
from sstp_ros.physics.structure import Structure
from sstp_ros.physics.substructure import NumericalSubstructure


def time_grid(cfg: ExperimentConfig) -> np.ndarray:
    n_steps = int(round(cfg.simulation.duration / cfg.simulation.dt))
    return np.arange(n_steps + 1) * cfg.simulation.dt


def ground_acceleration(cfg: ExperimentConfig, vp=None, tp=None) -> np.ndarray:
    """(n, n_steps + 1) ground acceleration on the test's time grid."""
    t = time_grid(cfg)
    gm = cfg.ground_motion
    if isinstance(gm, AT2Config):
        return read_at2(Path(gm.file), gm.scale).acceleration(t)
    if vp is None or tp is None:
        raise ValueError("a pulse ground motion needs vp and tp")
    return Pulse.of(vp, tp, gm.gamma_p, gm.nu, gm.t0).acceleration(t)


@dataclass
class SimulationResult:
    responses: dict[str, np.ndarray]  # (n,) each: peak_du [m], peak_r [N], energy [J]
    steps: int
    history: dict[str, np.ndarray] = field(default_factory=dict)  # (T+1, m) when recorded


def run_hybrid(
    ns: NumericalSubstructure, ps: EmulatedPS, record: bool = False
) -> SimulationResult:
    """Close the NS with the PS step by step, as the nodes do over DDS."""
    n, m = ns.state.u.shape[0], ns.structure.n_act
    tracker = ResponseTracker(n, m)
    hist = {"command": [], "du": [], "r": []} if record else None
    zero = np.zeros((n, m))
    if record:
        hist["command"].append(zero)
        hist["du"].append(zero)
        hist["r"].append(zero)
    while not ns.done:
        cmd = ns.next_command()
        reason = ps.check_command(cmd)
        if reason:
            ps.hold()
            raise ActuatorFault(f"step {ns.k + 1}: {reason}")
        du, r = ps.respond(cmd)
        tracker.update(du, r)
        ns.close_step(r)
        if record:
            hist["command"].append(cmd)
            hist["du"].append(du)
            hist["r"].append(r)
    history = {}
    if record:
        history = {k: np.stack(v, axis=1) for k, v in hist.items()}  # (n, T+1, m)
        history["t"] = np.arange(ns.n_steps + 1) * ns.dt
    return SimulationResult(tracker.summary(), ns.n_steps, history)


def simulate(
    cfg: ExperimentConfig,
    vp=None,
    tp=None,
    model: str = "hs",
    ideal: bool = True,
    seed: int | None = 0,
    record: bool = False,
) -> SimulationResult:
    """One test per (vp, tp) pair (arrays allowed): 'hs' = degrading specimen, 'cs' = classical.

    ideal=False runs the HS through the configured actuator plant and transducer noise.
    """
    if model not in ("hs", "cs"):
        raise ValueError(f"model must be 'hs' or 'cs', got {model!r}")
    structure = Structure.from_config(cfg)
    ag = ground_acceleration(cfg, vp, tp)
    ns = NumericalSubstructure(structure, cfg.simulation.integrator, cfg.simulation.dt, ag)
    ps = EmulatedPS.from_config(cfg, model, ideal=ideal or model == "cs", n=ag.shape[0], seed=seed)
    return run_hybrid(ns, ps, record)
