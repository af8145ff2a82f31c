"""Launcher of one HS test over DDS (``sstp hs-test``, ``sstp bench loop``).

What a launch file would do: validate everything first (nothing starts on bad input), start
the NS node and the PS emulator as separate processes (``sstp_ros.processes``) on their own
ROS_DOMAIN_ID, drive the PS lifecycle (configure, reset if the PS offers it, activate), start
the NS, wait for its result file (and, recording, for the recorder to hold the last step),
deactivate the PS, and always stop what it started. The NS's result (responses,
steps, timing figures, abort reason) comes back through its ``result_file``.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import yaml

from sstp_ros import contract as c
from sstp_ros import ros_env
from sstp_ros.config import ExperimentConfig, uses_opensees
from sstp_ros.processes import NodeProcess, NodeSpec, participant_started, running_nodes
from sstp_ros.startup import StartupPhases

CALL_TIMEOUT = 15.0  # s, any single service call (discovery on a loaded 2-core machine)
DRAIN_S = 0.3  # s: what a failed test gives the recorder to take the last samples
PS_REAP_S = 0.5  # s: how long a PS the NS lost may take to be reaped, if it was killed
BAG_WAIT_S = 10.0  # s: longest wait for a syncing recorder to report a test's last step
#: s: once the PS is dead, how long the recorder's report may stand still before the launcher
#: stops waiting for the last step: what the dead PS had not delivered cannot come any more,
#: a gap the live NS still repairs takes a writer heartbeat (0.1 s,
#: config/fastdds_profile.xml), and a recorder still taking a backlog reports every 0.02 s
RECORDER_STALL_S = 1.0
#: s: how long an optional PS service (``reset_specimen``) may take to show up once the PS's
#: lifecycle services answer (they are discovered together; this only bounds the wait)
OPTIONAL_SERVICE_S = 2.0
#: What became of the specimen before a test (results record it): the contract makes
#: ``reset_specimen`` optional, so a standard managed node is tested as mounted.
SPECIMEN_RESET = "reset"
SPECIMEN_AS_MOUNTED = "as mounted (the PS offers no reset_specimen)"
ROOT = Path(__file__).resolve().parents[1]


class HSTestError(RuntimeError):
    """The test could not run or did not complete; the message is the reason."""


@dataclass(frozen=True)
class HSTestOptions:
    vp: float | None
    tp: float | None
    time_scale: float = 0.0
    ideal: bool = False
    ps: str = "emulator"  # or "external": a PS node (real or emulated) already runs
    pid_file: Path | None = None
    seed: int = 0
    watchdog_timeout: float = 0.1
    test_id: str = ""
    record: Path | None = None  # bag directory: every topic of the test, via the recorder node
    live: int | None = None  # port of a live view (``sstp live``) started with the test
    ps_servo: bool = False  # an external PS with its own servo clock paces a real-time test
    hardware: str = "emulator"  # the started PS's device (``emulator``, ``loopback``, a driver)
    lock_step_rate: bool = False  # a rate-dependent specimen in lock-step, on simulated time

    @property
    def hs_readers(self) -> int:
        """The readers each HS writer waits for before a test's first sample
        (``contract.hs_readers``): its loop partner, a recorder, a live view."""
        return c.hs_readers(self.record is not None, self.live is not None)


def check_options(cfg: ExperimentConfig, opts: HSTestOptions) -> None:
    """Refuse bad input before anything is started (messages name the key)."""
    c.check_test_inputs(cfg, opts.vp, opts.tp)
    check_lab_options(cfg, opts)


def check_lab_options(cfg: ExperimentConfig, opts: HSTestOptions) -> None:
    """The lab side's options (time scale, PS, record, live), whatever the NS."""
    c.dt_to_ns(cfg.simulation.dt)
    if opts.time_scale < 0:
        raise ValueError(f"--time-scale = {opts.time_scale} must be >= 0")
    if opts.watchdog_timeout <= 0:
        raise ValueError(f"watchdog_timeout = {opts.watchdog_timeout} must be > 0")
    if opts.ps not in ("emulator", "external"):
        raise ValueError(f"--ps must be 'emulator' or 'external', got {opts.ps!r}")
    if opts.record is not None:
        from sstp_ros.bag import refuse_existing

        refuse_existing(opts.record)  # before the nodes start, not in the recorder's process
    if opts.live is not None:
        from sstp_ros.nodes.live import check_port

        check_port(opts.live)
    if not opts.lock_step_rate:
        refuse_lock_step_rate(cfg, opts.time_scale)
    if opts.ps == "emulator" and any(uses_opensees(e.hs_model) for e in cfg.specimen):
        # an OpenSees material OpenSees refuses, before nodes start (this loads the physics)
        from sstp_ros.physics.emulator import specimen_model

        specimen_model(cfg, "hs")
    if opts.time_scale > 0 and opts.ps == "emulator":  # the PS's servo clock must fit
        from sstp_ros.physics.servo import servo_settings

        servo_settings(cfg, opts.time_scale)


def refuse_lock_step_rate(cfg: ExperimentConfig, time_scale: float) -> None:
    """A rate-dependent specimen in lock-step would be loaded at the computation's pace."""
    if time_scale == 0 and cfg.rate_dependent:
        raise ValueError(f"specimen {', '.join(cfg.rate_dependent)} is rate dependent: a "
                         "lock-step test would load it at the pace of the computation; give "
                         "--time-scale S > 0 (real time), or (sstp hs-test) --lock-step-rate "
                         "to run it on simulated time (one NS step per dt)")


def ros_args(params: dict[str, object]) -> list[str]:
    """``--ros-args -p k:=v`` with types the nodes declared (floats stay floats).

    ROS reads a value as YAML, so strings are single-quoted: "" (rcl refuses ``k:=``), "001"
    or "true" would otherwise arrive as nothing, an int or a bool.
    """
    out = ["--ros-args"]
    for key, value in params.items():
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, float):
            text = repr(value)
        elif isinstance(value, str):
            text = "'" + value.replace("'", "''") + "'"
        else:
            text = str(value)
        out += ["-p", f"{key}:={text}"]
    return out


def node_env() -> dict[str, str]:
    """Own domain (localhost only) unless ROS_DOMAIN_ID is set; this checkout importable."""
    if "ROS_DOMAIN_ID" in os.environ:
        env = ros_env.with_dds_defaults(dict(os.environ))
    else:
        env = ros_env.apply_isolated_env(ros_env.domain_id_for())
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return env


class LabClient:
    """The launcher's own rclpy node: PS lifecycle, NS start, bounded waits."""

    log_prefix = "sstp"  # of the lines it logs (once) about what the PS does not offer

    def __init__(self, name: str = "hs_test_launcher") -> None:
        import rclpy
        from lifecycle_msgs.srv import ChangeState, GetState
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from std_srvs.srv import Trigger

        from sstp_ros import contract as c

        self.context = Context()
        participant_started()
        rclpy.init(context=self.context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.change_state = self.node.create_client(ChangeState, c.PS_CHANGE_STATE_SERVICE)
        self.get_state = self.node.create_client(GetState, c.PS_GET_STATE_SERVICE)
        self.reset = self.node.create_client(Trigger, c.PS_RESET_SPECIMEN_SERVICE)
        self.start = self.node.create_client(Trigger, f"/{c.NS_NODE_NAME}/start")
        self._offered: dict[str, bool] = {}  # optional PS services, by name
        self._recorded: tuple[str, int, int] | None = None  # (test id, stamp, source time)
        self.node.create_subscription(c.RECORDED_TYPE, c.RECORDED_TOPIC, self._on_recorded,
                                      c.RECORDED_QOS)
        self.statuses: dict[str, dict[str, str]] = {}  # the latest /diagnostics, by name
        self.node.create_subscription(c.DiagnosticArray, c.DIAGNOSTICS_TOPIC, self._on_status,
                                      c.DIAGNOSTICS_QOS)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def wait_for_service(self, client, timeout: float) -> bool:
        """Whether `client`'s server is up within `timeout`. rclpy's ``wait_for_service``
        looks every 0.25 s (rclpy issue #58), up to 0.25 s of each start-up phase; this spins
        the executor and looks every 10 ms."""
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() >= deadline or not self.context.ok():
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def call(self, client, request, timeout: float = CALL_TIMEOUT):
        if not self.wait_for_service(client, timeout):
            raise HSTestError(f"service {client.srv_name} not available after {timeout} s")
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            raise HSTestError(f"service {client.srv_name} did not answer in {timeout} s")
        return future.result()

    def ps_state(self) -> str:
        from lifecycle_msgs.srv import GetState

        return self.call(self.get_state, GetState.Request()).current_state.label

    def transition(self, transition_id: int, timeout: float = CALL_TIMEOUT) -> bool:
        from lifecycle_msgs.srv import ChangeState

        request = ChangeState.Request()
        request.transition.id = transition_id
        return self.call(self.change_state, request, timeout).success

    def ps_offers(self, client, what: str, timeout: float = OPTIONAL_SERVICE_S) -> bool:
        """Whether the PS offers an optional service (asked once per client: a standard
        managed node has only the lifecycle services); the first "no" is logged once."""
        known = self._offered.get(client.srv_name)
        if known is None:
            known = self._offered[client.srv_name] = self.wait_for_service(client, timeout)
            if not known:
                print(f"{self.log_prefix}: the PS offers no {client.srv_name}: {what}",
                      file=sys.stderr, flush=True)
        return known

    def prepare_ps(self) -> str:
        """Bring the PS to a fresh activation: (configure |deactivate), reset if the PS offers
        it, activate. Returns what became of the specimen (``SPECIMEN_RESET`` or
        ``SPECIMEN_AS_MOUNTED``), which results record."""
        from lifecycle_msgs.msg import Transition
        from std_srvs.srv import Trigger

        state = self.ps_state()
        if state == "unconfigured" and not self.transition(Transition.TRANSITION_CONFIGURE):
            raise HSTestError("PS configure failed (see the PS's /diagnostics and log)")
        if state == "active":
            self.transition(Transition.TRANSITION_DEACTIVATE)
        specimen = SPECIMEN_AS_MOUNTED
        if self.ps_offers(self.reset, "the specimen is tested as mounted (not reset)"):
            reply = self.call(self.reset, Trigger.Request())
            if not reply.success:
                raise HSTestError(f"PS reset_specimen refused: {reply.message}")
            specimen = SPECIMEN_RESET
        if not self.transition(Transition.TRANSITION_ACTIVATE):
            raise HSTestError("PS activate failed")
        return specimen

    def deactivate_ps(self) -> None:
        """Best effort (the PS may be gone or already tripped to inactive)."""
        from lifecycle_msgs.msg import Transition

        # only from ACTIVE: rclpy's lifecycle service raises on a transition the state does
        # not have (deactivating an inactive PS), and that kills the PS process
        with contextlib.suppress(HSTestError):
            if self.call(self.get_state, self._get_state_request(), timeout=2.0) \
                    .current_state.label == "active":
                self.transition(Transition.TRANSITION_DEACTIVATE, timeout=2.0)

    @staticmethod
    def _get_state_request():
        from lifecycle_msgs.srv import GetState

        return GetState.Request()

    def drain(self, seconds: float) -> None:
        """Keep spinning for a while (lets other nodes take the last messages off the wire)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def wait_recorded(self, topics: tuple[str, ...], timeout: float = 30.0,
                      node: str | None = None, log: Callable[[], str] | None = None) -> None:
        """Block until the recorder (or ``node``, the live view's data node) subscribes to
        every topic and its readers have matched the writers (their publishers must exist).

        Matching follows discovery by a moment and must be done before a real-time test's
        SCHED_FIFO nodes take both cores (a recorder starved of them once recorded no command
        at all): the node reports its matched writers as they change
        (``recorder.MatchedReaders``), on /diagnostics and on its stdout, and that report is
        what is waited for; ``log`` (the node process's log, when this launcher started it)
        gives the stdout report, which needs no DDS discovery of the node by this one.
        """
        from sstp_ros.nodes import live, recorder

        name, status = ((node, live.STATUS_NAME) if node else
                        (recorder.DATA_NODE_NAME, recorder.STATUS_NAME))
        deadline = time.monotonic() + timeout

        def matched(topic: str) -> bool:
            key = f"matched {topic}"
            if log is not None and int(c.last_matched(log()).get(key, 0)) > 0:
                return True
            return (int(self.statuses.get(status, {}).get(key, 0)) > 0
                    and any(i.node_name == name
                            for i in self.node.get_subscriptions_info_by_topic(topic)))

        for topic in topics:
            while not matched(topic):
                if time.monotonic() > deadline:
                    raise HSTestError(f"{name} did not subscribe to {topic} (matched to its "
                                      f"publishers) in {timeout} s")
                self.executor.spin_once(timeout_sec=0.02)

    def _on_status(self, msg) -> None:
        for status in msg.status:
            self.statuses[status.name] = c.diagnostic_values(status)

    def _on_recorded(self, msg, info) -> None:
        self._recorded = (msg.frame_id, c.stamp_to_ns(msg.stamp), info["source_timestamp"])

    def wait_bag(self, test_id: str, stamp_ns: int, since_ns: int,
                 timeout: float = BAG_WAIT_S, stall: float | None = None) -> bool:
        """The drain handshake: spin until the (``--sync``) recorder reports that it holds
        test `test_id` up to `stamp_ns`, in a report sent after `since_ns` (wall clock, ns),
        so a bag is closed only once it holds the last step. False after `timeout`, or once
        its report has stood still for `stall` s (the bag check then gives the counts)."""
        deadline = time.monotonic() + timeout
        last, changed = self._recorded, time.monotonic()
        while time.monotonic() < deadline:
            got = self._recorded
            if got is not None and got[0] == test_id and got[1] >= stamp_ns \
                    and got[2] >= since_ns:
                return True
            if got != last:
                last, changed = got, time.monotonic()
            elif stall is not None and time.monotonic() - changed > stall:
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return False

    def finish_recording(self, result: dict, test_id: str, dt_ns: int, since_ns: int,
                         ps_dead: bool = False) -> None:
        """After a test: wait for the recorder to hold its last closed step (no step closed:
        a short drain); for a dead PS, only while the recorder still makes progress."""
        steps = int(result.get("step") or 0)
        if not steps:
            self.drain(DRAIN_S)
        elif not self.wait_bag(test_id, steps * dt_ns, since_ns,
                               stall=RECORDER_STALL_S if ps_dead else None):
            waited = (f"and stood still for {RECORDER_STALL_S:g} s after the PS died" if ps_dead
                      else f"within {BAG_WAIT_S:g} s")
            result["recorder_drain_note"] = f"the recorder did not report step {steps} {waited}"

    def start_ns(self) -> None:
        from std_srvs.srv import Trigger

        reply = self.call(self.start, Trigger.Request())
        if not reply.success:
            raise HSTestError(f"NS start refused: {reply.message}")

    def wait_result(self, path: Path, procs: dict[str, NodeProcess], limit: float) -> dict:
        """Spin until the NS writes its result; fail early if a node process died.

        A dead PS gets the NS a grace period: the NS's own watchdog reason (and its detection
        time) is the better report, the exit code is added to it. A dead recorder or live
        view does not stop the test (the NS does not wait on them in real time; in lock-step
        it stops waiting for the recorder after ``recorder_timeout``): it is reported in
        ``node_exits``, and the bag check says what the bag holds.
        """
        deadline = time.monotonic() + limit
        ps_exit = ""
        exits: dict[str, str] = {}
        while not path.exists():
            ns = procs["ns"]
            if not ns.alive():
                raise HSTestError(f"NS process exited ({ns.popen.returncode}) mid-test:\n"
                                  f"{ns.log()[-2000:]}")
            ps = procs.get("ps")
            if ps is not None and not ps.alive() and not ps_exit:
                ps_exit = f"ps process exited ({ps.popen.returncode})"
                deadline = min(deadline, time.monotonic() + 2.0)
            for name in ("recorder", "live"):
                proc = procs.get(name)
                if proc is not None and not proc.alive() and name not in exits:
                    exits[name] = (f"{name} process exited ({proc.popen.returncode}) mid-test "
                                   f"at {time.monotonic():.3f} s (monotonic); the test went on")
                    print(f"{self.log_prefix}: {exits[name]}", file=sys.stderr, flush=True)
            if time.monotonic() > deadline:
                raise HSTestError(ps_exit or f"no result from the NS after {limit:.0f} s")
            self.executor.spin_once(timeout_sec=0.02)
        result = json.loads(path.read_text())
        result["result_monotonic_s"] = time.monotonic()  # the test ended, as seen here
        ps = procs.get("ps")
        if ps is not None and not result["ok"] and "PS lost" in result["reason"]:
            # a killed process takes a moment to be reaped (its teardown competes for the
            # CPU): known dead, it is not asked to deactivate (a 2 s wait for nothing)
            with contextlib.suppress(subprocess.TimeoutExpired):
                ps.popen.wait(timeout=PS_REAP_S)
        if ps is not None and not ps.alive():  # also when the result came first
            ps_exit = f"ps process exited ({ps.popen.returncode})"
        if ps_exit and not result["ok"]:
            result["reason"] = f"{result['reason']} ({ps_exit})"
        if exits:
            result["node_exits"] = exits
        return result

    def ps_status(self) -> dict[str, str]:
        """The PS's last /diagnostics status (its own side of the test's end: state, applied,
        last stamp, reason), as this client last received it."""
        return dict(self.statuses.get(c.PS_STATUS_NAME, {}))


class PSServoFigures:
    """The PS's latest ``servo_*`` figures from its /diagnostics (they count up to the last
    step it answered, so the report of its deactivation has the test's totals)."""

    def __init__(self, node) -> None:
        self.values: dict[str, float | int] = {}
        node.create_subscription(c.DiagnosticArray, c.DIAGNOSTICS_TOPIC, self._on_status,
                                 c.DIAGNOSTICS_QOS)

    def _on_status(self, msg) -> None:
        for status in msg.status:
            if status.name == c.PS_STATUS_NAME:
                self.values.update(c.servo_values(c.diagnostic_values(status)))


def run_hs_test(cfg: ExperimentConfig, opts: HSTestOptions) -> dict:
    """Run one test over DDS; the NS's summary with ``ok`` and ``reason``.

    Validates first (ValueError, nothing started). Failures during the run come back as
    ``ok = False`` with the reason and whatever figures the NS reported.
    """
    phases = StartupPhases()
    check_options(cfg, opts)
    from sstp_ros.nodes.realtime import launcher_env

    cfg = lab_experiment(cfg, opts)
    env = node_env()
    n_steps = round(cfg.simulation.duration / cfg.simulation.dt)
    limit = 60.0 + 0.01 * n_steps + cfg.simulation.duration * opts.time_scale
    with tempfile.TemporaryDirectory(prefix="sstp-hs-") as tmp:
        tmp = Path(tmp)
        experiment = write_experiment(cfg, tmp)
        result_file = tmp / "result.json"
        test_id = opts.test_id or f"hs-{os.getpid()}"
        ns_params = {
            "config": str(experiment), "vp": float(opts.vp or 0.0), "tp": float(opts.tp or 0.0),
            "test_id": test_id, "time_scale": float(opts.time_scale),
            "watchdog_timeout": float(opts.watchdog_timeout), "result_file": str(result_file),
            "recorder_window": c.RECORDER_WINDOW_STEPS if opts.record else 0,
            "hs_readers": opts.hs_readers,
            # the shipped PS runs a servo clock in real time; it then paces the test
            "ps_paced": opts.time_scale > 0 and (opts.ps == "emulator" or opts.ps_servo),
        }
        specs = [*lab_specs(experiment, opts, env),
                 node_spec("ns", ros_args(ns_params),
                           {**env, **launcher_env("ns", opts.time_scale)},
                           ready_name="ns_integrator")]
        specimen, result, since_ns = "", {}, 0
        phases.mark("launcher")
        clients: list[LabClient] = []

        def start_client() -> None:  # while the nodes boot: it discovers them meanwhile
            clients.append(LabClient())
            phases.mark("client")

        # forks: docs/performance.md, section 8 (the two failures that once withdrew them
        # were found in fresh interpreters too, and fixed)
        with running_nodes(specs, pid_file=opts.pid_file, log_dir=tmp,
                           meanwhile=start_client, fork=True) as procs:
            phases.mark("nodes")
            client = clients[0]
            servo = PSServoFigures(client.node)
            try:
                specimen = client.prepare_ps()
                phases.mark("ps_lifecycle")
                wait_lab_listeners(client, opts, procs, phases.mark)
                since_ns = time.time_ns()
                client.start_ns()
                result = client.wait_result(result_file, procs, limit)
                if result.get("first_step_monotonic_s"):
                    phases.mark("ns_match", result["start_monotonic_s"])
                    phases.mark("first_step", result["first_step_monotonic_s"])
                    result["startup_s"] = phases.result()
            except HSTestError as exc:
                result = {"ok": False, "reason": str(exc)}
            finally:
                end_test(client, servo, procs, opts, result, test_id,
                         c.dt_to_ns(cfg.simulation.dt), since_ns)
    return result | lab_results(cfg, opts, specimen, int(result.get("step") or 0))


def lab_experiment(cfg: ExperimentConfig, opts: HSTestOptions) -> ExperimentConfig:
    """The experiment as the test runs it: nothing to compensate on an ideal actuator."""
    from sstp_ros.config import CompensationConfig

    if opts.ideal:
        return cfg.model_copy(update={"compensation": CompensationConfig()})
    return cfg


def write_experiment(cfg: ExperimentConfig, folder: Path) -> Path:
    """The exact config every node of the test reads (overrides in), as YAML in ``folder``."""
    path = folder / "experiment.yaml"
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))
    return path


def lab_specs(experiment: Path, opts: HSTestOptions, env: dict[str, str]) -> list[NodeSpec]:
    """The lab side of a test as node processes: the PS (unless ``--ps external``), the
    recorder (``--record``), the live view (``--live``, first: a viewer can connect while the
    others start)."""
    from sstp_ros.nodes.realtime import launcher_env

    specs = []
    if opts.live is not None:
        specs.append(live_spec(opts.live, env))
    if opts.ps == "emulator":
        ps_params = {"config": str(experiment), "ideal": opts.ideal, "seed": opts.seed,
                     "time_scale": float(opts.time_scale), "hardware": opts.hardware,
                     "hs_readers": opts.hs_readers}
        specs.append(node_spec("ps", ros_args(ps_params),
                               {**env, **launcher_env("ps", opts.time_scale)}))
    if opts.record:
        specs.append(node_spec("recorder", ["--sync", "-o", str(opts.record)], env))
    return specs


def wait_lab_listeners(client: LabClient, opts: HSTestOptions, procs: dict[str, NodeProcess],
                       mark: Callable[[str], None] = lambda _phase: None) -> None:
    """Before a test: the recorder and the live view (node processes ``procs`` started by
    this launcher) subscribe to both HS streams (``mark`` names the end of each wait:
    start-up phases)."""
    from sstp_ros.nodes import live

    if opts.record:
        client.wait_recorded((c.COMMAND_TOPIC, c.MEASUREMENT_TOPIC),
                             log=procs["recorder"].log)
        mark("recorder_match")
    if opts.live is not None:
        client.wait_recorded((c.COMMAND_TOPIC, c.MEASUREMENT_TOPIC), node=live.DATA_NODE_NAME,
                             log=procs["live"].log)
        mark("live_match")


def end_test(client: LabClient, servo: PSServoFigures, procs: dict[str, NodeProcess],
             opts: HSTestOptions, result: dict, test_id: str, dt_ns: int, since_ns: int,
             release: Callable[[], None] | None = None) -> None:
    """After a test, whatever ended it: the PS deactivated (holds), its final servo figures
    in ``result``, the recorder given the last step; then ``release`` (the commander's own
    entities: a reliable writer destroyed earlier loses what the recorder has not yet
    acknowledged) and the client closed."""
    ps_alive = "ps" not in procs or procs["ps"].alive()
    if ps_alive:  # a dead PS: no 2 s wait on it
        client.deactivate_ps()
    if opts.time_scale > 0 and ps_alive:  # its deactivation report: the servo totals
        client.drain(0.2)
    result.update(servo.values)
    result["ps_status"] = client.ps_status()
    if opts.record and procs["recorder"].alive():  # a dead one is in node_exits
        client.finish_recording(result, test_id, dt_ns, since_ns, ps_dead=not ps_alive)
    if release is not None:
        release()
    client.close()


def lab_results(cfg: ExperimentConfig, opts: HSTestOptions, specimen: str,
                steps: int) -> dict[str, object]:
    """What a result adds about the lab: live view, specimen, the bag and its completeness
    (the recorder closed it on SIGINT when ``running_nodes`` stopped it)."""
    out: dict[str, object] = {}
    if opts.live is not None:
        out["live"] = f"ws://127.0.0.1:{opts.live}"
    if specimen:
        out["specimen"] = specimen
    if cfg.rate_dependent:
        out.update(rate_dependent=True, time_base=time_base(cfg, opts.time_scale))
    if opts.record:
        out["bag"] = str(opts.record)
        out.update(recorded_streams(opts.record, steps, c.dt_to_ns(cfg.simulation.dt)))
    return out


def time_base(cfg: ExperimentConfig, time_scale: float) -> str:
    """The clock a rate-dependent specimen was loaded on (what its forces mean)."""
    if time_scale > 0:
        return (f"wall clock: servo ticks of {1e3 / cfg.servo.rate_hz:g} ms, velocities "
                f"1/{time_scale:g} of the structure's")
    return f"simulated: one NS step of {cfg.simulation.dt:g} s per command (lock-step)"


#: What a forking launcher imports for a node before its module. The supervisor's engine
#: imports scipy.stats (~1 s of CPU, what a campaign's first test waits for); its scipy.linalg
#: part, which the NS needs as well, is then imported once, before the supervisor is forked
#: (first), and both inherit it.
NODE_PRELOAD = {"supervisor": ("scipy.linalg",)}


def node_spec(which: str, args: list[str], env: dict[str, str], **kw) -> NodeSpec:
    """``sstp node WHICH ARGS`` as a node process of a launcher, named `which` unless
    ``name`` is given, with its modules to preload when the launcher forks it."""
    from sstp_ros.cli import NODE_MODULES

    return NodeSpec(kw.pop("name", which),
                    [sys.executable, "-m", "sstp_ros.cli", "node", which, *args], env,
                    preload=(*NODE_PRELOAD.get(which, ()), NODE_MODULES[which]), **kw)


def live_spec(port: int, env: dict[str, str]) -> NodeSpec:
    """The live view (``sstp live``, localhost only) as a node process of a launcher."""
    return node_spec("live", ["--port", str(port)], env)


def recorded_streams(bag_dir: Path, steps: int, dt_ns: int) -> dict[str, object]:
    """How many of the test's steps 1..`steps` the bag holds on each HS stream, counted from
    the messages' own stamps (k * dt), not from metadata.yaml's message counts: a repeated or
    stray message never makes up for a lost one.

    The recorder never back-pressures the loop, so one that falls behind by more than its
    queue loses samples; a bag that did says so here rather than passing for a full record.
    A bag whose recorder died (not closed) is counted up to its last complete chunk, and is
    never complete.
    """
    import struct

    from sstp_ros import bag

    note = ""
    try:
        bag.check_closed(bag_dir)
    except bag.UnclosedBagError as exc:
        note = f"{exc}; "
    except (bag.BagError, OSError) as exc:
        return {"bag_complete": False, "bag_note": f"no readable bag ({exc})"}
    wanted = range(dt_ns, steps * dt_ns + 1, dt_ns)
    stamps: dict[str, set[int]] = {c.COMMAND_TOPIC: set(), c.MEASUREMENT_TOPIC: set()}
    try:
        for m in bag.read_messages(bag_dir, stamps, tolerant=bool(note)):
            stamps[m.topic].add(c.cdr_stamp_ns(m.data))
    except (bag.BagError, OSError, struct.error) as exc:
        return {"bag_complete": False, "bag_note": f"{bag_dir}: unreadable HS message ({exc})"}
    commands, measurements = (len(stamps[t].intersection(wanted)) for t in stamps)
    out: dict[str, object] = {"bag_commands": commands, "bag_measurements": measurements,
                              "bag_complete": not note and min(commands, measurements) >= steps}
    if not out["bag_complete"]:
        lost = "recorder lost samples: " if min(commands, measurements) < steps else ""
        out["bag_note"] = (f"{note}{lost}{commands} commands and {measurements} measurements "
                           f"recorded for {steps} steps")
    return out
