"""A third-party PS written from docs/contract.md alone, as a lab's own node would be.

What a standard managed actuator node has, and nothing more: a lifecycle node ``ps`` with
the standard lifecycle services only (no ``reset_specimen``), a default-QoS (reliable,
volatile, keep-last depth 1) ``/hs/measurement`` publisher, a plain SingleThreadedExecutor,
and an ideal actuator on a linear spring, f = k d. Nothing of this project is imported.

``python test/standard_ps.py [--stiffness K] [--with-reset]``; ``--with-reset`` adds a
``~/reset_specimen`` (std_srvs/Trigger) that counts its calls in its reply, so a test can
check the launcher calls it when it is offered. Prints ``SSTP-READY ps`` once spinning.
"""

from __future__ import annotations

import argparse
import math
import sys

K = 4.0e5  # N/m, the emulated specimen's initial stiffness


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
    from sensor_msgs.msg import JointState

    parser = argparse.ArgumentParser(prog="standard_ps", description=__doc__.splitlines()[0])
    parser.add_argument("--stiffness", type=float, default=K)
    parser.add_argument("--with-reset", action="store_true")
    args = parser.parse_args(rclpy.utilities.remove_ros_args(sys.argv[1:] if argv is None
                                                             else argv))
    ok = TransitionCallbackReturn.SUCCESS

    class SpringPS(LifecycleNode):
        def __init__(self) -> None:
            super().__init__("ps")
            self.ids, self.active, self.last_ns, self.resets = ["act1"], False, 0, 0
            if args.with_reset:
                from std_srvs.srv import Trigger

                self.create_service(Trigger, "~/reset_specimen", self.on_reset)

        def on_configure(self, state):
            self.pub = self.create_publisher(JointState, "/hs/measurement", 1)
            self.sub = self.create_subscription(JointState, "/hs/command", self.on_command, 1)
            return ok

        def on_activate(self, state):
            self.active, self.last_ns = True, 0
            return ok

        def on_deactivate(self, state):
            self.active = False  # hold: an ideal actuator stays where it is
            return ok

        def on_reset(self, request, response):
            self.resets += 1
            response.success = not self.active
            response.message = f"resets={self.resets}"
            return response

        def on_command(self, msg) -> None:
            if not self.active:
                return
            ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            d = list(msg.position)
            if (list(msg.name) != self.ids or len(d) != 1 or not math.isfinite(d[0])
                    or ns <= self.last_ns):
                self.active = False  # refuse and hold
                self.trigger_deactivate()
                return
            self.last_ns = ns
            self.pub.publish(JointState(header=msg.header, name=self.ids, position=d,
                                        effort=[args.stiffness * d[0]]))

    rclpy.init()
    node = SpringPS()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print("SSTP-READY ps", flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
