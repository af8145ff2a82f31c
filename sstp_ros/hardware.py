"""The PS's hardware interface (the ros2_control shape) and the two implementations shipped.

The ``ps`` node (``sstp_ros.nodes.ps_node``) owns the whole HS contract: lifecycle, refusal
rules, trips, NS-lost, the servo clock. A device only has to move and measure, once per
servo tick in real time (once per command in lock-step):

- ``apply(setpoint)``: command the actuators to these displacements [m] now;
- ``read()``: what the displacement transducers [m] and load cells [N] read now;
- ``hold()``: freeze where it is (the lab's safe state); must not raise;
- ``reset(seed)`` (optional): new specimen, actuators home. A device without it makes the
  node offer no ``~/reset_specimen`` service.

Raising from ``apply``/``read`` is a fault: the node trips (holds, deactivates, reports the
text). A factory builds a device from :class:`HardwareParams`; the node's ``hardware``
parameter names it: ``emulator``, ``loopback`` or ``"module:callable"`` (a lab's driver,
see docs/real_actuator.md).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sstp_ros.config import ExperimentConfig
from sstp_ros.physics.emulator import EmulatedPS


class ActuatorHardware(Protocol):
    def apply(self, setpoint: np.ndarray) -> None: ...

    def read(self) -> tuple[np.ndarray, np.ndarray]: ...

    def hold(self) -> None: ...


@dataclass(frozen=True)
class HardwareParams:
    """What a hardware factory gets at configure time."""

    experiment: ExperimentConfig  # actuator ids, limits, dt, servo settings
    ideal: bool  # emulator: no lag, no noise
    seed: int  # emulator: noise seed
    tick: float  # wall time between two apply() calls [s]: the servo period, or dt in lock-step
    stiffness: float  # loopback spring [N/m]


HardwareFactory = Callable[[HardwareParams], ActuatorHardware]


def emulator(params: HardwareParams) -> EmulatedPS:
    """The emulated lab (actuator plant + degrading specimen + transducer noise) as a device:
    the plant is integrated per ``apply`` over ``params.tick`` of wall time, so a lag and a
    delay are milliseconds, not steps, in a real-time test (``physics.emulator``)."""
    return EmulatedPS.from_config(params.experiment, ideal=params.ideal, seed=params.seed,
                                  dt=params.tick)


class LoopbackSpring:
    """Stand-in device: an ideal actuator on a linear spring (force = stiffness * position).
    The smallest complete driver: a lab's replaces these four methods."""

    def __init__(self, params: HardwareParams) -> None:
        self.stiffness = params.stiffness
        self.position = np.zeros(len(params.experiment.specimen))

    def apply(self, setpoint: np.ndarray) -> None:
        self.position = np.array(setpoint, dtype=float)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.position, self.stiffness * self.position

    def hold(self) -> None:
        pass  # an ideal actuator on a spring stays where it was last commanded

    def reset(self, seed: int | None = None) -> None:
        self.position = np.zeros_like(self.position)


SHIPPED: dict[str, HardwareFactory] = {"emulator": emulator, "loopback": LoopbackSpring}


def load_hardware_factory(spec: str) -> HardwareFactory:
    """``emulator``, ``loopback`` or ``"package.module:attr"`` (a lab's device factory)."""
    if spec in SHIPPED:
        return SHIPPED[spec]
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"hardware {spec!r} is not 'emulator', 'loopback' or "
                         "'module:callable'")
    obj = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    if not callable(obj):
        raise TypeError(f"hardware {spec!r} is not callable")
    return obj
