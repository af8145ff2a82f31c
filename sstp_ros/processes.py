"""Start ROS nodes as separate processes and always stop them.

There is no ros2 launch in the PyPI wheels, so this is our launcher: each node runs in its own
session/process group (so the whole tree can be signalled), readiness is the node's
``contract.ready_line`` on stdout, the PIDs go to a JSON PID file (``{"ns": 123, "ps": 124}``)
so an operator or a later run can clean up after a crash, and stopping escalates
SIGINT -> SIGTERM -> SIGKILL on the process group.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path


class NodeStartError(RuntimeError):
    """A node process exited or did not report ready in time; the message holds its log."""


@dataclass(frozen=True)
class NodeSpec:
    """What to run: ``argv`` (e.g. ``[python, -m, sstp_ros.cli, node, ps]``) and its env."""

    name: str
    argv: Sequence[str]
    env: Mapping[str, str] | None = None
    ready_timeout: float = 30.0
    #: Node name in the readiness line when it differs from ``name`` (the PID-file key).
    ready_name: str | None = None


@dataclass
class NodeProcess:
    """A started node: its Popen and the log file that holds its stdout and stderr."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    _log_file: object = field(repr=False, default=None)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def log(self) -> str:
        """Everything the process printed so far (stdout and stderr interleaved)."""
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def alive(self) -> bool:
        return self.popen.poll() is None


def start_node(spec: NodeSpec, log_dir: Path) -> NodeProcess:
    """Start one node in its own process group and wait for its readiness line.

    Raises NodeStartError (after stopping the process) if it exits or stays silent past
    ``spec.ready_timeout``.
    """
    proc = spawn_node(spec, log_dir)
    wait_ready(proc, spec)
    return proc


def spawn_node(spec: NodeSpec, log_dir: Path) -> NodeProcess:
    """Start one node in its own process group, without waiting for it.

    Output goes to a file rather than a pipe so that a chatty node can never block on a full
    pipe, and the log survives for diagnosis.
    """
    log_path = Path(log_dir) / f"{spec.name}.log"
    log_file = open(log_path, "wb")  # noqa: SIM115 - owned by NodeProcess, closed in stop
    env = dict(os.environ if spec.env is None else spec.env)
    env["PYTHONUNBUFFERED"] = "1"
    popen = subprocess.Popen(
        list(spec.argv),
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=log_file,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    return NodeProcess(spec.name, popen, log_path, log_file)


def wait_ready(proc: NodeProcess, spec: NodeSpec, started: float | None = None) -> None:
    """Wait for a spawned node's readiness line (``ready_timeout`` from `started`, a
    monotonic instant, default now); NodeStartError, the process stopped, if it exits first
    or stays silent."""
    from sstp_ros.contract import ready_line  # not at import: this module is ROS-free otherwise

    token = ready_line(spec.ready_name or spec.name)
    deadline = (time.monotonic() if started is None else started) + spec.ready_timeout
    while True:
        if token in proc.log():
            return
        if not proc.alive():
            stop_node(proc)
            raise NodeStartError(
                f"node {spec.name!r} exited with {proc.popen.returncode} before ready:\n"
                f"{proc.log()}")
        if time.monotonic() > deadline:
            stop_node(proc)
            raise NodeStartError(
                f"node {spec.name!r} not ready after {spec.ready_timeout} s:\n{proc.log()}")
        time.sleep(0.02)


def _signal_group(pid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, sig)


#: s a SIGKILLed node may take to die: a SCHED_FIFO node on a machine overloaded with other
#: real-time work was once still alive after 5 s, when its launcher had already exited
KILL_WAIT_S = 30.0


def stop_node(proc: NodeProcess, *, grace: float = 5.0) -> int | None:
    """Stop a node: SIGINT (clean shutdown), then SIGTERM, then SIGKILL, each to its group
    (each followed by SIGCONT, so a node stopped by SIGSTOP shuts down cleanly too).

    Each step waits up to ``grace`` seconds, SIGKILL up to ``KILL_WAIT_S`` at least. Returns
    the exit code (None only if even SIGKILL did not reap it, which would mean an
    uninterruptible process).
    """
    return stop_nodes([proc], grace=grace)[0]


def stop_nodes(procs: Sequence[NodeProcess], *, grace: float = 5.0) -> list[int | None]:
    """:func:`stop_node` for several nodes at once: each signal goes to every node still
    running before any is waited on, so their shutdowns (a bag to close, an interpreter to
    tear down: ~1 s each on a loaded machine) overlap instead of adding up."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        running = [p for p in procs if p.popen.poll() is None]
        if not running:
            break
        for proc in running:
            _signal_group(proc.pid, sig)
            _signal_group(proc.pid, signal.SIGCONT)
        deadline = time.monotonic() + (max(grace, KILL_WAIT_S) if sig == signal.SIGKILL
                                       else grace)
        for proc in running:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
    for proc in procs:
        # The leader may be gone while children in its group linger: make sure they die too.
        _signal_group(proc.pid, signal.SIGKILL)
        if proc._log_file is not None:
            proc._log_file.close()
            proc._log_file = None
    return [proc.popen.poll() for proc in procs]


def write_pid_file(path: Path, procs: Mapping[str, NodeProcess]) -> None:
    """Write ``{name: pid}`` atomically (a reader never sees a half-written file)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps({name: p.pid for name, p in procs.items()}))
    tmp.replace(path)


def pid_alive(pid: int) -> bool:
    """Whether a process with this PID exists (zombies included: reap before asking)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def running_nodes(
    specs: Sequence[NodeSpec],
    *,
    pid_file: Path | None = None,
    log_dir: Path | None = None,
    grace: float = 5.0,
    meanwhile: Callable[[], object] | None = None,
) -> Iterator[dict[str, NodeProcess]]:
    """Run nodes for the duration of a ``with`` block; they are stopped however it exits.
    ``meanwhile`` runs once all are spawned, before they are waited on: the launcher's own
    client starts (and discovers them) while they boot.

    Nodes start together (each boot is mostly its interpreter's imports: started one after
    the other they added up to seconds) and are then waited on, in order; the PID file is
    written once all are spawned (so a crash mid-start still leaves every PID on disk) and
    removed once all are stopped (together, :func:`stop_nodes`).
    """
    procs: dict[str, NodeProcess] = {}
    with contextlib.ExitStack() as stack:
        if log_dir is None:
            log_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="sstp-")))
        try:
            started = time.monotonic()
            for spec in specs:
                procs[spec.name] = spawn_node(spec, log_dir)
            if pid_file is not None:
                write_pid_file(pid_file, procs)
            if meanwhile is not None:
                meanwhile()
            for spec in specs:
                wait_ready(procs[spec.name], spec, started)
            yield procs
        finally:
            stop_nodes(list(procs.values()), grace=grace)
            if pid_file is not None:
                Path(pid_file).unlink(missing_ok=True)
