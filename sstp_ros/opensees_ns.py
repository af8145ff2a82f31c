"""An OpenSees model as the NS: a lab's openseespy script run once per test, as a subprocess.

openseespy holds one domain per process, so every test (HS or CS) is a fresh process of the
same, unchanged script. What the script gets (docs/opensees.md, config/opensees/two_dof.py):
the test's ground acceleration in a text file (one value per line at t = k dt) and the
environment variables ``SSTP_SITE_PORT``, ``SSTP_SITE_HOST``, ``SSTP_GROUND_MOTION``,
``SSTP_DT``, ``SSTP_DURATION`` and ``SSTP_OUT`` (where it writes its responses). Its
genericClient element connects to the site on that port; the site's backend is the lab (HS)
or the specimen's numerical model (CS). This module never imports openseespy: the script
does, through :mod:`sstp_ros.opensees_lib`.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import sstp_ros
from sstp_ros.errors import InputError
from sstp_ros.processes import NodeProcess, stop_node

GROUND_MOTION_FILE = "ground_motion.txt"
LOG_FILE = "opensees.log"
OPENSEES_EXIT_LINE = "Process 0 Terminating"  # what openseespy prints last, success or not


class ScriptFailed(RuntimeError):
    """The script exited non-zero or overran its time; the message ends with its last line."""


def check_script(path: Path, source: str) -> Path:
    """The script path resolved, or InputError naming ``source`` (file and key)."""
    if path.suffix != ".py":
        raise InputError(f"{source}: {path} is not a Python (openseespy) script")
    if not path.is_file():
        raise InputError(f"{source}: {path} does not exist")
    return path.resolve()


@dataclass(frozen=True)
class OpenSeesScript:
    """One openseespy script; :meth:`start` runs it for one test against a site's port."""

    path: Path
    timeout: float = 600.0  # s: a test that takes longer is a hung script or site

    def start(self, ground_acceleration: np.ndarray, dt: float, duration: float, port: int,
              out_dir: Path, host: str = "127.0.0.1") -> NodeProcess:
        """Write the test's ground motion into ``out_dir`` and start the script (own group)."""
        out_dir.mkdir(parents=True, exist_ok=True)
        record = out_dir / GROUND_MOTION_FILE
        np.savetxt(record, np.asarray(ground_acceleration, float).ravel(), fmt="%.17g")
        root = str(Path(sstp_ros.__file__).resolve().parent.parent)  # the script imports us
        env = {**os.environ, "PYTHONUNBUFFERED": "1",
               "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH"))
                                             if p),
               "SSTP_SITE_PORT": str(port), "SSTP_SITE_HOST": host,
               "SSTP_GROUND_MOTION": str(record.resolve()), "SSTP_DT": repr(float(dt)),
               "SSTP_DURATION": repr(float(duration)), "SSTP_OUT": str(out_dir.resolve())}
        log_path = out_dir / LOG_FILE
        log = open(log_path, "wb")  # noqa: SIM115 - owned by NodeProcess, closed by stop_node
        popen = subprocess.Popen([sys.executable, str(self.path)], env=env, cwd=out_dir,
                                 stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                 start_new_session=True)
        return NodeProcess(self.path.name, popen, log_path, log)

    def finish(self, proc: NodeProcess, started: float) -> None:
        """Wait for the script to end (within ``timeout`` of ``started``); ScriptFailed if not
        clean. Always stops the process group (by its PID) before returning."""
        try:
            remaining = self.timeout - (time.monotonic() - started)
            try:
                code = proc.popen.wait(timeout=max(remaining, 0.0))
            except subprocess.TimeoutExpired:
                raise ScriptFailed(f"{self.path.name}: no end after {self.timeout:.0f} s"
                                   f"{_last_line(proc)}") from None
            if code != 0:
                raise ScriptFailed(f"{self.path.name} exited with {code}{_last_line(proc)}")
        finally:
            stop_node(proc, grace=2.0)


def _last_line(proc: NodeProcess) -> str:
    lines = [ln for ln in proc.log().splitlines()
             if ln.strip() and ln.strip() != OPENSEES_EXIT_LINE]
    return f": {lines[-1].strip()} (log {proc.log_path})" if lines else f" (log {proc.log_path})"
