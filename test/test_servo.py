"""The servo clock (sstp_ros.physics.servo): prediction, correction, slow-down, hold, timeout."""

import numpy as np
import pytest

from sstp_ros.core.config import load_experiment
from sstp_ros.physics.servo import ServoClock, ServoSettings, ServoState, servo_settings

PERIOD = 1e-3


def settings(n=5, order=3, **kw):
    base = dict(period=PERIOD, ticks_per_step=n, wall_period=PERIOD, velocity=2.0,
                stroke=0.25, order=order, slowdown_after=0.005, slowdown_time=0.005,
                timeout=2.0)
    base.update(kw)
    return ServoSettings(**base)


def run(clock, targets, delay_ticks=1, stop_after=None, ticks=None, stall=()):
    """Drive the clock as the NS does: target k+1 is pushed `delay_ticks` ticks after step k
    was answered (the round trip); none after `stop_after` targets, none during `stall`
    (a range of ticks). Returns per tick (servo time, set-point, state) and the answered
    tags in order."""
    out, answered, sent, due = [], [], 0, 0
    n_max = min(len(targets), stop_after or len(targets))
    for tick in range(ticks or 10 * len(targets)):
        if sent < n_max and sent == len(answered) and tick >= due and tick not in stall:
            clock.push(targets[sent], sent + 1)
            sent += 1
        _, answers = clock.tick()
        out.append((clock.time, clock.setpoint.copy(), clock.state))
        for tag, _step in answers:
            answered.append(tag)
            due = tick + 1 + delay_ticks
    return out, answered


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("degree", [0, 1, 2, 3, 4])
def test_prediction_and_correction_exact_for_polynomials_up_to_order(order, degree):
    """Targets on a polynomial of degree <= order: every set-point (predicted or corrected,
    slowed down or not) lies on it; of a higher degree, the prediction misses it."""
    coef = np.array([0.004, -0.03, 0.02, -0.01, 0.05])[: degree + 1]

    def p(t):
        return np.array([np.polyval(coef[::-1], t)])

    dt = 5 * PERIOD
    clock = ServoClock(settings(order=order), p(0.0))
    targets = [p(k * dt) for k in range(1, 40)]
    out, _ = run(clock, targets, delay_ticks=2, stop_after=30, ticks=400)
    # from the (order+1)-th target on, all nodes lie on p
    errors = [abs(sp[0] - p(t)[0]) for t, sp, _ in out if t > (order + 1) * dt]
    states = {st for *_, st in out[20:]}
    assert {ServoState.PREDICT, ServoState.CORRECT, ServoState.SLOWDOWN} <= states
    if degree <= order:
        assert max(errors) < 1e-12
    else:
        assert max(errors) > 1e-10  # far above the exact case's rounding


def test_missing_target_slows_down_then_holds_within_velocity_limit():
    v = 0.4
    s = settings(n=10, velocity=v, slowdown_after=0.004, slowdown_time=0.006)
    dt = 10 * PERIOD
    clock = ServoClock(s, np.zeros(1))
    # a ramp at 0.3 m/s (below the limit), then the NS stops
    targets = [np.array([0.3 * k * dt]) for k in range(1, 200)]
    out, _ = run(clock, targets, delay_ticks=2, stop_after=20, ticks=300)
    sp = np.array([o[1][0] for o in out])
    states = [o[2] for o in out]
    assert np.max(np.abs(np.diff(sp))) <= v * PERIOD * (1 + 1e-12)
    last = max(i for i, st in enumerate(states) if st == ServoState.CORRECT)
    after = states[last + 1:]
    first_slow, first_hold = after.index(ServoState.SLOWDOWN), after.index(ServoState.HOLD)
    assert set(after[:first_slow]) == {ServoState.PREDICT}
    assert set(after[first_slow:first_hold]) == {ServoState.SLOWDOWN}
    assert set(after[first_hold:]) == {ServoState.HOLD}
    # the extrapolation stopped short of the next step's time, and at rest
    assert clock.max_horizon <= s.max_horizon + 1e-12 < dt
    assert sp[-1] == sp[-2]
    # the deceleration is gradual: the set-point rate falls over the ramp, not at once
    i0 = last + 1 + first_slow
    rates = np.abs(np.diff(sp))[i0 - 1:i0 + s.ramp_ticks - 1]
    assert np.all(np.diff(rates) <= 1e-15) and rates[0] > 4 * rates[-1]


@pytest.mark.parametrize("n", [1, 2, 3, 5, 10, 40])
def test_the_clock_never_passes_the_next_step_without_its_target(n):
    """Whatever N and the slow-down settings, an NS that stops leaves the clock at rest by
    the next step's time: the ramp is fitted inside the step (at N = 1: one tick predicted,
    then hold), so a late NS costs at most that step's prediction."""
    s = settings(n=n, slowdown_after=0.005, slowdown_time=0.005)
    dt = n * PERIOD
    clock = ServoClock(s, np.zeros(1))
    targets = [np.array([0.01 * np.sin(2 * np.pi * 2 * k * dt)]) for k in range(1, 100)]
    out, answered = run(clock, targets, delay_ticks=0, stop_after=30, ticks=40 * n + 200)
    assert answered == list(range(1, 31))
    assert 30 * dt - 1e-12 <= clock.time <= 31 * dt + 1e-12
    assert clock.max_horizon <= dt + 1e-12
    assert clock.state == ServoState.HOLD and out[-1][1][0] == out[-2][1][0]


def test_resume_after_hold_is_c0_and_answers_every_target():
    clock = ServoClock(settings(n=2), np.zeros(1))
    targets = [np.array([0.01 * np.sin(2 * np.pi * k * 2 * PERIOD)]) for k in range(1, 300)]
    out, answered = run(clock, targets, delay_ticks=0, ticks=1200, stall=range(100, 160))
    sp = np.array([o[1][0] for o in out])
    states = [o[2] for o in out]
    assert ServoState.HOLD in states
    assert answered == list(range(1, len(targets) + 1))  # each once, in order
    # C0 everywhere, the resume included: no step larger than the path's own pace
    nominal = np.max(np.abs(np.diff(sp[:90])))
    assert np.max(np.abs(np.diff(sp))) <= 1.05 * nominal
    i = states.index(ServoState.HOLD)
    held = sp[i]
    resume = i + states[i:].index(ServoState.CORRECT)
    assert abs(sp[resume] - held) <= 0.3 * nominal  # leaves the hold slowly (ramped rate)


def test_late_target_is_answered_with_the_reading_at_its_time():
    """N = 1 and the NS one tick late: the clock predicted through the step's time; the
    late target is answered at once (its step was reached), nothing holds."""
    clock = ServoClock(settings(n=1), np.zeros(1))
    targets = [np.array([0.1 * k * PERIOD]) for k in range(1, 60)]
    out, answered = run(clock, targets, delay_ticks=1, ticks=200)
    assert answered == list(range(1, len(targets) + 1))
    assert clock.late_targets > 0 and clock.predicted > 0


def test_hard_timeout_decelerates_holds_and_refuses_targets():
    s = settings(n=1, timeout=0.02, slowdown_after=1.0)  # timeout before any slow-down
    clock = ServoClock(s, np.zeros(1))
    targets = [np.array([0.2 * k * PERIOD]) for k in range(1, 100)]
    out, _ = run(clock, targets, delay_ticks=0, stop_after=10, ticks=80)
    assert clock.timed_out
    states = [o[2] for o in out]
    assert states[-1] == ServoState.HOLD and ServoState.SLOWDOWN in states
    assert out[-1][1][0] == out[-2][1][0]
    assert not clock.push(np.array([0.0]), 99)


def test_stroke_clamps_predicted_setpoints():
    clock = ServoClock(settings(n=1, stroke=0.0105, velocity=10.0), np.zeros(1))
    targets = [np.array([0.001 * k]) for k in range(1, 11)]  # 1 m/s toward the stroke
    run(clock, targets, delay_ticks=0, ticks=40)
    assert abs(clock.setpoint[0]) <= 0.0105 and clock.clamped > 0


def test_servo_settings_from_config_checks_the_step_is_whole_periods():
    cfg = load_experiment()
    s = servo_settings(cfg, 1.0)
    assert s.ticks_per_step == 1 and s.period == pytest.approx(1e-3)
    assert servo_settings(cfg, 2.0).ticks_per_step == 2
    with pytest.raises(ValueError, match="servo.rate_hz"):
        servo_settings(cfg, 1.5 + 1e-3)


# --- the offline real-time simulator: servo clock + emulated lab per tick ---------------------
def test_offline_servo_run_without_stall_is_the_ideal_hs_bit_for_bit():
    from sstp_ros.physics.simulate import simulate, simulate_servo

    cfg = load_experiment()
    ideal = simulate(cfg, 0.607, 2.43, "hs").responses
    res, counters = simulate_servo(cfg, 0.607, 2.43, ideal=True)
    assert {k: float(v[0]) for k, v in res.responses.items()} == {
        k: float(v[0]) for k, v in ideal.items()}
    assert counters["servo_held_ticks"] == counters["servo_predicted_ticks"] == 0


def test_offline_servo_run_through_a_60_ms_stall_predicts_holds_and_stays_within_1pct():
    from sstp_ros.physics.simulate import simulate, simulate_servo

    cfg = load_experiment()
    ideal = simulate(cfg, 0.607, 2.43, "hs").responses
    res, counters = simulate_servo(cfg, 0.607, 2.43, ideal=True, stalls=((5000, 60),))
    assert counters["servo_predicted_ticks"] > 0 and counters["servo_held_ticks"] > 0
    for key, value in ideal.items():
        assert abs(res.responses[key][0] / value[0] - 1) < 0.01, key


def test_actuator_delay_is_wall_time_j1_halves_in_a_test_slowed_2x():
    from sstp_ros.physics.simulate import simulate_servo

    cfg = load_experiment("config/actuator_delay20.yaml")
    j1 = {ts: simulate_servo(cfg, 0.44, 2.2, time_scale=ts, compensation=False)[0]
          .tracking["J1_delay_ms"][0] for ts in (1.0, 2.0)}
    assert j1[1.0] == pytest.approx(20.0, abs=1.0)
    assert j1[2.0] == pytest.approx(j1[1.0] / 2, abs=1.0)


def test_offline_servo_run_with_every_target_late_keeps_real_time_and_the_ideal():
    """N = 1 and every target later than its step's time (by less than a tick): each is
    answered as it arrives, so the next is on time again. No tick holds (the test keeps real
    time), each late target enters the prediction, and the test is the ideal one. (Answered
    at the next tick instead, every later target came late and the horizon ran away.)"""
    from sstp_ros.physics.simulate import simulate, simulate_servo

    cfg = load_experiment()
    ideal = simulate(cfg, 0.607, 2.43, "hs").responses
    res, counters = simulate_servo(cfg, 0.607, 2.43, ideal=True, latency_ticks=1)
    assert counters["servo_late_targets"] >= res.steps - 1
    assert counters["servo_ticks"] == res.steps and counters["servo_held_ticks"] == 0
    assert counters["servo_max_horizon_ms"] <= 1.0 + 1e-9
    for key, value in ideal.items():
        assert abs(res.responses[key][0] / value[0] - 1) < 1e-3, key


def test_hs_test_refuses_a_step_that_is_not_whole_servo_periods_before_starting():
    from sstp_ros.launch.options import HSTestOptions, check_options

    cfg = load_experiment()
    check_options(cfg, HSTestOptions(vp=0.44, tp=2.2, time_scale=2.0))
    with pytest.raises(ValueError, match="servo.rate_hz"):
        check_options(cfg, HSTestOptions(vp=0.44, tp=2.2, time_scale=1.5))
    check_options(cfg, HSTestOptions(vp=0.44, tp=2.2, time_scale=1.5, ps="external"))
