"""Make rclpy usable from the PyPI ROS 2 wheels and isolate test runs.

The wheels install the ament resource index into the venv, but ament_index (message
definitions, type descriptions, the rmw lookup) only searches ``AMENT_PREFIX_PATH``. Importing
this module sets it when unset; do so before ``rclpy.init`` (``sstp_ros.contract`` does).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping

#: ROS_DOMAIN_IDs that are safe on Linux with Fast DDS's default port mapping (0 is the
#: shared default domain, so tests never use it).
TEST_DOMAIN_MIN = 1
TEST_DOMAIN_MAX = 101


def ensure_ament_prefix() -> str:
    """Set AMENT_PREFIX_PATH to this interpreter's prefix when unset; return the value."""
    return os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


def domain_id_for(pid: int | None = None) -> int:
    """A ROS_DOMAIN_ID in 1..101 derived from a PID, so concurrent test sessions differ."""
    pid = os.getpid() if pid is None else pid
    return TEST_DOMAIN_MIN + pid % (TEST_DOMAIN_MAX - TEST_DOMAIN_MIN + 1)


def isolated_env(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a node process that only talks to peers on this host and domain."""
    env = dict(os.environ if base is None else base)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    return env


def apply_isolated_env(domain_id: int) -> dict[str, str]:
    """Isolate *this* process; rcl reads these variables at ``rclpy.init``, so call it first."""
    env = isolated_env(domain_id)
    for key in ("AMENT_PREFIX_PATH", "ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        os.environ[key] = env[key]
    os.environ.pop("ROS_STATIC_PEERS", None)
    return env


ensure_ament_prefix()
