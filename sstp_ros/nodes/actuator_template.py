"""Template of a real-actuator PS node: copy it, and replace :class:`LoopbackSpring`.

Two parts, as ros2_control splits them:

- :class:`ActuatorHardware`, the only code that talks to your controller: ``on_configure``
  (connect), ``write`` (send a set-point), ``read`` (measured displacement and force),
  ``hold`` (freeze), ``reset`` (home for a new specimen). Shipped with :class:`LoopbackSpring`,
  an ideal actuator on a linear spring, so the template runs as it is.
- :class:`ActuatorNode`, the lifecycle node ``ps`` that puts any such hardware on the HS
  contract (``docs/contract.md``, ``docs/real_actuator.md``): it refuses unsafe commands and
  trips to hold, holds on deactivate/cleanup/shutdown/error and when the NS goes silent, and
  serves ``/ps/reset_specimen``. Keep it as it is; the limits are ROS parameters.

Run: ``python -m sstp_ros.nodes.actuator_template --ros-args -p stiffness:=4e5``, then
``sstp hs-test --ps external ...`` (see ``docs/real_actuator.md``). Units: m, N, s.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_srvs.srv import Trigger

from sstp_ros import contract as c
from sstp_ros.nodes.lifecycle_guard import LifecycleGuard

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


class ActuatorHardware:
    """The device interface the node calls; every method runs in the node's executor thread.

    ``write`` + ``read`` are on the lock-step path (one pair per command): keep them fast
    and allocation-free, and do not log there. Raise from any of them to report a fault: the
    node then trips (or fails configure) with the exception's text as the reason.
    """

    def on_configure(self, actuator_ids: Sequence[str]) -> None:
        """Connect to the controller and check it is ready (called on configure)."""
        raise NotImplementedError

    def write(self, target: np.ndarray) -> None:
        """Send the target displacements [m]; return once the controller has applied them."""
        raise NotImplementedError

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured (displacement [m], force [N]) now: transducer and load cell."""
        raise NotImplementedError

    def hold(self) -> None:
        """Freeze the actuator where it is (the lab's safe state). Must not raise."""
        raise NotImplementedError

    def reset(self) -> None:
        """New specimen: bring the actuator to 0 (only ever called while not active)."""
        raise NotImplementedError


class LoopbackSpring(ActuatorHardware):
    """Stand-in device: an ideal actuator on a linear spring (force = stiffness * position).

    A real driver replaces this class: open the connection in ``on_configure``, send the
    set-point in ``write``, sample the transducer and load cell in ``read``, command the
    servo's hold in ``hold``.
    """

    def __init__(self, stiffness: float = 4e5) -> None:
        self.stiffness = stiffness
        self.position = np.zeros(0)

    def on_configure(self, actuator_ids: Sequence[str]) -> None:
        self.position = np.zeros(len(actuator_ids))

    def write(self, target: np.ndarray) -> None:
        self.position[:] = target

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.position, self.stiffness * self.position

    def hold(self) -> None:
        pass  # a spring held by an ideal actuator stays where it is

    def reset(self) -> None:
        self.position[:] = 0.0


class ActuatorNode(LifecycleNode):
    """Lifecycle node ``ps`` on the HS contract around an :class:`ActuatorHardware`.

    Parameters: ``actuator_ids`` (["act1"]), ``stroke`` [m] (0.25, |target| limit),
    ``velocity_limit`` [m/s] (2.0), ``force_limit`` [N] (1e5, measured), ``ns_timeout`` [s]
    (2.0), ``max_command_age`` [s] (1.0, source-to-receive delay; 0 disables).
    """

    def __init__(self, hardware: ActuatorHardware, **kwargs) -> None:
        super().__init__(c.PS_NODE_NAME, **kwargs)
        self.lifecycle = LifecycleGuard(self)  # one transition at a time; wrong ones refused
        self.hw = hardware
        for name, default in (("actuator_ids", ["act1"]), ("stroke", 0.25),
                              ("velocity_limit", 2.0), ("force_limit", 1e5),
                              ("ns_timeout", 2.0), ("max_command_age", 1.0)):
            self.declare_parameter(name, default)
        self.ids: list[str] = []
        self.state = "unconfigured"
        self.active = False
        self.reason = ""
        self.applied = self.refused = 0
        self.last_ns = 0  # stamp of the last applied command; 0 = none since activation
        self.last_target = np.zeros(0)
        self.last_arrival = 0.0  # monotonic s of the last applied command; 0 = no test
        self.pub = self.sub = None
        self.diag = self.create_publisher(c.DiagnosticArray, c.DIAGNOSTICS_TOPIC,
                                          c.DIAGNOSTICS_QOS)
        self.create_service(Trigger, c.RESET_SPECIMEN_SERVICE, self.on_reset)
        self.create_timer(0.1, self.check_ns_alive)

    # --- lifecycle: every way out of ACTIVE holds ---------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        p = self.get_parameter
        try:
            self.ids = list(p("actuator_ids").value)
            self.hw.on_configure(self.ids)
        except Exception as exc:  # the device is not there: stay unconfigured and say why
            self.report(c.ERROR, f"configure failed: {exc}")
            return FAILURE
        self.stroke, self.vmax, self.fmax, self.ns_timeout, self.max_age = (
            float(p(n).value) for n in ("stroke", "velocity_limit", "force_limit",
                                        "ns_timeout", "max_command_age"))
        self.pub = self.create_publisher(
            c.MEASUREMENT_TYPE, c.MEASUREMENT_TOPIC, c.HS_PUBLISHER_QOS
        )
        self.sub = self.create_subscription(c.COMMAND_TYPE, c.COMMAND_TOPIC, self.on_command,
                                            c.HS_QOS)
        return self.enter("inactive", SUCCESS)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.last_ns, self.last_arrival = 0, 0.0  # a new test starts at any stamp > 0
        self.last_target = np.array(self.hw.read()[0], dtype=np.float64)
        self.active = True
        return self.enter("active", SUCCESS)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self.hold_and_enter("inactive")

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self.hold_and_enter("unconfigured")

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self.hold_and_enter("finalized")

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self.hold_and_enter("unconfigured")

    def hold_and_enter(self, label: str) -> TransitionCallbackReturn:
        self.active = False
        self.last_arrival = 0.0
        self.hw.hold()
        return self.enter(label, SUCCESS)

    def enter(self, label: str, result: TransitionCallbackReturn) -> TransitionCallbackReturn:
        self.state = label
        self.report(c.OK if label in ("inactive", "active") else c.WARN, label)
        return result

    # --- the lock-step path: one command in, one measurement out ---------------------------
    def on_command(self, msg: c.JointState, info: dict) -> None:
        if not self.active:
            return  # inactive: ignored, never answered
        reason = self.refusal(msg, info)
        if reason is None:
            target = np.frombuffer(msg.position, dtype=np.float64)
            try:
                self.hw.write(target)
                position, force = self.hw.read()
            except Exception as exc:  # a driver fault is a trip too
                reason = f"actuator fault: {exc}"
            else:
                if np.any(np.abs(force) > self.fmax):
                    reason = f"force {np.abs(force).max():.6g} N over the limit {self.fmax} N"
        if reason is not None:
            return self.trip(reason)
        # The measurement carries the command's stamp, bit for bit.
        self.pub.publish(c.make_joint_state(self.ids, position, effort=force,
                                            stamp=msg.header.stamp))
        self.last_ns = c.stamp_to_ns(msg.header.stamp)
        self.last_target = target.copy()
        self.last_arrival = time.monotonic()
        self.applied += 1

    def refusal(self, msg: c.JointState, info: dict) -> str | None:
        """Why a command must not be applied (the contract's rules 1-5), or None."""
        if list(msg.name) != self.ids or len(msg.position) != len(self.ids):
            return f"command for {list(msg.name)} ({len(msg.position)} positions) != {self.ids}"
        target = np.frombuffer(msg.position, dtype=np.float64)
        if not np.all(np.isfinite(target)):
            return "NaN or infinite target"
        if np.any(np.abs(target) > self.stroke):
            return f"target {np.abs(target).max():.6g} m outside the stroke {self.stroke} m"
        ns = c.stamp_to_ns(msg.header.stamp)
        if ns <= self.last_ns:
            return f"stale command: stamp {ns} ns not after {self.last_ns} ns"
        age_s = (info["received_timestamp"] - info["source_timestamp"]) * 1e-9
        if self.max_age > 0 and age_s > self.max_age:
            return f"stale command: delivered {age_s:.3f} s after sending"
        speed = np.abs(target - self.last_target).max() / ((ns - self.last_ns) * 1e-9)
        if speed > self.vmax:
            return f"velocity {speed:.6g} m/s over the limit {self.vmax} m/s"
        return None

    def trip(self, reason: str) -> None:
        """Hold at once, then leave ACTIVE (deactivate, once, whichever thread trips first)
        and report the reason as ERROR."""
        self.active = False
        self.hw.hold()
        self.refused += 1
        self.reason = reason
        self.get_logger().error(f"trip: {reason}")
        self.lifecycle.deactivate_if_active()
        self.report(c.ERROR, f"tripped: {reason}")

    def check_ns_alive(self) -> None:
        """NS lost (no command for ns_timeout mid-test): hold, warn, stay ACTIVE but deaf."""
        if self.active and self.last_arrival and self.ns_timeout > 0:
            silent = time.monotonic() - self.last_arrival
            if silent > self.ns_timeout:
                self.active = False
                self.hw.hold()
                self.reason = f"no command for {silent:.2f} s (NS lost)"
                self.report(c.WARN, f"holding: {self.reason}")

    # --- services and status ---------------------------------------------------------------
    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """New specimen; refused while active (never move a loaded actuator) or unconfigured."""
        if self.state != "inactive":
            response.success, response.message = False, f"refused while {self.state}"
            return response
        self.hw.reset()
        self.reason, self.applied = "", 0
        response.success, response.message = True, "specimen reset"
        self.report(c.OK, "specimen reset")
        return response

    def report(self, level: int, message: str) -> None:
        """One ``ps: actuator`` status on /diagnostics (an ERROR makes the NS abort)."""
        values = {"state": self.state, "applied": self.applied, "refused": self.refused,
                  "last_stamp_ns": self.last_ns, "reason": self.reason}
        status = c.diagnostic_status(c.PS_STATUS_NAME, level, message, values,
                                     hardware_id=",".join(self.ids))
        self.diag.publish(c.diagnostic_array([status], self.get_clock().now().to_msg()))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node until SIGINT/SIGTERM (which hold the actuator); prints the ready line."""
    argv = list(sys.argv[1:] if argv is None else argv)
    rclpy.init(args=argv)
    # Your device here: construct your ActuatorHardware; its settings can be node parameters.
    node = ActuatorNode(LoopbackSpring())
    node.hw.stiffness = float(node.declare_parameter("stiffness", 4e5).value)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print(c.ready_line(c.PS_NODE_NAME), flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.hw.hold()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
