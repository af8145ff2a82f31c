"""The RTHS benchmark as a config (config/rths_benchmark.yaml): the stiffness matrix in the
structure schema, the partition NS + PS = the reference structure, its records (read by name
and sha256; none needed here), and one benchmark test offline on a pulse with J2, J4, delay."""

import hashlib
import json
from dataclasses import replace

import numpy as np
import pytest
import yaml
from scipy.io import savemat
from test_hs_dds import RELAXED, hs_test

from sstp_ros.cli import main
from sstp_ros.core import contract as c
from sstp_ros.core.config import ConfigError, load_experiment
from sstp_ros.physics.emulator import EmulatedPS
from sstp_ros.physics.rths_criteria import reference_response
from sstp_ros.physics.servo_hydraulic import HydraulicParams, plant_parameters, transfer_function
from sstp_ros.physics.simulate import ground_motion, run_hybrid, simulate
from sstp_ros.physics.specimens.builtin import LinearElastic
from sstp_ros.physics.structure import Structure
from sstp_ros.physics.substructure import NumericalSubstructure
from sstp_ros.records import bag
from sstp_ros.report.bag_report import report
from support.rths import BENCHMARK, benchmark_data, write_config

K_REF = 1e7 * np.array([[2.6055, -2.3134, 0.5937], [-2.3134, 3.2561, -1.4420],
                        [0.5937, -1.4420, 0.9267]])  # AMB_L_1_vRTHS.m
KE = 1.19e6


def test_the_benchmark_partition_is_the_reference_structure():
    """The config's NS plus what the PS measures (me, ce; the specimen's ke and each plant's
    draw dk) is the benchmark's reference: M, K_ref, 5 % in every mode, the ground on the
    whole mass; the AMB's start is the specimen-less load system's inverse."""
    cfg = load_experiment(BENCHMARK)
    s = Structure.from_config(cfg, n_tests=3)
    assert np.array_equal(s.linear_stiffness, K_REF)
    assert np.allclose(s.linear_mass, 1000 * np.eye(3), rtol=0, atol=1e-12)
    assert s.M[0, 0] == pytest.approx(1000 - 29.1) and s.C[0, 0] < s.linear_damping[0, 0]
    w, phi = s.modes()
    assert np.allclose(phi.T @ s.linear_damping @ phi, np.diag(2 * 0.05 * w), atol=1e-9)
    assert np.allclose(s.M @ s.iota, 1000 * np.ones(3), rtol=1e-14)
    draws = [p.dk for p in plant_parameters(cfg.actuator.servo_hydraulic, 3)]
    assert np.array_equal(s.k_ps_draw[:, 0], draws) and np.all(np.abs(draws) > 0)
    ideal = Structure.from_config(cfg, n_tests=3, ideal=True)  # its force: the spring alone
    assert np.array_equal(ideal.M, 1000 * np.eye(3)) and ideal.k_ps_draw is None
    load_system = replace(HydraulicParams.nominal(cfg.actuator.servo_hydraulic), me=0.0, ce=0.0)
    num, den = transfer_function(load_system, ke=1.0)
    assert cfg.compensation.amb_initial == pytest.approx((den[-4:] / num[0])[::-1], rel=1e-12)


def test_ns_and_an_ideal_ps_give_the_reference_structure_run_alone(tmp_path):
    """On a pulse, the HS with an ideal plant (a spring ke, and ke + dk against the NS that
    gave dk up) is the whole structure integrated alone to rounding, and the exact reference
    (lsim) to the integrator's error."""
    cfg, _ = write_config(tmp_path, benchmark_data())
    ag = ground_motion(cfg, 0.3, 0.4)
    dt = cfg.simulation.dt
    hs = simulate(cfg, 0.3, 0.4, record=True).history["du"][0, :, 0]
    whole = Structure.from_config(cfg, ideal=True)
    alone = replace(whole, K=whole.linear_stiffness, B=np.zeros((0, 3)), k_ps0=np.zeros(0),
                    actuator_ids=())
    ns = NumericalSubstructure(alone, "central_difference", dt, ag)
    u = [np.zeros(3)]
    while not ns.done:
        ns.next_command()
        ns.close_step(np.zeros((1, 0)))
        u.append(ns.state.u[0])
    x_alone = np.array(u)[:, 0]
    assert np.abs(x_alone).max() > 2e-3  # a test that moves
    assert np.abs(hs - x_alone).max() < 1e-9 * np.abs(x_alone).max()
    drawn = Structure.from_config(cfg)  # plant seed 0's dk, given up by the NS
    dk = float(drawn.k_ps_draw[0, 0])
    ns = NumericalSubstructure(replace(drawn, M=whole.M, C=whole.C, iota=whole.iota,
                                       ps_mass=None, ps_damping=None), "central_difference",
                               dt, ground_motion(cfg, 0.3, 0.4))
    ps = EmulatedPS(LinearElastic(np.array([KE + dk])), ("act1",), dt)
    with_draw = run_hybrid(ns, ps, record=True).history["du"][0, :, 0]
    assert np.abs(with_draw - x_alone).max() < 1e-9 * np.abs(x_alone).max()
    exact = reference_response(whole, ag.full(), dt)[0, :, 0]
    assert np.abs(hs - exact).max() < 5e-3 * np.abs(exact).max()


@pytest.mark.parametrize("mutate,key,fragment", [
    (lambda s: s.update(stiffness=[[1e7, 0.0], [0.0, 1e7]]), "structure.stiffness", "3 x 3"),
    (lambda s: s["stiffness"][2].pop(), "structure.stiffness", "3 x 3"),
    (lambda s: s["stiffness"][0].__setitem__(1, -2.0e7), "structure.stiffness", "symmetric"),
    (lambda s: s.update(springs=[{"dofs": ["ground", 0], "k": 1e6}]), "structure",
     "not both"),
])
def test_a_bad_stiffness_matrix_names_its_key(tmp_path, mutate, key, fragment):
    data = benchmark_data()
    mutate(data["structure"])
    with pytest.raises(ConfigError) as err:
        write_config(tmp_path, data)
    assert f"bench.yaml: key '{key}'" in str(err.value) and fragment in str(err.value)


def test_an_unstable_partition_names_its_key(tmp_path):
    """Positive definite only with the specimen's tangent added: without it (or with a
    negative one) the structure is refused, naming the matrix; a specimen heavier than the
    storey names the plant's me."""
    data = benchmark_data()
    data["structure"]["stiffness"][0][0] = 1.0e6  # K_ref - ke is not definite below ~2.1e7
    cfg, _ = write_config(tmp_path, data)
    with pytest.raises(ConfigError, match=r"^structure\.stiffness: not positive definite with "
                       r"the PS elements' initial tangents \[1190000\.0\] added"):
        Structure.from_config(cfg)
    data = benchmark_data(actuator={"servo_hydraulic": {"me": 1000.0}})
    cfg, _ = write_config(tmp_path, data)
    with pytest.raises(ConfigError, match=r"^actuator\.servo_hydraulic\.me: 1000\.0 kg"):
        Structure.from_config(cfg)


def test_a_benchmark_test_on_a_pulse_gives_j2_j4_and_the_delay(tmp_path, capsys):
    """`sstp simulate` of the benchmark config on a pulse: the lab test (a servo-hydraulic
    plant needs no --lab) with J2, J4 and the FEI delay beside the responses; AMB tracks the
    uncertain plant that an uncompensated test lags by ~25 ms."""
    _, path = write_config(tmp_path, benchmark_data())
    assert main(["simulate", "--config", str(path), "--vp", "0.3", "--tp", "1.0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["compensation"] == "amb" and out["steps"] == 3000
    assert 0 < out["J2_rms_pct"] < 5 and 0 < out["J4_pct"] < 5
    assert abs(out["FEI_delay_ms"]) < 1.0 and out["FEI_amplitude"] == pytest.approx(1, abs=0.05)
    assert main(["simulate", "--config", str(path), "--vp", "0.3", "--tp", "1.0", "--json",
                 "--no-compensation"]) == 0
    lagging = json.loads(capsys.readouterr().out)
    assert 15 < lagging["FEI_delay_ms"] < 35 and lagging["J2_rms_pct"] > 5 * out["J2_rms_pct"]


def test_records_are_read_by_name_and_sha256(tmp_path, monkeypatch, capsys):
    """A record in $SSTP_RECORDS, in the benchmark's .mat form (2 x N: time, m/s^2): read at
    the config's scale when its sha256 is the config's; a missing or another file is one line
    naming the file and PROVENANCE.md (exit 2)."""
    t = np.arange(0, 2.0, 0.01)
    accel = np.sin(2 * np.pi * 2.0 * t) * np.exp(-t)
    savemat(tmp_path / "Pulse.mat", {"PulseAccel": np.vstack([t, accel])})
    digest = hashlib.sha256((tmp_path / "Pulse.mat").read_bytes()).hexdigest()
    data = benchmark_data(duration=2.0)
    data["ground_motion"] = {"type": "record", "file": "Pulse.mat", "sha256": digest,
                             "scale": 0.5}
    config = tmp_path / "bench.yaml"
    config.write_text(yaml.safe_dump(data))
    monkeypatch.setenv("SSTP_RECORDS", str(tmp_path))
    ag = ground_motion(load_experiment(config)).full()[0]
    assert ag[::10][:t.size] == pytest.approx(0.5 * accel, abs=1e-12)
    assert main(["simulate", "--config", str(config), "--json"]) == 0  # no --vp/--tp
    assert "J4_pct" in json.loads(capsys.readouterr().out)
    data["ground_motion"]["sha256"] = "0" * 64
    config.write_text(yaml.safe_dump(data))
    assert main(["simulate", "--config", str(config)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"Pulse.mat: sha256 {digest} is not" in err
    assert "PROVENANCE.md" in err
    monkeypatch.setenv("SSTP_RECORDS", str(tmp_path / "empty"))
    assert main(["simulate", "--config", str(BENCHMARK)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "ElCentroAccelNoScaling.mat: ground-motion record not found" in err
    assert "PROVENANCE.md" in err


def test_late_targets_leave_the_amb_benchmark_as_in_lock_step(tmp_path):
    """The real-time path offline (``simulate_servo``) with 30 % of the NS's targets later than
    their step's time, by under a tick: each is answered as it arrives and the next is on
    time, so the AMB-compensated benchmark stays the lock-step test (J4 within 0.3 point) and
    keeps real time (no held tick). Answered at the next tick, every later target came late,
    the servo extrapolated 5 ms ahead, and J4 went to 27 % with 20 % late."""
    from sstp_ros.physics.simulate import simulate_servo

    cfg, _ = write_config(tmp_path, benchmark_data(3.0))
    lock_step = simulate(cfg, 0.3, 1.0, ideal=False, tracking=True).tracking["J4_pct"][0]
    late = (np.random.default_rng(1).random(3000) < 0.3).astype(int)
    res, counters = simulate_servo(cfg, 0.3, 1.0, latency_ticks=late)
    assert counters["servo_late_targets"] > 0.2 * res.steps
    assert counters["servo_held_ticks"] == 0 and counters["servo_ticks"] == res.steps
    assert abs(res.tracking["J4_pct"][0] - lock_step) < 0.3


@pytest.mark.ros
def test_a_benchmark_test_over_dds_in_real_time_records_its_plant(ros_env_vars, tmp_path):
    """``sstp hs-test --time-scale 1`` of the AMB-compensated benchmark (a 3 s pulse,
    uncertain plant 7, the stability guard on as in every real-time test): it completes
    with J2, J4 and the FEI delay in its result, tracking as offline (J2 under 5 %, |delay|
    under 1 ms), and its bag says which plant it ran through: the PS's status carries the
    plant's seed and draw, the recorded experiment the seed it came from, and its report
    the NS's tracking."""
    data = benchmark_data(3.0)
    data["actuator"]["servo_hydraulic"]["seed"] = 7
    cfg, path = write_config(tmp_path, data)
    drawn = plant_parameters(cfg.actuator.servo_hydraulic)[0]
    bag_dir = tmp_path / "bag"
    rc, out, err = hs_test(ros_env_vars, tmp_path, "--config", str(path), "--vp", "0.3",
                           "--tp", "1.0", "--time-scale", "1", "--record", str(bag_dir),
                           *RELAXED, nodes=frozenset({"ns", "ps", "recorder"}))
    assert rc == 0 and out["ok"], (out, err)
    assert out["steps"] == 3000 and out["compensation"] == "amb"
    assert 0 < out["J2_rms_pct"] < 5 and 0 < out["J4_pct"] < 5
    assert abs(out["FEI_delay_ms"]) < 1.0
    assert out["stability_guard"] == "on" and 0 < out["stability_max"] < 0.8
    assert out["ps_status"]["plant"] == "servo_hydraulic"
    assert out["ps_status"]["plant_seed"] == "7"
    assert float(out["ps_status"]["plant_dk"]) == pytest.approx(drawn.dk, rel=1e-12)
    assert out["bag_complete"] and out["bag_measurements"] == 3000
    recorded = [c.diagnostic_values(s) for _t, _l, _p, msg in
                bag.read_decoded(bag_dir, topics=[c.DIAGNOSTICS_TOPIC])
                for s in msg.status if s.name == c.PS_STATUS_NAME]
    active = [v for v in recorded if v.get("state") == "active"]
    assert active and all(v["plant_seed"] == "7" for v in active)
    experiment = [msg.data for _t, _l, _p, msg in
                  bag.read_decoded(bag_dir, topics=[c.EXPERIMENT_TOPIC])]
    assert len(experiment) == 1
    assert c.parse_experiment_text(experiment[0])[1]["actuator"]["servo_hydraulic"]["seed"] == 7
    # its report: the bag's command is AMB's output, so the tracking is the NS's own (target
    # against measured) and the command's is the plant's lag
    reported = report(bag_dir, tmp_path / "report")["tests"][0]
    assert reported["tracking"]["J2_rms_pct"] == pytest.approx(out["J2_rms_pct"], rel=1e-9)
    assert reported["tracking"]["J4_pct"] == pytest.approx(out["J4_pct"], rel=1e-9)
    assert 15 < reported["command_tracking"]["FEI_delay_ms"] < 35
