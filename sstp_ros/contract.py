"""The fixed contract between the NS integrator, the PS (emulated or real) and the supervisor.

Everything a node needs to agree on lives here: names, message types, QoS, how simulated time
is carried in stamps, how JointState maps onto numpy arrays, and the diagnostics format.
``docs/contract.md`` is the human-readable version; keep both in step.
"""

from __future__ import annotations

import array
import json
import struct
from collections.abc import Mapping, Sequence

import numpy as np
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String

# Importing rclpy is harmless; what needs AMENT_PREFIX_PATH is rclpy.init and type lookup,
# which every node does after importing this module.
from sstp_ros import ros_env

ros_env.ensure_ament_prefix()

# --- names ----------------------------------------------------------------------------------
COMMAND_TOPIC = "/hs/command"
MEASUREMENT_TOPIC = "/hs/measurement"
DIAGNOSTICS_TOPIC = "/diagnostics"
EXPERIMENT_TOPIC = "/hs/experiment"
RECORDED_TOPIC = "/hs/recorded"
COMMAND_TYPE = JointState
MEASUREMENT_TYPE = JointState
EXPERIMENT_TYPE = String
RECORDED_TYPE = Header

PS_NODE_NAME = "ps"
NS_NODE_NAME = "ns_integrator"
#: Name of the PS's DiagnosticStatus on /diagnostics (the NS watches it for trips).
PS_STATUS_NAME = f"{PS_NODE_NAME}: actuator"
PS_CHANGE_STATE_SERVICE = f"/{PS_NODE_NAME}/change_state"
PS_GET_STATE_SERVICE = f"/{PS_NODE_NAME}/get_state"
PS_RESET_SPECIMEN_SERVICE = f"/{PS_NODE_NAME}/reset_specimen"
#: Node-relative form used by the PS node itself (std_srvs/Trigger).
RESET_SPECIMEN_SERVICE = "~/reset_specimen"
#: The PS's servo clock events (diagnostic_msgs/DiagnosticArray, one status named
#: ``PS_SERVO_STATUS_NAME``), published when the servo's event state changes (run, slowdown,
#: hold, lost) with its counters; recorded with every bag (docs/contract.md).
PS_SERVO_TOPIC = f"/{PS_NODE_NAME}/servo"
PS_SERVO_STATUS_NAME = f"{PS_NODE_NAME}: servo"

# --- QoS ------------------------------------------------------------------------------------
#: Command and measurement streams. RELIABLE: a lost sample is a lost integration step (the NS
#: would stall in lock-step or silently skip a force in real time). KEEP_LAST depth 1: only the
#: newest set-point matters; a backlog of old set-points must never be replayed into an
#: actuator, and the stamps expose any gap. VOLATILE: a node joining late (or restarting) must
#: not receive a command or force from before it joined; moving a specimen to a stale
#: set-point is exactly what the safe state forbids.
HS_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.VOLATILE,
)
#: Publishers of the two HS streams keep a deeper history than the loop's readers need:
#: a reliable writer can only repair what is still in its history, so with depth 1 a reader
#: that lags by one sample (the recorder, on a loaded machine) silently loses it. The NS and
#: PS still read with depth 1 (``HS_QOS``): to the loop only the newest sample matters.
HS_PUBLISHER_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    durability=DurabilityPolicy.VOLATILE,
)
#: /diagnostics: reliable with a short queue so that bursts (a trip right after a transition)
#: are not collapsed; monitoring tools use the default QoS, which matches this.
DIAGNOSTICS_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    durability=DurabilityPolicy.VOLATILE,
)

#: /hs/experiment (std_msgs/String, YAML, see :func:`experiment_text`): the NS publishes the
#: test it starts. TRANSIENT_LOCAL depth 1: a recorder or monitor that joins later still gets
#: the current test, so every bag carries the experiment its commands came from (``sstp
#: redrive`` rebuilds the emulated PS from it).
EXPERIMENT_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

#: /hs/recorded (std_msgs/Header): a recorder started with ``--sync`` says how far the bag
#: holds the current test: ``stamp`` = the newest step stamp up to which it has taken both
#: /hs/command and /hs/measurement, ``frame_id`` = the test id (from /hs/experiment). In
#: lock-step the NS never runs more than ``recorder_window`` steps ahead of it, and the
#: launchers wait for the last step before closing a bag (docs/recording.md). Keep-last 1:
#: only the newest progress matters.
RECORDED_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.VOLATILE,
)
#: Lock-step steps the NS may run ahead of a syncing recorder. Small enough that what is in
#: flight to the recorder (2 samples a step) fits every queue on the way: its reader
#: histories (1000), Fast DDS's shared-memory port (512 descriptors) and a UDP socket buffer;
#: large enough that a recorder which keeps up never holds a step.
RECORDER_WINDOW_STEPS = 128

#: Before a test's first sample, the writer of each HS stream (the NS's commands, the PS's
#: measurements) waits, at most this long, until it has matched as many readers as its
#: launcher expects (``hs_readers``: the loop's other end, a recorder, a live view). A
#: reader matches a writer on its own side first, and a launcher sees only that side (the
#: recorder's report), while a VOLATILE writer sends nothing to a reader it has not yet
#: discovered itself: a bag once lost a test's first 25 measurements that way. A reader that
#: never comes does not hold the test; the bag check reports what it lacks.
HS_READERS_WAIT_S = 3.0


def hs_readers(recorded: bool, live: bool) -> int:
    """The readers an HS stream's writer should have matched before its first sample."""
    return 1 + int(recorded) + int(live)


#: The campaign view (``docs/live.md``): the supervisor publishes, after each refit of the
#: protocol, the campaign state as JSON (std_msgs/String) and per discrepancy a PNG of its
#: surrogate (sensor_msgs/CompressedImage on SURROGATE_TOPIC_PREFIX + response name). Latched
#: like /hs/experiment, so a viewer that connects between tests sees the current state.
CAMPAIGN_TOPIC = "/sstp/campaign"
SURROGATE_TOPIC_PREFIX = "/sstp/surrogate/"
CAMPAIGN_QOS = EXPERIMENT_QOS


def project_topics() -> dict[str, str]:
    """Every topic this project's nodes publish (un-namespaced), with its type
    (``pkg/msg/Type``): what the live view advertises before a viewer can connect."""
    from sensor_msgs.msg import CompressedImage

    from sstp_ros.physics.responses import RESPONSE_NAMES

    types = {COMMAND_TOPIC: COMMAND_TYPE, MEASUREMENT_TOPIC: MEASUREMENT_TYPE,
             EXPERIMENT_TOPIC: EXPERIMENT_TYPE, RECORDED_TOPIC: RECORDED_TYPE,
             DIAGNOSTICS_TOPIC: DiagnosticArray, PS_SERVO_TOPIC: DiagnosticArray,
             CAMPAIGN_TOPIC: String,
             **{SURROGATE_TOPIC_PREFIX + name: CompressedImage for name in RESPONSE_NAMES}}
    return {topic: f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
            for topic, cls in types.items()}


def experiment_text(experiment: Mapping, **test: object) -> str:
    """The /hs/experiment payload: {"test": test id, Vp, Tp, time scale...,
    "experiment": the whole experiment config as JSON-able data}."""
    return yaml.safe_dump({"test": dict(test), "experiment": dict(experiment)},
                          sort_keys=False)


def parse_experiment_text(text: str) -> tuple[dict, dict]:
    """(test, experiment) from an /hs/experiment payload; ValueError if it is not one."""
    data = yaml.safe_load(text)
    if not isinstance(data, dict) or not {"test", "experiment"} <= set(data):
        raise ValueError(f"not an {EXPERIMENT_TOPIC} payload (needs 'test' and 'experiment')")
    return data["test"], data["experiment"]


# --- simulated time <-> builtin_interfaces/Time ----------------------------------------------
NS_PER_S = 1_000_000_000


def dt_to_ns(dt: float) -> int:
    """Time step in integer nanoseconds; refuse steps that are not whole nanoseconds.

    Stamps are built from integers (k * dt_ns) so the step index survives the round trip
    exactly; a dt that is not a whole number of nanoseconds would make k ambiguous.
    """
    dt_ns = round(dt * NS_PER_S)
    if dt_ns <= 0 or abs(dt_ns - dt * NS_PER_S) > 1e-3:
        raise ValueError(f"time step {dt!r} s is not a positive whole number of nanoseconds")
    return dt_ns


def stamp_from_ns(ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds (non-negative)."""
    if ns < 0:
        raise ValueError(f"negative stamp {ns} ns")
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def stamp_to_ns(stamp: Time) -> int:
    """Integer nanoseconds of a stamp (exact)."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def check_test_inputs(cfg, vp: float | None, tp: float | None) -> int:
    """Refuse a test (an ``ExperimentConfig`` and its pulse) before anything moves; return
    dt in ns. Messages name the bad key. Here rather than in the NS node, so a launcher
    checks without importing the physics (seconds of CPU before any node could start)."""
    from sstp_ros.config import check_test_point

    dt_ns = dt_to_ns(cfg.simulation.dt)
    check_test_point(cfg, vp, tp)
    return dt_ns


def step_stamp(k: int, dt_ns: int) -> Time:
    """Stamp of the command targeting step k (simulated time k * dt)."""
    return stamp_from_ns(k * dt_ns)


def stamp_step(stamp: Time, dt_ns: int) -> int:
    """Step index k of a stamp made by :func:`step_stamp`; refuse stamps between steps."""
    k, rem = divmod(stamp_to_ns(stamp), dt_ns)
    if rem:
        raise ValueError(f"stamp {stamp_to_ns(stamp)} ns is not a multiple of dt = {dt_ns} ns")
    return k


def cdr_stamp_ns(data: bytes) -> int:
    """The ``header.stamp`` of a serialised message that starts with a std_msgs/Header
    (JointState, DiagnosticArray), read straight from its CDR bytes: the 4-byte
    encapsulation header (byte 1: 1 = little endian), then int32 sec and uint32 nanosec."""
    sec, nanosec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return sec * NS_PER_S + nanosec


def stamp_to_seconds(stamp: Time) -> float:
    """Simulated time of a stamp in seconds (for display and physics, not for indexing)."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(t: float) -> Time:
    """Stamp for an arbitrary simulated time, rounded to the nanosecond."""
    return stamp_from_ns(round(t * NS_PER_S))


# --- JointState <-> numpy ---------------------------------------------------------------------
def as_double_array(values: np.ndarray | Sequence[float]) -> array.array:
    """array('d') for a JointState field; the generated setter takes it without per-item checks."""
    return array.array("d", np.ascontiguousarray(values, dtype=np.float64).tobytes())


def make_joint_state(
    names: Sequence[str],
    position: np.ndarray | Sequence[float],
    *,
    velocity: np.ndarray | Sequence[float] | None = None,
    effort: np.ndarray | Sequence[float] | None = None,
    stamp: Time | None = None,
) -> JointState:
    """A fresh JointState (command or measurement) from arrays."""
    msg = JointState()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = as_double_array(position)
    if velocity is not None:
        msg.velocity = as_double_array(velocity)
    if effort is not None:
        msg.effort = as_double_array(effort)
    return msg


def field_array(field: array.array) -> np.ndarray:
    """Zero-copy float64 view of a received JointState field (empty if the field is empty)."""
    return np.frombuffer(field, dtype=np.float64)


def joint_state_arrays(msg: JointState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position, velocity, effort) as zero-copy views; valid as long as ``msg`` lives."""
    return field_array(msg.position), field_array(msg.velocity), field_array(msg.effort)


class JointStateBuffer:
    """One preallocated JointState re-published every step, written through numpy views.

    On the real-time path this avoids building a message and its arrays per step: write into
    ``position``/``velocity``/``effort`` (views onto the message's own buffers), set the stamp,
    publish ``msg``.
    """

    def __init__(
        self, names: Sequence[str], *, velocity: bool = False, effort: bool = False
    ) -> None:
        m = len(names)
        self.msg = JointState()
        self.msg.name = list(names)
        self.msg.position = array.array("d", bytes(8 * m))
        self.msg.velocity = array.array("d", bytes(8 * m if velocity else 0))
        self.msg.effort = array.array("d", bytes(8 * m if effort else 0))
        self.position = np.frombuffer(self.msg.position, dtype=np.float64)
        self.velocity = np.frombuffer(self.msg.velocity, dtype=np.float64)
        self.effort = np.frombuffer(self.msg.effort, dtype=np.float64)

    def set_stamp(self, stamp: Time) -> None:
        """Copy a stamp field by field (keeps the message's own Time object)."""
        s = self.msg.header.stamp
        s.sec = stamp.sec
        s.nanosec = stamp.nanosec


# --- diagnostics ------------------------------------------------------------------------------
#: Levels as ints (the generated constants are one-byte ``bytes``; ints compare and sort).
OK = DiagnosticStatus.OK[0]
WARN = DiagnosticStatus.WARN[0]
ERROR = DiagnosticStatus.ERROR[0]
STALE = DiagnosticStatus.STALE[0]


def diagnostic_status(
    name: str,
    level: int,
    message: str,
    values: Mapping[str, object] | None = None,
    hardware_id: str = "",
) -> DiagnosticStatus:
    """One DiagnosticStatus; values are stringified (the message only carries strings)."""
    return DiagnosticStatus(
        level=bytes([level]),
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=str(v)) for k, v in (values or {}).items()],
    )


def diagnostic_array(statuses: Sequence[DiagnosticStatus], stamp: Time) -> DiagnosticArray:
    """A DiagnosticArray for /diagnostics; ``stamp`` is wall (ROS) time of the report."""
    arr = DiagnosticArray(status=list(statuses))
    arr.header.stamp = stamp
    return arr


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    """Key/values of a status as a dict (what consumers and tests read)."""
    return {kv.key: kv.value for kv in status.values}


def servo_values(values: Mapping[str, str]) -> dict[str, float | int]:
    """The ``servo_*`` figures of a PS status (``diagnostic_values``), as numbers."""
    out: dict[str, float | int] = {}
    for key, text in values.items():
        if key.startswith("servo_"):
            try:
                out[key] = int(text)
            except ValueError:
                out[key] = float(text)
    return out


def diagnostic_level(status: DiagnosticStatus) -> int:
    """The level as an int (the message field is a one-byte ``bytes``)."""
    level = status.level
    return level[0] if isinstance(level, bytes | bytearray) else int(level)


# --- process readiness ------------------------------------------------------------------------
READY_PREFIX = "SSTP-READY"


def ready_line(node_name: str) -> str:
    """The line a node process prints (and flushes) on stdout once it is spinning."""
    return f"{READY_PREFIX} {node_name}"


MATCHED_PREFIX = "SSTP-MATCHED"


def matched_line(values: dict[str, int]) -> str:
    """The line a listener (recorder, live view) prints when its readers' matched writers
    change: ``{"matched T": n, ...}``, as on its /diagnostics status."""
    return f"{MATCHED_PREFIX} {json.dumps(values, sort_keys=True)}"


def last_matched(log: str) -> dict[str, int]:
    """The newest complete ``matched_line`` in a node process's log ({} if none yet)."""
    complete = log[:log.rfind("\n") + 1]  # not a line still being written
    at = complete.rfind(MATCHED_PREFIX + " ")
    if at < 0:
        return {}
    return json.loads(complete[at + len(MATCHED_PREFIX) + 1:].split("\n", 1)[0])
