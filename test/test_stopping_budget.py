"""Stopping within the budget, honestly (issue 22): the default rule stops before its default
budget on smooth 2-D and 3-D functions, a budget stop names the conditions that did not hold
(engine, campaign.json, summary.md, the per-test line, the JSON summary), and the noise-aware
climb does not chase pure noise."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from sstp_ros.campaign import run_offline
from sstp_ros.protocol import run_protocol
from sstp_ros.protocol.sstp import unmet_conditions


def smooth_bump(d):
    """One broad Gaussian hill (width 0.3 of the unit box) off the centre, on a small base."""
    def f(x):
        return np.array([0.2 + np.exp(-np.sum((np.asarray(x) - 0.37) ** 2) / (2 * 0.3**2))])
    return f, np.array([[0.0, 1.0]] * d)


@pytest.mark.parametrize("d", [2, 3])
def test_default_rule_stops_before_its_default_budget_on_a_smooth_function(d):
    f, box = smooth_bump(d)
    res = run_protocol(f, box, seed=0)  # every setting the engine's default
    assert res.stop_reason == "criterion", res.unmet()
    assert len(res.X) < 40 and res.unmet() == []
    assert abs(res.Y[:, 0].max() - 1.2) < 0.01 * 1.0  # and it found the top, within 1 %
    # where only the floor of tests was missing, those tests explored (not EI, not polish);
    # in 2-D the evidence holds before the floor of 25 tests, in 3-D (floor 30) it does not
    floor = [h["step"] for h in res.history
             if [u["condition"] for u in h["unmet"]] == ["min_tests"]]
    assert set(floor) <= {"explore"} and (len(floor) > 0) == (d == 2), floor


def test_budget_stop_names_every_condition_that_did_not_hold():
    f, box = smooth_bump(2)
    res = run_protocol(f, box, seed=0, max_tests=12, n_candidates=512)
    assert res.stop_reason == "budget"
    last = res.history[-1]
    unmet = res.unmet()
    assert unmet == unmet_conditions(last) and unmet
    names = {u["condition"] for u in unmet}
    # exactly the conditions recorded as not held, with the recorded value and limit
    assert names == {k for k, ok in last["evidence"].items() if not ok}
    by = {u["condition"]: u for u in unmet}
    assert by["min_tests"] == {"condition": "min_tests", "value": 12.0, "holds": ">=",
                               "limit": 25.0}
    if "fill" in by:
        assert by["fill"]["value"] == last["fill_distance"] > by["fill"]["limit"] == 0.3


@pytest.fixture
def budget_campaign(tmp_path):
    """Verification #2 on a 6 s record with a budget of 9 tests: min_tests 9 and patience 2
    cannot both hold by then, so the budget ends it."""
    exp = yaml.safe_load(Path("config/structure_2dof.yaml").read_text())
    exp["simulation"]["duration"] = 6.0
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(exp))
    camp = yaml.safe_load(Path("config/verification2.yaml").read_text())
    camp["experiment"] = "exp.yaml"
    camp["protocol"].update(max_tests=9, min_tests=9, n_candidates=512)
    camp["report"] = {"mc_grid": 5, "figures": False}
    path = tmp_path / "campaign.yaml"
    path.write_text(yaml.safe_dump(camp))
    return path


def test_campaign_stopped_by_its_budget_says_what_was_missing(budget_campaign, tmp_path):
    lines = []
    summary = run_offline(budget_campaign, tmp_path / "c", mc_cache=tmp_path / "cache",
                          progress=lines.append)
    assert summary["stop_reason"] == "budget" and summary["n_tests"] == 9
    unmet = summary["unmet_conditions"]
    assert unmet and all({"condition", "value", "holds", "limit"} <= set(u) for u in unmet)
    json.dumps(summary)  # the campaign's JSON output carries them
    saved = json.loads((tmp_path / "c" / "campaign.json").read_text())
    assert saved["stop_reason"] == "budget" and saved["unmet_conditions"] == unmet
    assert saved["history"][-1]["unmet"] == unmet
    assert len(lines) == 9 and all("stop_reason" not in line for line in lines[:-1])
    assert "stop_reason: budget; not held: " in lines[-1]
    md = (tmp_path / "c" / "summary.md").read_text()
    assert "stop_reason: budget" in md and "not held: " in md
    for u in unmet:  # every missing condition, with its value and limit, in both
        text = f"{u['condition']} {u['value']:.3g} (needs {u['holds']} {u['limit']:.3g})"
        assert text in lines[-1] and text in md


def flat_plus_noise(x):
    """A flat response measured with 3 % noise (3 tol; seeded by the point, like a lab that
    repeats)."""
    seed = np.frombuffer(np.asarray(x, dtype=float).tobytes(), dtype=np.uint32)
    return np.array([1.0 + 0.03 * np.random.default_rng(seed).standard_normal()])


def test_noise_aware_climb_does_not_chase_pure_noise():
    box = np.array([[0.0, 1.0], [0.0, 1.0]])
    # noisy data: the global Kriging estimates its nugget too (docs/protocol.md), or its
    # leave-one-out check fails on an interpolated noise
    res = run_protocol(flat_plus_noise, box, seed=0, kriging={"nugget": "estimate"})
    assert res.stop_reason == "criterion", res.unmet()
    assert len(res.X) < 40
    climbs = [h for h in res.history if h["step"] == "climb"]
    assert len(climbs) <= 5  # 4 of its 20 decisions on seed 0: a few, not one per noisy bump
    # the climb's threshold came from the estimated noise, not from tol alone
    assert max(max(h["climb_tol"]) for h in res.history) > res.history[-1]["limits"]["tol"]
