"""The PS's servo clock: one actuator set-point per servo tick from a stream of NS targets.

The NS sends one target per integration step (dt = N servo periods); the actuator needs a
set-point every servo period, and must keep moving when a target is late. This is the
event-driven predictor-corrector of the real-time hybrid-simulation literature:

- **predict**: while the next target has not arrived, the set-point is the Lagrange
  polynomial through the last ``order + 1`` targets, extrapolated (Nakashima & Masaoka 1999,
  3rd order; OpenFresco ``PredictorCorrector.c``, ``predictP1..P3``);
- **correct**: when a target arrives, the path to it is the Lagrange polynomial through the
  set-point *now* (so the path is C0), the new target at its time and ``order - 1`` older
  targets: OpenFresco's ``correctD1..D3``, which replace the node of the last target by the
  current command ``dspXi`` at ``xi`` (Schellenberg, PEER 2009/104, ch. 5);
- **slow down**: once the extrapolation horizon (servo time past the newest target) exceeds
  ``slowdown_after``, the servo clock's rate is ramped linearly to zero over
  ``slowdown_time`` (the AutoSlowDown chart of OpenFresco's RTActualTestModels; Mosqueda,
  Stojadinovic & Mahin's event-driven controller), so the actuator comes to rest before
  the extrapolation goes far; then **hold**. When targets come again the rate ramps back up
  over the same time (smooth resume).
- **never past the next step**: without the next step's target the clock may reach that
  step's time by prediction, never pass it; there it holds. A target that comes after its
  time was reached (the NS was late) is answered as soon as it arrives, between ticks, with
  the transducers read at its time (the actuator was there, on the predicted path); the
  prediction then includes it, plus the offset to where the actuator is, ramped out over one
  NS step (C0; Schellenberg's linear ramp). So a late NS costs one step of prediction, and
  the next target has the rest of its period again. (Answered at the next tick instead, at
  one tick per NS step every target after the first late one comes late, the extrapolation
  reaches the 5 ms slow-down horizon, and a cubic over 5 ms drives the RTHS benchmark's
  AMB-compensated test unstable: docs/rths.md.) A longer stall holds the actuator and runs
  the test behind the wall clock (event-driven); the actuator never jumps or reverses.
- a **hard timeout** (no target for ``timeout`` of wall time, the NS-lost rule): decelerate
  (the same ramp), hold, refuse further targets and report it (:attr:`timed_out`).

Every set-point is clamped to the stroke and to the velocity limit (a set-point rate in
wall time, what the actuator really does). Servo time is simulated time: a tick advances it
by ``period`` (= dt / N) at full rate; the wall period of a tick is ``period * time_scale``.

The measurement rule: the measurement of step k is what the transducers read when the servo
clock is at the step's time ``k * dt``. The clock never steps over a step's time: the tick
that would pass it ends on it (by correction when target k is known, else by prediction), and
that tick's reading is the step's (:class:`ServoLoop`).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from enum import IntEnum
from threading import Event

import numpy as np

from sstp_ros.core.config import ExperimentConfig
from sstp_ros.physics.actuator import ActuatorFault, ActuatorLimits

EPS = 1e-12  # servo-time comparisons [s]


class ServoState(IntEnum):
    CORRECT = 0  # moving toward a known target
    PREDICT = 1  # extrapolating past the newest target
    SLOWDOWN = 2  # extrapolating with the clock's rate ramping down
    HOLD = 3  # clock stopped: the set-point stays


@dataclass(frozen=True)
class ServoSettings:
    """Servo clock settings (times in seconds; see the module doc)."""

    period: float  # simulated time per tick [s]: the NS dt / ticks_per_step
    ticks_per_step: int  # N
    wall_period: float  # wall time per tick [s]: 1 / servo rate = period * time_scale
    velocity: float  # set-point rate limit [m/s] (wall time)
    stroke: float  # |set-point| limit [m]
    order: int = 3  # Lagrange order of prediction and correction
    slowdown_after: float = 0.005  # extrapolation horizon at full rate before slowing [s]
    slowdown_time: float = 0.005  # ramp of the clock's rate, down to rest and back up [s]
    timeout: float = 2.0  # wall time without a target before holding for good [s]; 0 = never

    @property
    def ramp_ticks(self) -> int:
        """Ticks of the rate ramp: ``slowdown_time``, shortened until its advance ((R - 1) / 2
        ticks at full rate) leaves the clock at rest by the next step's time."""
        ramp = max(1, round(self.slowdown_time / self.period))
        return min(ramp, 2 * self.ticks_per_step - 1)

    @property
    def slowdown_start(self) -> float:
        """Extrapolation at full rate before the ramp: ``slowdown_after``, earlier when the
        ramp would not end by the next step's time [s]. At one tick per step: one tick."""
        ramp_advance = (self.ramp_ticks - 1) / 2 * self.period
        return min(self.slowdown_after, self.ticks_per_step * self.period - ramp_advance)

    @property
    def max_horizon(self) -> float:
        """Farthest the extrapolation can reach: full rate, then the ramp to rest, and never
        past the next step's time [s]."""
        ramp = self.slowdown_start + (self.ramp_ticks + 1) * self.period / 2 + self.period
        return min(ramp, self.period * self.ticks_per_step)


def servo_settings(cfg: ExperimentConfig, time_scale: float, timeout: float = 2.0,
                   ) -> ServoSettings:
    """The servo of a real-time test (time_scale > 0) of this experiment; ValueError naming
    the keys when the NS step is not a whole number of servo periods."""
    if time_scale <= 0:
        raise ValueError(f"time_scale = {time_scale}: lock-step has no servo clock")
    sv, dt = cfg.servo, cfg.simulation.dt
    n_exact = dt * time_scale * sv.rate_hz
    n = round(n_exact)
    if n < 1 or abs(n_exact - n) > 1e-6 * max(1.0, n_exact):
        raise ValueError(f"simulation.dt * time_scale * servo.rate_hz = {dt} * {time_scale} * "
                         f"{sv.rate_hz} = {n_exact:.6g}: the NS step must be a whole number "
                         "(>= 1) of servo periods")
    act = cfg.actuator
    return ServoSettings(period=dt / n, ticks_per_step=n, wall_period=1.0 / sv.rate_hz,
                         velocity=act.velocity, stroke=act.stroke, order=sv.order,
                         slowdown_after=sv.slowdown_after, slowdown_time=sv.slowdown_time,
                         timeout=timeout)


def lagrange(xs: list[float], ys: list[np.ndarray], x: float) -> np.ndarray:
    """Value at x of the polynomial through (xs[i], ys[i]) (distinct xs)."""
    out = np.zeros_like(ys[0])
    for i, (xi, yi) in enumerate(zip(xs, ys, strict=True)):
        w = 1.0
        for j, xj in enumerate(xs):
            if j != i:
                w *= (x - xj) / (xi - xj)
        out = out + w * yi
    return out


class ServoClock:
    """Set-point generator of m actuators; :meth:`push` from any thread, :meth:`tick` from
    the servo thread (a deque hands targets over: append/popleft are atomic).

    Target i (counted from 1 since construction, the stamp order) belongs to servo time
    ``i * dt``; :meth:`tick` reports the step whose time it reached, so the PS keeps that
    tick's reading for the step's answer (module doc: the measurement rule).
    """

    def __init__(self, settings: ServoSettings, position: np.ndarray) -> None:
        self.s = settings
        self.dt = settings.period * settings.ticks_per_step
        self._dr = 1.0 / settings.ramp_ticks
        self._timeout_ticks = (round(settings.timeout / settings.wall_period)
                               if settings.timeout > 0 else 0)
        self._vstep = settings.velocity * settings.wall_period
        self._pending: deque[tuple[np.ndarray, object]] = deque()
        self._arrived = Event()  # set by push: wakes a servo thread waiting between ticks
        p0 = np.array(position, dtype=float)
        self.setpoint = p0.copy()
        self.time = 0.0  # servo time [s]
        self._rate = 0.0  # clock rate, 0..1 (at rest until the first target)
        self._targets: deque[tuple[float, np.ndarray]] = deque([(0.0, p0)],
                                                               maxlen=settings.order + 2)
        self._n = 0  # targets taken in
        self._reached = 0  # last step time the clock reached
        self._ahead: object = None  # tag of the taken target not reached yet
        self._path: tuple = ([0.0], [p0], None, 0.0, 0.0)  # nodes, offset ramp (see _path_at)
        self._silent = 0  # ticks since the last target was taken in
        self.timed_out = False
        self.state = ServoState.HOLD
        self.ticks = self.predicted = self.slowdown = self.held = self.late_targets = 0
        self.clamped = 0  # set-points limited by stroke or velocity
        self.max_horizon = 0.0  # [s] farthest extrapolation past the newest target

    # --- input -------------------------------------------------------------------------------
    def push(self, target: np.ndarray, tag: object = None) -> bool:
        """Queue the NS's next target; False (refused) once the hard timeout has held."""
        if self.timed_out:
            return False
        self._pending.append((np.array(target, dtype=float), tag))
        self._arrived.set()
        return True

    def wait_for_target(self, timeout: float) -> bool:
        """Block the servo thread up to ``timeout`` [s] until a target it would take now has
        arrived (True), so a late one is answered at once rather than at the next tick."""
        if self._ahead is not None or self.timed_out:
            time.sleep(timeout)
            return False
        self._arrived.clear()
        return bool(self._pending) or self._arrived.wait(timeout)

    def take(self) -> list[tuple[object, int]]:
        """Between ticks: take in arrived targets; the (tag, step) pairs to answer now (the
        late ones, whose step time the clock has reached)."""
        answers: list[tuple[object, int]] = []
        if not self.timed_out:
            self._take_pending(answers)
        return answers

    def _rebuild(self, ahead: bool) -> None:
        """The path from now: Lagrange through the set-point now (C0) and the targets behind
        it, plus the target ahead (correction) or not (prediction); ``order + 1`` nodes."""
        behind = [td for td in self._targets if td[0] < self.time - self.s.period / 2]
        keep = self.s.order - 1 if ahead else self.s.order
        nodes = (behind[len(behind) - keep:] if keep else []) + [(self.time, self.setpoint)]
        if ahead:
            nodes.append(self._targets[-1])
        self._set_path(nodes)

    def _rebuild_late(self) -> None:
        """After a late target: predict from the targets (the late one included, so its
        information is used), plus the offset to the set-point now, ramped to zero over one
        NS step (C0; Schellenberg's linear ramp)."""
        self._set_path(list(self._targets)[-(self.s.order + 1):])
        xs, ys, _, _, _ = self._path
        offset = self.setpoint - lagrange(xs, ys, self.time)
        self._path = (xs, ys, offset, self.time, self.time + self.dt)

    def _set_path(self, nodes: list[tuple[float, np.ndarray]]) -> None:
        self._path = ([t for t, _ in nodes], [d for _, d in nodes], None, 0.0, 0.0)

    def _path_at(self, x: float) -> np.ndarray:
        xs, ys, offset, x0, x1 = self._path
        value = lagrange(xs, ys, x)
        if offset is not None and x < x1:
            value = value + offset * ((x1 - x) / (x1 - x0))
        return value

    def _take_pending(self, answers: list[tuple[object, int]]) -> None:
        """Take in arrived targets. One whose time the clock has already reached (it came
        late) is answered at once, with the reading of that time; the next is the target
        ahead, toward which the path corrects."""
        while self._ahead is None and self._pending:
            target, tag = self._pending.popleft()
            self._n += 1
            self._targets.append((self._n * self.dt, target))
            self._silent = 0
            if self._n <= self._reached:
                self.late_targets += 1
                answers.append((tag, self._n))
                self._rebuild_late()
            else:
                self._ahead = tag
                self._rebuild(ahead=True)

    # --- one servo period --------------------------------------------------------------------
    def tick(self) -> tuple[int | None, list[tuple[object, int]]]:
        """Advance one servo period; the new set-point is :attr:`setpoint`.

        Returns ``(reached, answers)``: the step whose time the clock reached at this tick
        (read the transducers for it), and the (tag, step) pairs to answer now, each with the
        reading taken when its step was reached.
        """
        s = self.s
        answers = self.take()
        t_last = self._targets[-1][0]
        ahead = self._ahead is not None
        rate0 = self._rate
        if self._n:
            self._silent += 1
            if self._timeout_ticks and self._silent > self._timeout_ticks:
                self.timed_out = True
        if ahead and not self.timed_out:
            self._rate = min(1.0, self._rate + self._dr)
        elif self.timed_out or self.time - t_last >= s.slowdown_start - EPS:
            self._rate = max(0.0, self._rate - self._dr)
        x = min(self.time + self._rate * s.period, t_last + s.max_horizon)
        grid = (self._reached + 1) * self.dt
        reached = None
        if x >= grid - EPS:  # land on the step's time: the correction ends on the target
            x = grid
            self._reached = reached = self._reached + 1
        new = self._path_at(x)
        limited = np.clip(np.clip(new, -s.stroke, s.stroke),
                          self.setpoint - self._vstep, self.setpoint + self._vstep)
        if self._n:
            self._count(x - t_last, rate0, x == self.time, bool(np.any(limited != new)))
        self.time, self.setpoint = x, limited
        if ahead and reached == self._n:  # the target ahead is reached: measure, predict on
            answers.append((self._ahead, reached))
            self._ahead = None
            self._rebuild(ahead=False)
        return reached, answers

    def _count(self, horizon: float, rate0: float, still: bool, clamped: bool) -> None:
        self.ticks += 1
        self.clamped += clamped
        if (self._rate == 0.0 and rate0 == 0.0) or (still and self._rate == rate0):
            self.state = ServoState.HOLD
            self.held += 1
        elif self._rate < rate0:
            self.state = ServoState.SLOWDOWN
            self.slowdown += 1
        elif horizon > EPS:
            self.state = ServoState.PREDICT
            self.predicted += 1
        else:
            self.state = ServoState.CORRECT
        if horizon > self.max_horizon:
            self.max_horizon = horizon

    def counters(self) -> dict[str, float]:
        """The servo figures a test reports (docs/contract.md)."""
        return {
            "servo_rate_hz": 1.0 / self.s.wall_period,
            "servo_ticks": self.ticks,
            "servo_predicted_ticks": self.predicted,
            "servo_slowdown_ticks": self.slowdown,
            "servo_held_ticks": self.held,
            "servo_late_targets": self.late_targets,
            "servo_clamped_ticks": self.clamped,
            "servo_max_horizon_ms": self.max_horizon * 1e3,
        }


class ServoLoop:
    """One servo tick of a PS: clock -> set-point -> device -> transducers -> answers.

    The same body runs on the PS node's servo thread and in the offline simulator
    (``simulate.simulate_servo``). ``device`` has ``apply(setpoint)`` and ``read()``
    (``sstp_ros.hardware``); every reading is checked against the force limit.
    """

    def __init__(self, clock: ServoClock, device, limits: ActuatorLimits) -> None:
        self.clock, self.device, self.limits = clock, device, limits
        self._readings: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # reached, unanswered

    def tick(self) -> list[tuple[object, np.ndarray, np.ndarray]]:
        """Run one tick; returns the (tag, displacement, force) answers due now. Raises
        ActuatorFault when the load cell reads over the force limit (the caller holds).

        A step's reading is the transducers at the tick that landed on its time; a step
        reached by prediction keeps it until its (late) target comes."""
        clock = self.clock
        reached, answers = clock.tick()
        self.device.apply(clock.setpoint)
        disp, force = self.device.read()
        reason = self.limits.check_force(force)
        if reason:
            raise ActuatorFault(reason)
        if reached is not None:
            self._readings[reached] = (np.array(disp, dtype=float),
                                       np.array(force, dtype=float))
        return self._answers(answers)

    def take(self) -> list[tuple[object, np.ndarray, np.ndarray]]:
        """Between ticks: the answers of late targets that have arrived (ServoClock.take)."""
        return self._answers(self.clock.take())

    def _answers(self, answers: list[tuple[object, int]],
                 ) -> list[tuple[object, np.ndarray, np.ndarray]]:
        return [(tag, *self._readings.pop(step)) for tag, step in answers]
