"""The live view (``sstp live``, foxglove-sdk) seen by a headless Foxglove WebSocket viewer.

The viewer (``sstp_ros.live_viewer``) speaks the protocol as the Foxglove app does. Node
processes run on the test session's own ROS_DOMAIN_ID and are stopped by PID.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml

from sstp_ros import contract as c
from sstp_ros import msg_definitions
from sstp_ros.config import DEFAULT_EXPERIMENT
from sstp_ros.live_viewer import HeadlessViewer
from sstp_ros.processes import pid_alive

HS_TOPICS = (c.COMMAND_TOPIC, c.MEASUREMENT_TOPIC)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def short_experiment(tmp_path: Path, duration: float) -> Path:
    data = yaml.safe_load(DEFAULT_EXPERIMENT.read_text())
    data["simulation"] = {**data["simulation"], "duration": duration}
    path = tmp_path / "experiment.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def stamps(payloads: list[tuple[int, bytes]]) -> list[int]:
    """header.stamp (ns) of each JointState payload, decoded as ROS does."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    return [c.stamp_to_ns(deserialize_message(p, JointState).header.stamp) for _t, p in payloads]


@pytest.mark.ros(limit=150)
def test_viewer_gets_every_step_of_a_real_time_hs_test(ros_env_vars, tmp_path):
    port = free_port()
    config = short_experiment(tmp_path, 5.0)
    pid_file = tmp_path / "pids.json"
    viewer = HeadlessViewer(f"ws://127.0.0.1:{port}", HS_TOPICS).start()
    argv = [sys.executable, "-m", "sstp_ros.cli", "hs-test", "--json", "--config", str(config),
            "--vp", "0.44", "--tp", "2.2", "--time-scale", "1", "--watchdog-timeout", "2.0",
            "--live", str(port), "--pid-file", str(pid_file)]
    pids: dict[str, int] = {}

    def watch_pids(proc: subprocess.Popen) -> None:
        while proc.poll() is None:
            if pid_file.exists():
                pids.update(json.loads(pid_file.read_text()))
            threading.Event().wait(0.05)

    proc = subprocess.Popen(argv, env=ros_env_vars, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    watcher = threading.Thread(target=watch_pids, args=(proc,), daemon=True)
    watcher.start()
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        viewer.stop()
    watcher.join()
    assert proc.returncode == 0, err
    result = json.loads(out.splitlines()[-1])
    assert result["ok"] and result["live"] == f"ws://127.0.0.1:{port}"
    assert "live" in pids and not [p for p in pids.values() if pid_alive(p)], pids
    assert viewer.error is None, viewer.error

    steps, dt_ns = result["steps"], round(0.001 * c.NS_PER_S)
    for topic in HS_TOPICS:
        channel = viewer.channels[topic]
        assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg"
        assert channel["schemaName"] == "sensor_msgs/msg/JointState"
        assert channel["schema"] == msg_definitions.full_definition("sensor_msgs/msg/JointState")
        got = stamps(viewer.messages[topic])
        assert got == sorted(set(got)), f"{topic}: out of order or repeated"
        assert all(s % dt_ns == 0 for s in got)
        print(f"{topic}: {len(got)} of {steps} steps ({100 * len(got) / steps:.2f} %)")
        assert len(got) >= 0.99 * steps, topic
