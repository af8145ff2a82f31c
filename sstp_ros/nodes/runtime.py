"""How an HS node process runs: real-time settings, rclpy, a data-path thread, clean exit.

The NS and the PS each have a main node (services, timers, lifecycle) and a small data-path
node carrying the /hs/* streams on an executor thread of its own, so a service call or a
diagnostics timer never delays a step. Both processes start and stop the same way.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from sstp_ros import contract as c
from sstp_ros.nodes import realtime


def init_process(argv: Sequence[str] | None, prog: str, description: str) -> list[str]:
    """Apply SSTP_RT_* (before rclpy.init, so every thread inherits it), init rclpy and
    accept nothing on the command line but ``--ros-args``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    realtime.apply_from_env()
    rclpy.init(args=argv)
    argparse.ArgumentParser(prog=prog, description=description).parse_args(
        rclpy.utilities.remove_ros_args(argv)
    )
    return argv


def make_hs_executor():
    """Executor of the data path: EventsExecutor (C++ event queue, no wait-set rebuild per
    message) when SSTP_HS_EXECUTOR=events, else SingleThreadedExecutor. (In these wheels the
    EventsExecutor never answers services, lifecycle or plain, so never for a main node.)"""
    if os.environ.get("SSTP_HS_EXECUTOR", "single") == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except ImportError:
            pass
    return SingleThreadedExecutor()


def _spin_quietly(executor) -> None:
    """Spin until shutdown (the context going away ends it without a traceback)."""
    with contextlib.suppress(ExternalShutdownException, RuntimeError):
        executor.spin()


def spin_until_shutdown(node, ready_name: str, on_exit: Callable[[], None]) -> int:
    """Spin `node` and its `hs_node` until SIGINT/SIGTERM; `on_exit` runs first on the way out
    (the NS ends its test, the PS holds). Prints ``contract.ready_line(ready_name)`` once up."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    hs_executor = make_hs_executor()
    hs_executor.add_node(node.hs_node)
    threading.Thread(target=_spin_quietly, args=(hs_executor,), name=f"{ready_name}-hs",
                     daemon=True).start()
    print(c.ready_line(ready_name), flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        on_exit()
        executor.shutdown()
        hs_executor.shutdown()
        node.hs_node.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
