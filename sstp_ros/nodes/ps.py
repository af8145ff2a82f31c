"""PS node: the one managed (lifecycle) node ``ps`` that puts any actuator device on the HS
contract.

The device is a small hardware interface (``sstp_ros.hardware``: apply a set-point, read the
transducers, hold, optionally reset), chosen by the ``hardware`` parameter: the emulator, the
loopback spring, or a lab's own driver (``"module:callable"``, docs/real_actuator.md). This
node owns the whole contract (``sstp_ros.ros.contract``, ``docs/contract.md``), once for all:

- only ACTIVE applies commands; every applied command is answered by exactly one measurement
  with the command's stamp;
- a refused command (NaN/inf, out of stroke or velocity, wrong names or length, stale, or a
  device fault) is neither applied nor answered: the node holds at once, deactivates
  (ACTIVE -> INACTIVE) and reports the reason on /diagnostics;
- deactivate, cleanup, shutdown and error all hold the device (the lab's safe state);
- NS lost (no command for ``ns_timeout`` mid-test): hold and report.

Two ways to drive the device. Lock-step (``time_scale`` 0): one ``apply`` per command, then
``read`` answers it (pseudo-dynamic; bit for bit the offline HS). Real time (``time_scale`` >
0): a servo thread ticks at the experiment's ``servo.rate_hz`` (pinned/FIFO as the process)
and runs :class:`sstp_ros.physics.servo.ServoLoop`: the servo clock turns the NS targets into
one set-point per tick (predictor-corrector, slow-down, hold; its hard timeout is the NS-lost
rule), checks every set-point and answers each step when its time is reached. Its events go
to ``/ps/servo``; its counters to /diagnostics.

Parameters: ``config`` (experiment YAML, "" = the default: actuator ids, limits, dt, servo),
``hardware`` ("emulator"), ``ideal`` and ``seed`` (emulator), ``stiffness`` (loopback
[N/m]), ``time_scale``, ``ns_timeout`` [s], ``max_command_age`` [s] (DDS source-to-receive
age; needs synced clocks across hosts), ``diagnostics_period`` [s]. 0 disables the last three.
``hs_readers``: the /hs/measurement readers to wait for before a test's first answer
(``contract.hs_readers``).
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_srvs.srv import Trigger

from sstp_ros.core import errors
from sstp_ros.hardware import HardwareFactory, HardwareParams, load_hardware_factory
from sstp_ros.physics.actuator import ActuatorLimits
from sstp_ros.physics.servo import ServoClock, ServoLoop, ServoState, servo_settings
from sstp_ros.ros import contract as c
from sstp_ros.ros import runtime
from sstp_ros.ros.lifecycle_guard import LifecycleGuard
from sstp_ros.system import realtime

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"  # rmw_dds_common's name of a node not yet announced


class PSNode(LifecycleNode):
    """The ``ps`` lifecycle node; ``hardware_factory`` overrides the ``hardware`` parameter."""

    def __init__(self, *, hardware_factory: HardwareFactory | None = None, **kwargs) -> None:
        super().__init__(c.PS_NODE_NAME, **kwargs)
        self._lifecycle = LifecycleGuard(self)  # one transition at a time; wrong ones refused
        self._factory_override = hardware_factory
        for name, default in (("config", ""), ("hardware", "emulator"), ("ideal", False),
                              ("seed", 0), ("stiffness", 4e5), ("time_scale", 0.0),
                              ("ns_timeout", 2.0), ("max_command_age", 1.0),
                              ("diagnostics_period", 1.0), ("hs_readers", 1)):
            self.declare_parameter(name, default)

        self.hw = None
        self._params: HardwareParams | None = None  # what the device was built/reset with
        self._limits: ActuatorLimits | None = None
        self._servo = None  # ServoSettings in real time, None in lock-step
        self._loop: ServoLoop | None = None
        self._servo_thread: threading.Thread | None = None
        self._servo_counters: dict[str, float] = {}
        self._hw_lock = threading.Lock()  # a hold never interleaves with a tick's apply
        self._active = False
        self._state_label = "unconfigured"
        self._ids: list[str] = []
        self._m = 0
        self._last_ns = 0  # stamp of the last applied command in this activation
        self._last_target = np.zeros(0)
        self._last_wall_ns = 0  # monotonic time it arrived; 0 = no test running
        self._applied = 0
        self._refused = 0
        self._reason = ""
        self._ns_timeout_ns = 0
        self._max_age_ns = 0
        self._buf: c.JointStateBuffer | None = None
        self._sub = self._pub = self._watchdog = self._reset_srv = None
        # the HS data path (command in, measurement out) lives on its own small node, served
        # by its own thread (runtime.DataPath): a command wakes a wait set of one
        # subscription, not this node's lifecycle/parameter services and timers
        self.hs_node = rclpy.create_node(f"{c.PS_NODE_NAME}_hs", context=self.context,
                                         start_parameter_services=False)
        self._commander_gid: bytes | None = None  # the sole /hs/command publisher seen
        if hardware_factory is None and self.get_parameter("hardware").value == "emulator":
            config = str(self.get_parameter("config").value) or None
            runtime.warm_up(lambda: _emulator_warm_up(config), "emulator", self.get_logger())

        self._diag_pub = self.create_publisher(
            c.DiagnosticArray, c.DIAGNOSTICS_TOPIC, c.DIAGNOSTICS_QOS
        )
        self._servo_pub = self.create_publisher(
            c.DiagnosticArray, c.PS_SERVO_TOPIC, c.DIAGNOSTICS_QOS
        )
        # reports and servo events leave on their own thread: a /diagnostics reader that died
        # holding its shared-memory port kept the main thread's write (and, under the GIL,
        # the whole process) waiting for seconds, and the NS-lost check ran 3 s late
        self._status = runtime.BackgroundPublisher("ps-status", self.get_logger())
        period = float(self.get_parameter("diagnostics_period").value)
        if period > 0:
            self.create_timer(period, self._periodic_report)

    def _periodic_report(self) -> None:
        """The current state, so a monitor that missed the one-off report of a hold sees it."""
        if self._reason and not self._active:
            self.report(c.WARN, f"holding: {self._reason}", periodic=True)
        else:
            self.report(c.OK, "status", periodic=True)

    # --- lifecycle --------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Build the device; a bad config or a missing device fails the transition."""
        from sstp_ros.core.config import load_experiment

        p = self.get_parameter
        try:
            cfg = load_experiment(str(p("config").value) or None)
            time_scale = float(p("time_scale").value)
            ns_timeout = float(p("ns_timeout").value)
            servo = servo_settings(cfg, time_scale, ns_timeout) if time_scale > 0 else None
            params = HardwareParams(
                experiment=cfg, ideal=bool(p("ideal").value), seed=int(p("seed").value),
                tick=servo.wall_period if servo else cfg.simulation.dt,
                stiffness=float(p("stiffness").value))
            factory = self._factory_override or load_hardware_factory(str(p("hardware").value))
            hw = factory(params)
        except Exception as exc:  # any config/device error: stay UNCONFIGURED and say why
            self._set_state("unconfigured", f"configure failed: {exc}")
            self.get_logger().error(f"configure failed: {exc}")
            self.report(c.ERROR, f"configure failed: {exc}")
            return FAILURE
        act = cfg.actuator
        # a device may know its own limits (a real actuator's stroke); else the config's
        self._limits = getattr(hw, "limits", None) or ActuatorLimits(act.stroke, act.velocity,
                                                                       act.force)
        self.hw, self._params, self._servo = hw, params, servo
        self._device = hw.describe() if hasattr(hw, "describe") else {}
        self._ids = [e.name for e in cfg.specimen]
        self._m = len(self._ids)
        self._ns_timeout_ns = round(ns_timeout * c.NS_PER_S)
        self._max_age_ns = round(float(p("max_command_age").value) * c.NS_PER_S)
        self._readers = int(p("hs_readers").value)
        self._buf = c.JointStateBuffer(self._ids, effort=True)
        self._pub = self.hs_node.create_publisher(
            c.MEASUREMENT_TYPE, c.MEASUREMENT_TOPIC, c.HS_PUBLISHER_QOS
        )
        self._sub = self.hs_node.create_subscription(
            c.COMMAND_TYPE, c.COMMAND_TOPIC, self._on_command, c.HS_QOS
        )
        if self._ns_timeout_ns > 0:  # lock-step NS-lost, and the second-commander check
            self._watchdog = self.create_timer(
                min(0.25, self._ns_timeout_ns / c.NS_PER_S / 4), self._check_ns_alive
            )
        if callable(getattr(hw, "reset", None)):  # offered only when the device can reset
            self._reset_srv = self.create_service(Trigger, c.RESET_SPECIMEN_SERVICE,
                                                  self._on_reset)
        self._set_state("inactive", "configured")
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start applying commands; stamps restart, so a new test may begin at step 1."""
        self._last_ns = 0
        self._last_wall_ns = 0
        self._last_target = np.array(self.hw.read()[0], dtype=float).reshape(self._m)
        self._commander_gid = None
        self._second_commander()  # learns the commander (its GID) if it is the only one
        runtime.pause_gc()
        if self._servo is not None:
            self._start_servo()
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

    # --- the command path (data-path thread) -------------------------------------------------
    def _on_command(self, msg: c.JointState, info: dict) -> None:
        """Check one command; lock-step: apply and answer it; real time: hand it to the servo
        clock. Anything unsafe is refused and trips."""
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
        reason = self._limits.check_command(du, self._last_target, (ns - self._last_ns) * 1e-9)
        if reason is not None:
            return self._trip(f"refused command: {reason}")
        if not self._last_ns:  # a test's first command: its answer must reach every reader
            runtime.wait_for_readers(self._pub, self._readers, self.get_logger(),
                                     c.MEASUREMENT_TOPIC)
        answer = None
        if self._loop is not None:
            if not self._loop.clock.push(du, stamp):
                return  # the servo timed out (NS lost): holding, commands ignored
        else:
            try:
                self.hw.apply(du)
                answer = self.hw.read()
            except Exception as exc:  # a device fault (e.g. force limit) is a trip too
                return self._trip(f"actuator fault: {exc}")
            reason = self._limits.check_force(answer[1])
            if reason is not None:
                return self._trip(f"actuator fault: {reason}")
        # counted once applied, before the answer, whose write may wait on a reader (a dead
        # one: up to 1 s per write): a hold reported meanwhile counts it as applied
        self._last_ns = ns
        self._last_target = du
        self._last_wall_ns = time.monotonic_ns()
        self._applied += 1
        if answer is not None:
            self._answer(stamp, *answer)

    def _answer(self, stamp, disp: np.ndarray, force: np.ndarray) -> None:
        buf = self._buf
        buf.position[:] = disp
        buf.effort[:] = force
        buf.set_stamp(stamp)
        self._pub.publish(buf.msg)

    # --- the servo thread (real time) --------------------------------------------------------
    def _start_servo(self) -> None:
        clock = ServoClock(self._servo, self._last_target)
        self._loop = ServoLoop(clock, self.hw, self._limits)
        self._servo_counters = clock.counters()
        self._servo_thread = threading.Thread(target=self._servo_run, args=(self._loop,),
                                              name="ps-servo", daemon=True)
        self._servo_thread.start()

    def _servo_run(self, loop: ServoLoop) -> None:
        """The servo thread: any error in it trips (holds) rather than leave a silent PS."""
        realtime.raise_this_thread()  # as the data path, above the main node's executor
        try:
            self._servo_ticks(loop)
        except Exception as exc:
            self._trip(f"servo fault: {exc!r}")
            raise

    def _servo_ticks(self, loop: ServoLoop) -> None:
        """Tick at the servo rate on absolute deadlines (no drift). A tick that starts more
        than a period late is counted (``servo_overruns``) and the schedule re-anchored: the
        emulated plant advances by the nominal period per tick, whatever the wall clock did."""
        clock = loop.clock
        period_ns = round(self._servo.wall_period * c.NS_PER_S)
        next_ns = time.monotonic_ns()
        overruns, event = 0, "hold"  # at rest until the first target
        while self._loop is loop:
            next_ns += period_ns
            now = time.monotonic_ns()
            while now < next_ns:  # until the tick: a late target is answered as it arrives
                if (clock.wait_for_target((next_ns - now) * 1e-9)
                        and not self._answer_late(loop)):
                    return
                now = time.monotonic_ns()
            if now > next_ns + period_ns:
                overruns += 1
                next_ns = now
            with self._hw_lock:
                if self._loop is not loop:
                    return
                try:
                    answers = loop.tick()
                except Exception as exc:  # a device fault or the force limit: trip
                    fault = f"actuator fault: {exc}"
                else:
                    fault = ""
            if fault:
                self._trip(fault)
                return
            for stamp, disp, force in answers:
                self._answer(stamp, disp, force)
            if answers:  # up to the last answer: the idle tail after a test is not counted
                self._servo_counters = {**clock.counters(), "servo_overruns": overruns}
            if clock.timed_out and clock.state == ServoState.HOLD:
                self._servo_event("lost", clock)
                self._ns_lost(f"no command for {self._servo.timeout:g} s (NS lost): "
                              "the servo decelerated and holds")
                return
            now_event = {ServoState.SLOWDOWN: "slowdown", ServoState.HOLD: "hold"}.get(
                clock.state, "run")
            if now_event != event:
                event = now_event
                self._servo_event(event, clock)

    def _answer_late(self, loop: ServoLoop) -> bool:
        """Between ticks: answer the targets that came after their step's time was reached
        (False: the test is no longer this loop's)."""
        with self._hw_lock:
            if self._loop is not loop:
                return False
            answers = loop.take()
        for stamp, disp, force in answers:
            self._answer(stamp, disp, force)
        return True

    def _servo_event(self, event: str, clock: ServoClock) -> None:
        values = {"event": event, "servo_time_s": clock.time, **clock.counters()}
        status = c.diagnostic_status(c.PS_SERVO_STATUS_NAME, c.OK, event, values,
                                     hardware_id=",".join(self._ids))
        self._status.publish(self._servo_pub,
                             c.diagnostic_array([status], self.get_clock().now().to_msg()))

    # --- trips, NS lost, second commander ---------------------------------------------------
    def _trip(self, reason: str) -> None:
        """Hold at once, leave ACTIVE and say why (logged and on /diagnostics); from any
        thread (the data path, the servo or a timer), any number of times: one deactivation."""
        self._refused += 1
        self._reason = reason
        self._safe_state()
        self.get_logger().error(f"trip: {reason}")
        self._lifecycle.deactivate_if_active()
        self.report(c.ERROR, f"tripped: {reason}")

    def _ns_lost(self, reason: str) -> None:
        """Hold and report once; the node stays ACTIVE but ignores commands."""
        self._last_wall_ns = 0
        self._active = False
        self._reason = reason
        self._hold()
        self.get_logger().warning(f"holding: {reason}")
        self.report(c.WARN, f"holding: {reason}")

    def _check_ns_alive(self) -> None:
        """Lock-step NS lost (the servo clock has its own hard timeout); and a second
        commander: more than one publisher on /hs/command while ACTIVE trips the PS."""
        if not self._active or self._second_commander() or not self._last_wall_ns:
            return
        silent_ns = time.monotonic_ns() - self._last_wall_ns
        if self._servo is None and silent_ns > self._ns_timeout_ns:
            self._ns_lost(f"no command for {silent_ns * 1e-9:.2f} s (NS lost)")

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
        names = ", ".join(_publisher_name(i) for i in (others or infos))
        self._trip(f"second commander on {c.COMMAND_TOPIC}: {names} "
                   f"({len(infos)} publishers); refusing to run with two commanders")
        return True

    # --- services and helpers ---------------------------------------------------------------
    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """New specimen; refused while ACTIVE (a reset must never move a loaded actuator)."""
        if self.hw is None:
            response.success, response.message = False, "not configured"
        elif self._state_label == "active":
            response.success, response.message = False, "refused while active; deactivate first"
        else:
            # the current `seed` parameter: a supervisor seeds every test's noise this way
            seed = int(self.get_parameter("seed").value)
            self.hw.reset(seed)
            self._params = replace(self._params, seed=seed)
            self._reason = ""
            self._applied = 0
            response.success, response.message = True, "specimen reset"
            self.report(c.OK, "specimen reset")
        return response

    def _hold(self) -> None:
        """Stop the servo thread's ticks (after the one in progress) and hold the device."""
        with self._hw_lock:
            self._loop = None
            if self.hw is not None:
                self.hw.hold()

    def _safe_state(self) -> None:
        self._active = False
        self._last_wall_ns = 0
        self._hold()
        runtime.resume_gc()

    def _teardown(self) -> None:
        for entity, destroy in (
            (self._sub, self.hs_node.destroy_subscription),
            (self._pub, self.hs_node.destroy_publisher),
            (self._watchdog, self.destroy_timer),
            (self._reset_srv, self.destroy_service),
        ):
            if entity is not None:
                destroy(entity)
        self._sub = self._pub = self._watchdog = self._reset_srv = None
        self.hw = self._params = self._servo = None
        self._buf = None

    def _set_state(self, label: str, message: str) -> None:
        self._state_label = label
        self.report(c.OK if label in ("inactive", "active") else c.WARN, message)

    def report(self, level: int, message: str, *, periodic: bool = False) -> None:
        """Publish one status on /diagnostics (``runtime.BackgroundPublisher``; a ``periodic``
        one may give way to the next): state, counters, last stamp, last reason, the
        emulator's ``seed`` and ``ideal`` and what the device describes of itself (its plant,
        a servo-hydraulic plant's seed and draw: a bag of the test says how to rebuild it) and,
        in real time, the servo counters (up to the last answered step)."""
        values: dict[str, object] = {
            "state": self._state_label,
            "applied": self._applied,
            "refused": self._refused,
            "last_stamp_ns": self._last_ns,
            "reason": self._reason,
        }
        if self._params is not None:
            values.update(seed=self._params.seed, ideal=self._params.ideal,
                          hardware=str(self.get_parameter("hardware").value), **self._device)
        if self._servo is not None:
            values.update(self._servo_counters)
        status = c.diagnostic_status(c.PS_STATUS_NAME, level, message, values,
                                     hardware_id=",".join(self._ids))
        self._status.publish(self._diag_pub,
                             c.diagnostic_array([status], self.get_clock().now().to_msg()),
                             periodic=periodic)

    def destroy_node(self) -> None:
        self._status.close()  # what is queued (the shut-down report) goes out first
        super().destroy_node()


def _publisher_name(info) -> str:
    """A publisher's node (``/namespace/name``), or its GID while the ROS graph does not know
    the node yet: DDS discovers an endpoint before the node's own announcement names it
    (rmw says ``_NODE_NAME_UNKNOWN_`` meanwhile), and a trip never waits for the name."""
    if info.node_name == UNKNOWN_NODE_NAME:
        return f"GID {bytes(info.endpoint_gid).hex()}"
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


def _emulator_warm_up(config: str | None) -> None:
    """What configure builds for the emulator, once, thrown away (its numba kernels load)."""
    from sstp_ros.core.config import load_experiment
    from sstp_ros.physics.emulator import EmulatedPS

    EmulatedPS.from_config(load_experiment(config))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the PS node until SIGINT/SIGTERM (it holds on the way out); prints
    ``contract.ready_line('ps')`` when up. ``argv`` carries ``--ros-args`` only.
    """
    runtime.init_process(argv, "ps_node", __doc__.splitlines()[0])
    node = PSNode()
    return runtime.spin_until_shutdown(node, c.PS_NODE_NAME, node._safe_state)


if __name__ == "__main__":
    sys.exit(errors.run_main(main, sys.argv[1:], "sstp node", node=True))
