"""Bad configuration and parameters: a clear error naming the key, exit 2, nothing started.

"Nothing started" is checked by the launchers' own evidence: ``sstp hs-test --pid-file``
writes its PID file as soon as the first node process starts, ``sstp campaign`` writes
``<out>/pids.json`` and ``<out>/logs/`` likewise; none of them may exist after a refusal.
Bad *commands* sent straight to the PS are test/test_ps_node.py::BAD_COMMANDS.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from reliability_util import ROOT, TP, VP, experiment, sstp

BAD_EXPERIMENTS = {
    # case: (how to break the experiment YAML, text stderr must contain)
    "malformed_yaml": (lambda p: p.write_text("simulation: {dt: 0.001\nbounds: [\n"),
                       "malformed YAML"),
    "unknown_key": (lambda p: _edit(p, "simulation", time_step=0.001), "simulation.time_step"),
    "wrong_type": (lambda p: _edit(p, "simulation", dt="fast"), "simulation.dt"),
    "dt_zero": (lambda p: _edit(p, "simulation", dt=0.0), "simulation.dt"),
    "dt_negative": (lambda p: _edit(p, "simulation", dt=-0.001), "simulation.dt"),
    "bounds_reversed": (lambda p: _edit(p, "bounds", vp=[0.6, 0.2]), "bounds"),
}
BAD_TEST_ARGS = {  # hs-test parameters outside the model's bounds
    "vp_above": (["--vp", "0.9", "--tp", str(TP)], "vp"),
    "vp_below": (["--vp", "0.01", "--tp", str(TP)], "vp"),
    "tp_above": (["--vp", str(VP), "--tp", "5.0"], "tp"),
    "tp_missing": (["--vp", str(VP)], "tp"),
    "watchdog_zero": (["--vp", str(VP), "--tp", str(TP), "--watchdog-timeout", "0"],
                      "watchdog-timeout"),
}


def _edit(path: Path, section: str, **update: object) -> None:
    data = yaml.safe_load(path.read_text())
    data[section] = {**data[section], **update}
    path.write_text(yaml.safe_dump(data))


def _run(env: dict, *args: str) -> tuple[int, str]:
    proc = sstp(env, *args)
    _, err = proc.communicate(timeout=90)
    return proc.returncode, err


@pytest.fixture
def plain_env(ros_env_vars):
    return dict(ros_env_vars)


@pytest.mark.parametrize("case", list(BAD_EXPERIMENTS))
def test_hs_test_bad_experiment_exits_2_naming_it(plain_env, tmp_path, case):
    breaker, text = BAD_EXPERIMENTS[case]
    cfg = experiment(tmp_path)
    breaker(cfg)
    pid_file = tmp_path / "pids.json"
    rc, err = _run(plain_env, "hs-test", "--config", str(cfg), "--vp", str(VP), "--tp", str(TP),
                   "--pid-file", str(pid_file))
    assert rc == 2, err
    assert text in err and str(cfg.name) in err, err
    assert not pid_file.exists()


@pytest.mark.parametrize("case", list(BAD_TEST_ARGS))
def test_hs_test_bad_parameter_exits_2_naming_it(plain_env, tmp_path, case):
    args, key = BAD_TEST_ARGS[case]
    pid_file = tmp_path / "pids.json"
    rc, err = _run(plain_env, "hs-test", "--pid-file", str(pid_file), *args)
    assert rc == 2, err
    assert key in err, err
    assert not pid_file.exists()


def _campaign_file(tmp_path: Path, **protocol: object) -> Path:
    camp = yaml.safe_load((ROOT / "config/verification2.yaml").read_text())
    camp["experiment"] = "experiment.yaml"
    camp["protocol"].update(protocol)
    path = tmp_path / "campaign.yaml"
    path.write_text(yaml.safe_dump(camp))
    return path


BAD_CAMPAIGNS = {
    "unknown_key": ({"max_test": 5}, "protocol.max_test"),
    "wrong_type": ({"max_tests": "many"}, "protocol.max_tests"),
    "out_of_range": ({"n_init": 1}, "protocol.n_init"),
    "bad_objective": ({"objectives": ["peak_v"]}, "protocol.objectives"),
    "budget_below_design": ({"max_tests": 6}, "protocol.max_tests = 6"),
    "unknown_design": ({"design": "lhs"}, "protocol.design"),
    "negative_resolution": ({"resolution": -0.1}, "protocol.resolution"),
    "negative_polish": ({"polish_every": -1}, "protocol.polish_every"),
}


@pytest.mark.parametrize("case", [*BAD_CAMPAIGNS, *(f"experiment:{k}" for k in BAD_EXPERIMENTS)])
def test_campaign_bad_config_exits_2_and_starts_nothing(plain_env, tmp_path, case):
    cfg = experiment(tmp_path)
    if case.startswith("experiment:"):
        breaker, text = BAD_EXPERIMENTS[case.split(":", 1)[1]]
        breaker(cfg)
        path = _campaign_file(tmp_path)
    else:
        protocol, text = BAD_CAMPAIGNS[case]
        path = _campaign_file(tmp_path, **protocol)
    out = tmp_path / "out"
    rc, err = _run(plain_env, "campaign", "--config", str(path), "--out", str(out))
    assert rc == 2, err
    assert text in err, err
    assert not (out / "pids.json").exists() and not (out / "logs").exists()
    assert not (out / "campaign.json").exists()


def test_campaign_bad_retry_setting_names_the_key(plain_env, tmp_path):
    experiment(tmp_path)
    path = _campaign_file(tmp_path)
    data = yaml.safe_load(path.read_text())
    data["hs"]["max_retries"] = -1
    path.write_text(yaml.safe_dump(data))
    rc, err = _run(plain_env, "campaign", "--config", str(path), "--out", str(tmp_path / "o"))
    assert rc == 2 and "hs.max_retries" in err, err
