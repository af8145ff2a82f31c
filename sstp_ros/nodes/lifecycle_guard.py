"""Lifecycle services that answer an impossible transition with "no" instead of dying.

rclpy's LifecycleNode (these wheels) raises RCLError from its ``change_state`` service
callback when the requested transition does not exist in the current state (say, activate
while unconfigured); the executor re-raises it and the node process exits. One wrong
request from any client on the domain must never take an actuator node down, so the
callback is wrapped: the state machine refuses before any transition callback runs, so
nothing has changed when the error comes, and the client gets ``success = False``.
"""

from __future__ import annotations

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode


def refuse_invalid_transitions(node: LifecycleNode) -> None:
    """Wrap `node`'s ~/change_state callback (call once, after LifecycleNode.__init__)."""
    service = node._service_change_state  # rclpy keeps the Service here; no public handle
    inner = service.callback

    def guarded(request, response):
        try:
            return inner(request, response)
        except _rclpy.RCLError as exc:
            t = request.transition
            node.get_logger().warning(
                f"refused transition id={t.id} label={t.label!r} in state "
                f"{node._state_machine.current_state[1]!r}: {exc}")
            response.success = False
            return response

    service.callback = guarded
