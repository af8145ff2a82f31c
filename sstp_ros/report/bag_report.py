"""Re-analysis of HS tests from their bags alone (``sstp report``).

A bag holds the command and measurement streams with their stamps (simulated time) and log
times (receive time), which is all it takes to recompute the three responses, the hysteresis
loop and energy history, how well the actuator tracked its commands, and the step timing.
For a campaign directory every test is also checked against what campaign.json reported live.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sstp_ros.core import contract as c
from sstp_ros.physics.responses import RESPONSE_NAMES, responses_from_history  # noqa: E402
from sstp_ros.physics.tracking import tracking_criteria  # noqa: E402
from sstp_ros.records import bag
from sstp_ros.report.figures import _save  # noqa: E402
from sstp_ros.system.timing import ms_percentiles


@dataclass(frozen=True)
class RecordedTest:
    """The HS streams of one test, aligned by step (the stamp)."""

    t: np.ndarray  # (T,) simulated time of each step [s]
    command: np.ndarray  # (T, m) commanded displacement [m]
    du: np.ndarray  # (T, m) measured displacement [m]
    r: np.ndarray  # (T, m) measured force [N]
    command_log_ns: np.ndarray  # (T,) receive time of each command at the recorder
    measurement_log_ns: np.ndarray  # (T,) receive time of each measurement
    unanswered_commands: int = 0  # commands after the last measurement (not analysed)


def load_recorded_test(bag_dir: Path) -> RecordedTest:
    """Commands and measurements of a bag, matched by stamp; a step missing either is an error.

    Commands after the last measurement are the steps a test (or a bag cut by a crash) did not
    close: they are left out, and counted in ``unanswered_commands``.
    """
    streams: dict[str, dict[int, tuple]] = {c.COMMAND_TOPIC: {}, c.MEASUREMENT_TOPIC: {}}
    for topic, log_ns, _pub, msg in bag.read_decoded(bag_dir, topics=list(streams)):
        stamp = msg.header.stamp.sec * c.NS_PER_S + msg.header.stamp.nanosec
        streams[topic][stamp] = (log_ns, msg)
    cmd, meas = streams[c.COMMAND_TOPIC], streams[c.MEASUREMENT_TOPIC]
    if not meas:
        raise ValueError(f"{bag_dir}: no {c.MEASUREMENT_TOPIC} messages")
    last = max(meas)
    unanswered = [s for s in cmd if s > last]
    for stamp in unanswered:
        del cmd[stamp]
    missing = sorted(set(meas) ^ set(cmd))
    if missing:
        raise ValueError(f"{bag_dir}: {len(missing)} steps lack a command or a measurement "
                         f"(first stamp {missing[0]} ns)")
    stamps = sorted(meas)
    return RecordedTest(
        t=np.array(stamps) * 1e-9,
        command=np.array([cmd[s][1].position for s in stamps], float),
        du=np.array([meas[s][1].position for s in stamps], float),
        r=np.array([meas[s][1].effort for s in stamps], float),
        command_log_ns=np.array([cmd[s][0] for s in stamps], np.int64),
        measurement_log_ns=np.array([meas[s][0] for s in stamps], np.int64),
        unanswered_commands=len(unanswered),
    )


def _ms_percentiles(ns: np.ndarray) -> dict[str, float | None]:
    return dict(zip(("p50_ms", "p99_ms", "max_ms"), ms_percentiles(ns), strict=True))


def analyse(rec: RecordedTest) -> dict:
    """Responses, tracking criteria and step timing of one recorded test."""
    dt = float(np.median(np.diff(rec.t))) if rec.t.size > 1 else 0.0
    return {
        **responses_from_history(rec.du, rec.r),
        "steps": int(rec.t.size),
        "unanswered_commands": rec.unanswered_commands,
        "tracking": tracking_criteria(rec.command[:, 0], rec.du[:, 0], dt),
        "step_interval": _ms_percentiles(np.diff(rec.command_log_ns)),
        "command_to_measurement": _ms_percentiles(rec.measurement_log_ns - rec.command_log_ns),
    }


def servo_summary(bag_dir: Path) -> dict:
    """The PS's servo clock in a real-time test: its last ``servo_*`` figures on /diagnostics
    and how often it entered each event on /ps/servo (docs/contract.md); {} in lock-step."""
    figures: dict[str, float | int] = {}
    events: dict[str, int] = {}
    for topic, _log, _pub, msg in bag.read_decoded(
            bag_dir, topics=[c.DIAGNOSTICS_TOPIC, c.PS_SERVO_TOPIC]):
        for status in msg.status:
            if topic == c.PS_SERVO_TOPIC and status.name == c.PS_SERVO_STATUS_NAME:
                events[status.message] = events.get(status.message, 0) + 1
            elif status.name == c.PS_STATUS_NAME:
                figures.update(c.servo_values(c.diagnostic_values(status)))
    return {"servo": {**figures, "events": events}} if figures or events else {}


NS_TRACKING = ("J1_delay_ms", "J2_rms_pct", "J3_peak_pct", "J4_pct", "FEI_delay_ms",
               "FEI_amplitude")


def ns_summary(bag_dir: Path) -> dict:
    """How the NS ended the test, from its last status on /diagnostics: state, reason, the
    stability guard's figures (``stability_*``) and its compensation; {} for a bag without it.

    A compensated test's ``/hs/command`` is the compensator's output, not the NS's target,
    so the bag alone cannot give its tracking: its criteria come from that status too
    (``ns_tracking``: target against measured, as the NS computed them)."""
    last: dict[str, str] | None = None
    for _topic, _log, _pub, msg in bag.read_decoded(bag_dir, topics=[c.DIAGNOSTICS_TOPIC]):
        for status in msg.status:
            if status.name == c.NS_STATUS_NAME:
                last = c.diagnostic_values(status)
    if last is None:
        return {}
    out: dict = {"ns": {k: v for k, v in last.items()
                        if k in ("state", "reason", "step", "steps", "compensation")
                        or k.startswith("stability_")}}
    if last.get("compensation", "none") != "none":
        out["ns_tracking"] = {k: float(last[k]) for k in NS_TRACKING if k in last}
    return out


def test_figure(rec: RecordedTest, title: str, path: Path) -> Path:
    """Hysteresis loop, energy history and command vs measured displacement of one test."""
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(16, 4))
    du, r = rec.du[:, 0], rec.r[:, 0]
    energy = np.concatenate([[0.0], np.cumsum(0.5 * (r[1:] + r[:-1]) * np.diff(du))])
    ax1.plot(du * 1e3, r * 1e-3, lw=0.7)
    ax1.set(xlabel=r"$\Delta u$ [mm]", ylabel="r [kN]", title=title)
    ax2.plot(rec.t, energy * 1e-3)
    ax2.set(xlabel="t [s]", ylabel="E [kJ]", title="dissipated energy")
    ax3.plot(rec.t, rec.command[:, 0] * 1e3, label="command")
    ax3.plot(rec.t, du * 1e3, "--", label="measured")
    ax3.set(xlabel="t [s]", ylabel="displacement [mm]", title="tracking")
    ax3.legend()
    return _save(fig, path)


def report(path: Path, out: Path | None = None) -> dict:
    """Analyse one bag, or every test of a campaign directory against its campaign.json."""
    path = Path(path)
    campaign = path / "campaign.json"
    if campaign.exists():
        try:
            tests = [(t["id"], path / t["bag"], t) for t in json.loads(campaign.read_text())
                     ["tests"] if t.get("bag")]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ValueError(f"{campaign}: not a campaign record ({type(exc).__name__}: "
                             f"{exc})") from None
    else:
        tests = [(0, path, None)]
    out = Path(out) if out else (path / "report" if campaign.exists() else path.parent /
                                 f"{path.name}_report")
    results = []
    for test_id, bag_dir, live in tests:
        rec = load_recorded_test(bag_dir)
        entry = {"id": test_id, "bag": str(bag_dir), **analyse(rec), **servo_summary(bag_dir),
                 **ns_summary(bag_dir)}
        if "ns_tracking" in entry:  # compensated: the command is not the target
            entry["command_tracking"] = entry["tracking"]
            entry["tracking"] = entry.pop("ns_tracking")
        if live is not None:
            entry["vp"], entry["tp"] = live["vp"], live["tp"]
            entry["live"] = live["hs"]
            entry["equals_live"] = all(entry[k] == live["hs"][k] for k in RESPONSE_NAMES)
        title = (f"test {test_id}: Vp={live['vp']:.3f}, Tp={live['tp']:.3f}" if live
                 else bag_dir.name)
        entry["figure"] = str(test_figure(rec, title, out / f"test_{test_id:03d}.png"))
        results.append(entry)
    summary = {"source": str(path), "tests": results,
               "all_equal_live": all(e.get("equals_live", True) for e in results)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(summary, indent=1))
    summary["report"] = str(out / "report.json")
    return summary
