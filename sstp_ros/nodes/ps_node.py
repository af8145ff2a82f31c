"""PS node: a managed (lifecycle) node ``ps`` that puts an actuator model on the HS contract.

A thin adapter: the physics (or a real actuator driver) is a ROS-free :class:`PSModel`; this
node only enforces the contract (``sstp_ros.contract``, ``docs/contract.md``):

- only ACTIVE applies commands; every applied command is answered by exactly one measurement
  with the command's stamp;
- a refused command (NaN/inf, out of stroke or velocity, wrong names or length, stale, or a
  model fault) is neither applied nor echoed: the node holds, deactivates (ACTIVE -> INACTIVE)
  and reports the reason on /diagnostics;
- deactivate, cleanup, shutdown and error all hold the actuator (the lab's safe state);
- if commands stop mid-test for longer than ``ns_timeout`` (NS lost) it holds and reports.

Parameters: ``config`` (experiment YAML, "" = the default), ``ideal`` (no lag/noise), ``seed``,
``model_factory`` ("module:callable" taking :class:`PSModelParams`), ``ns_timeout`` [s],
``max_command_age`` [s] (DDS source-to-receive age; needs synced clocks across hosts),
``diagnostics_period`` [s]. Values of 0 disable the timeout, the age check and the periodic
report.
"""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
import rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_srvs.srv import Trigger

from sstp_ros import contract as c
from sstp_ros.nodes import runtime
from sstp_ros.nodes.lifecycle_guard import LifecycleGuard

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


class PSModel(Protocol):
    """What the node needs from a PS (emulator or real actuator driver); one test, m actuators."""

    actuator_ids: list[str]

    def reset(self, seed: int | None = None) -> None:
        """Virgin specimen, actuator home; `seed` re-seeds emulated noise (hardware ignores it)."""

    def check_command(self, du_cmd: np.ndarray, dt: float) -> str | None: ...

    def respond(self, du_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def hold(self) -> None: ...


@dataclass(frozen=True)
class PSModelParams:
    """The ROS parameters a model factory gets at configure time."""

    config: str
    ideal: bool
    seed: int


ModelFactory = Callable[[PSModelParams], PSModel]

DEFAULT_MODEL_FACTORY = "sstp_ros.nodes.ps_node:emulator_factory"


def emulator_factory(params: PSModelParams) -> PSModel:
    """The shipped emulator (degrading Bouc-Wen specimen + actuator) from an experiment YAML."""
    from sstp_ros.config import load_experiment
    from sstp_ros.physics.emulator import EmulatedPS

    cfg = load_experiment(params.config or None)
    return EmulatedPS.from_config(cfg, ideal=params.ideal, seed=params.seed)


def load_factory(spec: str) -> ModelFactory:
    """Resolve ``"package.module:attr.attr"`` to a callable (how a process is told its model)."""
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"model_factory {spec!r} is not of the form 'module:callable'")
    obj = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    if not callable(obj):
        raise TypeError(f"model_factory {spec!r} is not callable")
    return obj


class PSNode(LifecycleNode):
    """The ``ps`` lifecycle node; ``model_factory`` overrides the ``model_factory`` parameter."""

    def __init__(self, *, model_factory: ModelFactory | None = None, **kwargs) -> None:
        super().__init__(c.PS_NODE_NAME, **kwargs)
        self._lifecycle = LifecycleGuard(self)  # one transition at a time; wrong ones refused
        self._factory_override = model_factory
        self.declare_parameter("config", "")
        self.declare_parameter("ideal", False)
        self.declare_parameter("seed", 0)
        self.declare_parameter("model_factory", DEFAULT_MODEL_FACTORY)
        self.declare_parameter("ns_timeout", 2.0)
        self.declare_parameter("max_command_age", 1.0)
        self.declare_parameter("diagnostics_period", 1.0)

        self.model: PSModel | None = None
        self._model_params: PSModelParams | None = None  # what the model was built/reset with
        self._active = False
        self._state_label = "unconfigured"
        self._ids: list[str] = []
        self._m = 0
        self._last_ns = 0  # stamp of the last applied command in this activation
        self._last_wall_ns = 0  # monotonic time it arrived; 0 = no test running
        self._applied = 0
        self._refused = 0
        self._reason = ""
        self._ns_timeout_ns = 0
        self._max_age_ns = 0
        self._buf: c.JointStateBuffer | None = None
        self._sub = None
        self._pub = None
        self._watchdog = None
        # the HS data path (command in, measurement out) lives on its own small node, spun by
        # its own executor thread (see main): a command wakes a wait set of one subscription,
        # not this node's lifecycle/parameter services and timers
        self.hs_node = rclpy.create_node(f"{c.PS_NODE_NAME}_hs", context=self.context,
                                         start_parameter_services=False)
        self._commander_gid: bytes | None = None  # the sole /hs/command publisher seen

        self._diag_pub = self.create_publisher(
            c.DiagnosticArray, c.DIAGNOSTICS_TOPIC, c.DIAGNOSTICS_QOS
        )
        self.create_service(Trigger, c.RESET_SPECIMEN_SERVICE, self._on_reset)
        period = float(self.get_parameter("diagnostics_period").value)
        if period > 0:
            self.create_timer(period, self._periodic_report)

    def _periodic_report(self) -> None:
        """The current state, so a monitor that missed the one-off report of a hold sees it."""
        if self._reason and not self._active:
            self.report(c.WARN, f"holding: {self._reason}")
        else:
            self.report(c.OK, "status")

    # --- lifecycle --------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Build the model from parameters; a bad config fails the transition, not the node."""
        p = self.get_parameter
        params = PSModelParams(
            config=str(p("config").value), ideal=bool(p("ideal").value), seed=int(p("seed").value)
        )
        try:
            factory = self._factory_override or load_factory(str(p("model_factory").value))
            model = factory(params)
            ids = list(model.actuator_ids)
        except Exception as exc:  # any config/model error: stay UNCONFIGURED and say why
            self._set_state("unconfigured", f"configure failed: {exc}")
            self.get_logger().error(f"configure failed: {exc}")
            self.report(c.ERROR, f"configure failed: {exc}")
            return FAILURE
        self.model, self._ids, self._m = model, ids, len(ids)
        self._model_params = params
        self._ns_timeout_ns = round(float(p("ns_timeout").value) * c.NS_PER_S)
        self._max_age_ns = round(float(p("max_command_age").value) * c.NS_PER_S)
        self._buf = c.JointStateBuffer(ids, effort=True)
        self._pub = self.hs_node.create_publisher(
            c.MEASUREMENT_TYPE, c.MEASUREMENT_TOPIC, c.HS_PUBLISHER_QOS
        )
        self._sub = self.hs_node.create_subscription(
            c.COMMAND_TYPE, c.COMMAND_TOPIC, self._on_command, c.HS_QOS
        )
        if self._ns_timeout_ns > 0:
            self._watchdog = self.create_timer(
                min(0.25, self._ns_timeout_ns / c.NS_PER_S / 4), self._check_ns_alive
            )
        self._set_state("inactive", "configured")
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start applying commands; stamps restart, so a new test may begin at step 1."""
        self._last_ns = 0
        self._last_wall_ns = 0
        self._commander_gid = None
        self._second_commander()  # learns the commander (its GID) if it is the only one
        runtime.pause_gc()
        self._active = True
        self._set_state("active", "activated")
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._safe_state()
        self._set_state("inactive", self._reason or "deactivated")
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._safe_state()
        self._teardown()
        self._set_state("unconfigured", "cleaned up")
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._safe_state()
        self._teardown()
        self._set_state("finalized", "shut down")
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._safe_state()
        self._teardown()
        self._set_state("unconfigured", "error processing")
        return SUCCESS

    # --- the real-time path -----------------------------------------------------------------
    def _on_command(self, msg: c.JointState, info: dict) -> None:
        """Answer one command with one measurement; refuse (and trip) anything unsafe."""
        if not self._active:
            return
        stamp = msg.header.stamp
        ns = stamp.sec * c.NS_PER_S + stamp.nanosec
        if msg.name != self._ids:
            return self._trip(f"actuator names {list(msg.name)} != {self._ids}")
        if len(msg.position) != self._m:
            return self._trip(f"{len(msg.position)} positions for {self._m} actuators")
        if ns <= self._last_ns:
            return self._trip(f"stale command: stamp {ns} ns not after {self._last_ns} ns")
        if self._max_age_ns:
            age = info["received_timestamp"] - info["source_timestamp"]
            if age > self._max_age_ns:
                return self._trip(f"stale command: delivered {age * 1e-9:.3f} s after sending")
        du = np.frombuffer(msg.position, dtype=np.float64)
        model = self.model
        try:
            reason = model.check_command(du, (ns - self._last_ns) * 1e-9)
            if reason is not None:
                return self._trip(f"refused command: {reason}")
            disp, force = model.respond(du)
        except Exception as exc:  # a model/driver fault (e.g. force limit) is a trip too
            return self._trip(f"actuator fault: {exc}")
        buf = self._buf
        buf.position[:] = disp
        buf.effort[:] = force
        buf.set_stamp(stamp)
        self._pub.publish(buf.msg)
        self._last_ns = ns
        self._last_wall_ns = time.monotonic_ns()
        self._applied += 1

    def _trip(self, reason: str) -> None:
        """Hold at once, leave ACTIVE and say why (logged and on /diagnostics); from any
        thread (the data path or a timer), any number of times: one deactivation."""
        self._refused += 1
        self._reason = reason
        self._safe_state()
        self.get_logger().error(f"trip: {reason}")
        self._lifecycle.deactivate_if_active()
        self.report(c.ERROR, f"tripped: {reason}")

    def _check_ns_alive(self) -> None:
        """NS lost: commands stopped mid-test. Hold and report once; the node stays up.

        Also refuses a second commander: more than one publisher on /hs/command while ACTIVE
        trips the PS, naming the publisher(s) that are not the one it first saw.
        """
        if not self._active or self._second_commander() or not self._last_wall_ns:
            return
        silent_ns = time.monotonic_ns() - self._last_wall_ns
        if silent_ns > self._ns_timeout_ns:
            self._last_wall_ns = 0
            self._active = False
            self._reason = f"no command for {silent_ns * 1e-9:.2f} s (NS lost)"
            self.model.hold()
            self.get_logger().warning(f"holding: {self._reason}")
            self.report(c.WARN, f"holding: {self._reason}")

    def _second_commander(self) -> bool:
        """Trip when /hs/command has more than one publisher (graph query, GIDs)."""
        infos = self.get_publishers_info_by_topic(c.COMMAND_TOPIC)
        gids = [bytes(i.endpoint_gid) for i in infos]
        if len(infos) <= 1:
            self._commander_gid = gids[0] if gids else None
            return False
        if not self._active:  # at activation: refuse later, in the ACTIVE check
            return False
        others = [i for i, g in zip(infos, gids, strict=True) if g != self._commander_gid]
        names = ", ".join(f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                          for i in (others or infos))
        self._trip(f"second commander on {c.COMMAND_TOPIC}: {names} "
                   f"({len(infos)} publishers); refusing to run with two commanders")
        return True

    # --- services and helpers ---------------------------------------------------------------
    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Virgin specimen; refused while ACTIVE (a reset must never move a loaded actuator)."""
        if self.model is None:
            response.success, response.message = False, "not configured"
        elif self._state_label == "active":
            response.success, response.message = False, "refused while active; deactivate first"
        else:
            # the current `seed` parameter: a supervisor seeds every test's noise this way
            seed = int(self.get_parameter("seed").value)
            self.model.reset(seed=seed)
            self._model_params = replace(self._model_params, seed=seed)
            self._reason = ""
            self._applied = 0
            response.success, response.message = True, "specimen reset"
            self.report(c.OK, "specimen reset")
        return response

    def _safe_state(self) -> None:
        self._active = False
        self._last_wall_ns = 0
        runtime.resume_gc()
        if self.model is not None:
            self.model.hold()

    def _teardown(self) -> None:
        for entity, destroy in (
            (self._sub, self.hs_node.destroy_subscription),
            (self._pub, self.hs_node.destroy_publisher),
            (self._watchdog, self.destroy_timer),
        ):
            if entity is not None:
                destroy(entity)
        self._sub = self._pub = self._watchdog = None
        self.model = self._model_params = None
        self._buf = None

    def _set_state(self, label: str, message: str) -> None:
        self._state_label = label
        self.report(c.OK if label in ("inactive", "active") else c.WARN, message)

    def report(self, level: int, message: str) -> None:
        """Publish one status on /diagnostics (state, counters, last stamp, last reason, and
        the model's ``seed`` and ``ideal``: a bag of the test then says how to rebuild it)."""
        values: dict[str, object] = {
            "state": self._state_label,
            "applied": self._applied,
            "refused": self._refused,
            "last_stamp_ns": self._last_ns,
            "reason": self._reason,
        }
        if self._model_params is not None:
            values.update(seed=self._model_params.seed, ideal=self._model_params.ideal)
        status = c.diagnostic_status(c.PS_STATUS_NAME, level, message, values,
                                     hardware_id=",".join(self._ids))
        self._diag_pub.publish(c.diagnostic_array([status], self.get_clock().now().to_msg()))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the PS node until SIGINT/SIGTERM (it holds on the way out); prints
    ``contract.ready_line('ps')`` when up. ``argv`` carries ``--ros-args`` only.
    """
    runtime.init_process(argv, "ps_node", __doc__.splitlines()[0])
    node = PSNode()
    return runtime.spin_until_shutdown(node, c.PS_NODE_NAME, node._safe_state)


if __name__ == "__main__":
    sys.exit(main())
