"""Helpers of the reliability suite: CLI subprocesses, PID files, a /diagnostics observer."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import yaml

from sstp_ros import contract as c
from sstp_ros.config import DEFAULT_EXPERIMENT

ROOT = Path(__file__).resolve().parents[2]
VP, TP = 0.44, 2.20
WAIT = 60.0  # s, upper bound of any single wait on a loaded 2-core machine


def experiment(tmp_path: Path, name: str = "experiment.yaml", **sections: dict) -> Path:
    """A copy of the paper's config with some keys of some sections replaced."""
    data = yaml.safe_load(DEFAULT_EXPERIMENT.read_text())
    for section, update in sections.items():
        data[section] = {**data[section], **update}
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def sstp(env: dict[str, str], *args: str, cwd: Path = ROOT) -> subprocess.Popen:
    """``sstp ARGS`` as a subprocess (stdout/stderr piped, text)."""
    return subprocess.Popen([sys.executable, "-m", "sstp_ros.cli", *args], env=env, cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)




def wait_pids(pid_file: Path, names: set[str], proc: subprocess.Popen,
              timeout: float = WAIT) -> dict[str, int]:
    """The PID file's content once it names all of ``names`` (the launcher is still up)."""
    deadline = time.monotonic() + timeout
    while True:
        if pid_file.exists():
            try:
                pids = json.loads(pid_file.read_text())
            except json.JSONDecodeError:  # replaced atomically, but be safe
                pids = {}
            if names <= set(pids):
                return pids
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline, f"{pid_file} never named {names}"
        time.sleep(0.02)


class Observer:
    """An rclpy node in the test process that collects /diagnostics statuses."""

    def __init__(self, context: object, name: str = "reliability_observer") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.statuses: list = []
        self.node.create_subscription(c.DiagnosticArray, c.DIAGNOSTICS_TOPIC,
                                      lambda m: self.statuses.extend(m.status),
                                      c.DIAGNOSTICS_QOS)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()

    def spin_until(self, done: Callable[[], object], what: str, timeout: float = WAIT):
        deadline = time.monotonic() + timeout
        while not (value := done()):
            assert time.monotonic() < deadline, f"timed out after {timeout} s waiting for {what}"
            self.executor.spin_once(timeout_sec=0.02)
        return value

    def values(self, name: str) -> list[dict]:
        return [{**c.diagnostic_values(s), "_message": s.message, "_level": c.diagnostic_level(s)}
                for s in self.statuses if s.name == name]
