"""NS integrator node ``ns_integrator``: the numerical substructure on the HS contract.

A thin adapter over :class:`sstp_ros.physics.substructure.NumericalSubstructure` (the step
function the offline simulator drives) and :class:`ResponseTracker` (responses from the
measured stream), so HS over DDS and HS offline are the same computation:
``next_command()`` is published on /hs/command, the measurement with the same stamp closes
the step with ``close_step(force)``.

The test runs on a dedicated loop thread (the executor thread only delivers measurements and
serves services), with absolute deadlines ``t0 + i * dt * time_scale`` so lateness never
accumulates into drift; ``time_scale = 0`` is lock-step (the next command leaves as soon as the
measurement is in). A step is always closed with *its own* measurement (matched by stamp):
if it arrives after the next step's deadline the step is counted late, never skipped. The
PS's first answer carries one-off warm-up (first callback, lazy set-up), so the schedule is
anchored at its arrival and the watchdog armed from step 2 on. The
watchdog aborts when the pending command stays unanswered for ``watchdog_timeout``; on abort
the node stops publishing, so the PS holds (its NS-lost rule).

Parameters: ``config`` (experiment YAML, "" = default), ``vp``, ``tp``, ``test_id``,
``time_scale``, ``watchdog_timeout`` [s], ``match_timeout`` [s] (wait for the PS endpoints and
its first answer),
``result_file`` (JSON written atomically at the end, "" = none), ``diagnostics_period`` [s].
Services: ``~/start``, ``~/abort`` (std_srvs/Trigger). Status on /diagnostics.
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import Trigger

from sstp_ros import contract as c
from sstp_ros.config import AT2Config, ExperimentConfig, load_experiment
from sstp_ros.physics.responses import ResponseTracker
from sstp_ros.physics.simulate import ground_acceleration
from sstp_ros.physics.structure import Structure
from sstp_ros.physics.substructure import NumericalSubstructure

NS_NODE_NAME = "ns_integrator"
STATUS_NAME = f"{NS_NODE_NAME}: test"
PS_STATUS_NAME = f"{c.PS_NODE_NAME}: actuator"


def check_test_inputs(cfg: ExperimentConfig, vp: float | None, tp: float | None) -> int:
    """Refuse a test before anything moves; return dt in ns. Messages name the bad key."""
    dt_ns = c.dt_to_ns(cfg.simulation.dt)
    if not isinstance(cfg.ground_motion, AT2Config):
        for key, value in (("vp", vp), ("tp", tp)):
            lo, hi = getattr(cfg.bounds, key)
            if value is None or not lo <= value <= hi:
                raise ValueError(f"{key} = {value} outside bounds.{key} [{lo}, {hi}]")
    return dt_ns


def build_substructure(cfg: ExperimentConfig, vp: float | None, tp: float | None):
    """The NS of one test, exactly as ``simulate`` builds it."""
    ag = ground_acceleration(cfg, vp, tp)
    return NumericalSubstructure(
        Structure.from_config(cfg), cfg.simulation.integrator, cfg.simulation.dt, ag
    )


def _ms_percentiles(values_ns: np.ndarray) -> tuple[float | None, float | None]:
    if values_ns.size == 0:
        return None, None
    p50, p99 = np.percentile(values_ns, [50, 99]) * 1e-6
    return float(p50), float(p99)


class _Run:
    """Bookkeeping of one test (owned by the loop thread; read by diagnostics)."""

    def __init__(self, test_id: str, vp, tp, time_scale: float, cfg: ExperimentConfig) -> None:
        self.test_id, self.vp, self.tp, self.time_scale = test_id, vp, tp, time_scale
        self.dt_ns = check_test_inputs(cfg, vp, tp)
        self.ns = build_substructure(cfg, vp, tp)
        self.ids = [e.name for e in cfg.specimen]
        self.tracker = ResponseTracker(1, len(self.ids))
        self.buf = c.JointStateBuffer(self.ids)
        n = self.ns.n_steps
        self.latency_ns = np.zeros(n, dtype=np.int64)
        self.jitter_ns = np.zeros(n, dtype=np.int64)
        self.state, self.reason = "running", ""
        self.step = self.late = 0
        self.t_start_ns = self.t_end_ns = 0
        self.abort_info: dict[str, float] = {}

    def summary(self) -> dict[str, object]:
        """State, counters and timing figures; the responses once the test is done."""
        k = self.step
        end = self.t_end_ns or time.monotonic_ns()
        wall = (end - self.t_start_ns) * 1e-9 if self.t_start_ns else 0.0
        lat50, lat99 = _ms_percentiles(self.latency_ns[:k])
        jit50, jit99 = _ms_percentiles(self.jitter_ns[:k]) if self.time_scale > 0 else (None,) * 2
        out: dict[str, object] = {
            "state": self.state, "reason": self.reason, "test_id": self.test_id,
            "vp": self.vp, "tp": self.tp, "time_scale": self.time_scale,
            "step": k, "steps": self.ns.n_steps, "late_steps": self.late,
            "late_fraction": self.late / k if k else 0.0,
            "jitter_p50_ms": jit50, "jitter_p99_ms": jit99,
            "latency_p50_ms": lat50, "latency_p99_ms": lat99,
            "steps_per_s": k / wall if wall > 0 else 0.0, "wall_s": wall,
        }
        if self.state == "done":
            out.update({key: float(v[0]) for key, v in self.tracker.summary().items()})
        out.update(self.abort_info)
        return out


class NSNode(Node):
    """The ``ns_integrator`` node; one test at a time, started and aborted by service."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NS_NODE_NAME, **kwargs)
        for name, default in (
            ("config", ""), ("vp", 0.0), ("tp", 0.0), ("test_id", ""), ("time_scale", 0.0),
            ("watchdog_timeout", 0.1), ("match_timeout", 10.0), ("result_file", ""),
            ("diagnostics_period", 0.5),
        ):
            self.declare_parameter(name, default)
        self._pub = self.create_publisher(c.COMMAND_TYPE, c.COMMAND_TOPIC, c.HS_QOS)
        self._sub = self.create_subscription(
            c.MEASUREMENT_TYPE, c.MEASUREMENT_TOPIC, self._on_measurement, c.HS_QOS
        )
        self._diag_pub = self.create_publisher(
            c.DiagnosticArray, c.DIAGNOSTICS_TOPIC, c.DIAGNOSTICS_QOS
        )
        self.create_subscription(
            c.DiagnosticArray, c.DIAGNOSTICS_TOPIC, self._on_diagnostics, c.DIAGNOSTICS_QOS
        )
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/abort", self._on_abort)
        period = float(self.get_parameter("diagnostics_period").value)
        if period > 0:
            self.create_timer(period, self.report)

        self._run: _Run | None = None
        self._thread: threading.Thread | None = None
        self._arrived = threading.Event()
        self._pending_ns = -1  # stamp of the unanswered command, -1 = none
        self._meas: tuple[np.ndarray, np.ndarray, int] | None = None
        self._stop_reason = ""  # set by abort / PS trip (executor thread), read by the loop

    # --- executor thread ----------------------------------------------------------------------
    def _on_measurement(self, msg: c.JointState) -> None:
        """Hand the measurement of the pending step (and only that one) to the loop."""
        stamp = msg.header.stamp
        if stamp.sec * c.NS_PER_S + stamp.nanosec != self._pending_ns:
            return  # not the pending step (stale, duplicate, or from another test)
        t = time.monotonic_ns()
        m = len(self._run.ids)
        if len(msg.position) != m or len(msg.effort) != m:
            self._stop("malformed measurement: "
                       f"{len(msg.position)} positions, {len(msg.effort)} forces for {m}")
            return
        du = np.array(msg.position, dtype=np.float64).reshape(1, m)
        r = np.array(msg.effort, dtype=np.float64).reshape(1, m)
        self._meas = (du, r, t)
        self._pending_ns = -1
        self._arrived.set()

    def _on_diagnostics(self, msg: c.DiagnosticArray) -> None:
        """A PS trip mid-test ends the test at once, naming the PS's reason."""
        if self._run is None or self._run.state != "running":
            return
        for status in msg.status:
            if status.name == PS_STATUS_NAME and c.diagnostic_level(status) == c.ERROR:
                reason = c.diagnostic_values(status).get("reason") or status.message
                self._stop(f"PS tripped: {reason}")

    def _stop(self, reason: str) -> None:
        if not self._stop_reason:
            self._stop_reason = reason
        self._arrived.set()

    def _on_start(self, request: Trigger.Request, response: Trigger.Response):
        if self._thread is not None and self._thread.is_alive():
            response.success, response.message = False, "a test is running"
            return response
        p = self.get_parameter
        try:
            cfg = load_experiment(str(p("config").value) or None)
            time_scale = float(p("time_scale").value)
            if time_scale < 0:
                raise ValueError(f"time_scale = {time_scale} must be >= 0")
            run = _Run(str(p("test_id").value), float(p("vp").value), float(p("tp").value),
                       time_scale, cfg)
        except Exception as exc:  # bad parameters/config: refuse, stay idle, say why
            response.success, response.message = False, f"start refused: {exc}"
            self.get_logger().error(response.message)
            return response
        self._stop_reason = ""
        self._pending_ns = -1
        self._run = run
        self._thread = threading.Thread(target=self._loop, args=(run,), name="ns-loop",
                                        daemon=True)
        self._thread.start()
        response.success, response.message = True, f"started test {run.test_id!r}"
        return response

    def _on_abort(self, request: Trigger.Request, response: Trigger.Response):
        if self._run is None or self._run.state != "running":
            response.success, response.message = False, "no test running"
        else:
            self._stop("aborted by request")
            response.success, response.message = True, "aborting"
        return response

    # --- loop thread --------------------------------------------------------------------------
    def _loop(self, run: _Run) -> None:
        self.report()
        gc.disable()  # a collection pause on the real-time path is a late step
        try:
            reason = self._integrate(run)
        except Exception as exc:  # integrator bug or bad data: abort, never hang
            reason = f"NS error: {exc!r}"
        finally:
            gc.enable()
        run.t_end_ns = run.t_end_ns or time.monotonic_ns()
        self._pending_ns = -1  # stop accepting; nothing more is published
        run.state, run.reason = ("aborted", reason) if reason else ("done", "")
        self._write_result(run)
        self.report()
        log = self.get_logger()
        (log.error if reason else log.info)(f"test {run.test_id!r} {run.state} {reason}")

    def _wait_for_ps(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while self._pub.get_subscription_count() < 1 or self._sub.get_publisher_count() < 1:
            if time.monotonic() > deadline or self._stop_reason:
                return False
            time.sleep(0.01)
        return True

    def _integrate(self, run: _Run) -> str:
        """Run the test; return the abort reason, "" when it completed."""
        p = self.get_parameter
        watchdog = float(p("watchdog_timeout").value)
        first_timeout = max(watchdog, float(p("match_timeout").value))
        if not self._wait_for_ps(first_timeout):
            return self._stop_reason or f"no PS on {c.COMMAND_TOPIC} / {c.MEASUREMENT_TOPIC}"
        ns, buf, dt_ns = run.ns, run.buf, run.dt_ns
        period_ns = round(dt_ns * run.time_scale)
        arrived, publish = self._arrived, self._pub.publish
        t0 = run.t_start_ns = time.monotonic_ns()
        t_last = t0
        for i in range(ns.n_steps):
            buf.position[:] = ns.next_command()[0]
            buf.set_stamp(c.step_stamp(i + 1, dt_ns))
            deadline = t0 + i * period_ns
            if period_ns:
                wait = deadline - time.monotonic_ns()
                if wait > 0:
                    time.sleep(wait * 1e-9)
            arrived.clear()
            if self._stop_reason:
                return self._stop_reason
            self._pending_ns = (i + 1) * dt_ns
            t_send = time.monotonic_ns()
            publish(buf.msg)
            run.jitter_ns[i] = t_send - deadline
            # step 1 waits for the PS's warm-up; the watchdog is armed from step 2 on
            answered = arrived.wait(watchdog if i else first_timeout)
            if self._stop_reason:
                return self._stop_reason
            if not answered:
                t_abort = time.monotonic_ns()
                run.t_end_ns = t_abort
                run.abort_info = {
                    "abort_monotonic_s": t_abort * 1e-9,
                    "unanswered_s": (t_abort - t_send) * 1e-9,
                    "silence_s": (t_abort - t_last) * 1e-9,
                }
                return (f"PS lost: no measurement for step {i + 1} within "
                        f"watchdog_timeout = {watchdog} s")
            du, r, t_last = self._meas
            run.latency_ns[i] = t_last - t_send
            if i == 0:  # the real-time clock starts once the PS has warmed up (see above)
                t0 = t_last - period_ns
            elif period_ns and t_last > deadline + period_ns:
                run.late += 1
            run.tracker.update(du, r)
            ns.close_step(r)
            run.step = i + 1
        run.t_end_ns = time.monotonic_ns()
        return ""

    def _write_result(self, run: _Run) -> None:
        """The final summary as JSON, atomically (the launcher polls for this file)."""
        path = str(self.get_parameter("result_file").value)
        if not path:
            return
        result = {"ok": run.state == "done", **run.summary()}
        tmp = Path(path).with_suffix(".tmp")
        tmp.write_text(json.dumps(result))
        tmp.replace(path)

    def report(self) -> None:
        """Publish the test's status (idle until the first start) on /diagnostics."""
        run = self._run
        values = run.summary() if run is not None else {"state": "idle", "reason": ""}
        level = c.ERROR if values["state"] == "aborted" else c.OK
        message = f"{values['state']} {values['reason']}".strip()
        status = c.diagnostic_status(STATUS_NAME, level, message, values,
                                     hardware_id=",".join(run.ids) if run else "")
        self._diag_pub.publish(c.diagnostic_array([status], self.get_clock().now().to_msg()))


def main(argv: list[str] | None = None) -> int:
    """Run the NS node until SIGINT/SIGTERM; prints ``contract.ready_line('ns_integrator')``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    rclpy.init(args=argv)
    parser = argparse.ArgumentParser(prog="ns_node", description=__doc__.splitlines()[0])
    parser.parse_args(rclpy.utilities.remove_ros_args(argv))
    node = NSNode()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print(c.ready_line(NS_NODE_NAME), flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node._stop("NS shut down")
        if node._thread is not None:  # let a running test write its result and report
            node._thread.join(timeout=2.0)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
