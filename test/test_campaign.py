"""The offline campaign: persisted after every test, resumable with identical decisions."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from sstp_ros.campaign import (
    Campaign,
    IncompleteRecord,
    load_campaign,
    noise_seed,
    offline_hs_runner,
)
from sstp_ros.config import ConfigError
from sstp_ros.report.campaign_figures import write_campaign_report
from sstp_ros.report.mc_map import compute_mc_map


def _small(tmp_path: Path, config: str, max_tests: int, duration: float = 6.0,
           **protocol) -> Path:
    """A verification campaign on a short record with a small budget: the same code, fast."""
    exp = yaml.safe_load(Path("config/structure_2dof.yaml").read_text())
    exp["simulation"]["duration"] = duration
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(exp))
    camp = yaml.safe_load(Path(config).read_text())
    camp["experiment"] = "exp.yaml"
    camp["protocol"].update(max_tests=max_tests, min_tests=max_tests, n_candidates=512,
                            **protocol)
    path = tmp_path / "campaign.yaml"
    path.write_text(yaml.safe_dump(camp))
    return path


@pytest.fixture
def small_campaign(tmp_path):
    """Verification #2, 9 tests."""
    return _small(tmp_path, "config/verification2.yaml", 9, duration=2.0)


@pytest.fixture(params=["2d", "3d"])
def resumable_campaign(request, tmp_path):
    """Verification #2 (9 tests), and the 3-D SSTP over (Vp, Tp, gamma_p) on a 3 s record,
    delta_du alone (8 tests, 6 of them the initial design)."""
    if request.param == "2d":
        return _small(tmp_path, "config/verification2.yaml", 9, duration=2.0)
    return _small(tmp_path, "config/verification3d.yaml", 8, duration=3.0, n_init=6,
                  objectives=["peak_du"])


class Crash(RuntimeError):
    pass


def test_resumed_campaign_equals_uninterrupted(resumable_campaign, tmp_path):
    """Stopped by a crash at test 6 (2-D: in the initial design; 3-D: after the first
    refit), then resumed: the same decisions, the same points (gamma_p too), no HS test
    repeated."""
    ccfg, ecfg = load_campaign(resumable_campaign)
    cut = 6 if len(ecfg.bounds.parameters) == 2 else 7
    whole = Campaign(ccfg, ecfg, tmp_path / "whole", offline_hs_runner(ecfg, ccfg.hs.ideal))
    whole.run()

    runs = []
    real = offline_hs_runner(ecfg, ccfg.hs.ideal)

    def crashing(test_id, point, seed):
        if test_id == cut:
            raise Crash
        runs.append(test_id)
        return real(test_id, point, seed)

    with pytest.raises(Crash):
        Campaign(ccfg, ecfg, tmp_path / "cut", crashing).run()
    saved = json.loads((tmp_path / "cut" / "campaign.json").read_text())
    assert [t["id"] for t in saved["tests"]] == list(range(cut))  # nothing recorded was lost

    def counting(test_id, point, seed):
        runs.append(test_id)
        return real(test_id, point, seed)

    resumed = Campaign(ccfg, ecfg, tmp_path / "cut", counting, resume=True)
    resumed.run()
    assert runs == list(range(len(whole.tests)))  # no finished HS test repeated
    np.testing.assert_array_equal(resumed.sstp.X, whole.sstp.X)
    assert resumed.sstp.X.shape[1] == len(ecfg.bounds.parameters)
    assert [t["hs"] for t in resumed.tests] == [t["hs"] for t in whole.tests]
    assert json.dumps(resumed.sstp.history) == json.dumps(whole.sstp.history)  # decisions
    if len(ecfg.bounds.parameters) == 3:  # its report: a 3 x 3 x 3 MC grid, slices
        summary = write_campaign_report(resumed, compute_mc_map(ecfg, 3, workers=1))
        assert set(summary["mc_maxima"]["energy"]) >= {"vp", "tp", "gamma_p", "found_over_mc"}
        assert all(1.5 <= t["gamma_p"] <= 2.7 for t in resumed.tests)
        names = sorted(Path(f).name for f in summary["figures"])
        assert names == ["figure5_convergence.png", "figure6_peak_du_slices.png",
                         "figure9_hysteresis_at_maximum.png"]
        assert "| test | Vp | Tp | gamma_p |" in Path(summary["summary"]).read_text()


def test_noise_seed_depends_on_campaign_seed_and_test_id():
    assert noise_seed(0, 3) == noise_seed(0, 3)
    assert len({noise_seed(0, 3), noise_seed(0, 4), noise_seed(1, 3)}) == 3


def test_existing_campaign_is_not_overwritten(small_campaign, tmp_path):
    ccfg, ecfg = load_campaign(small_campaign)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "campaign.json").write_text("{}")
    with pytest.raises(FileExistsError, match="--resume"):
        Campaign(ccfg, ecfg, tmp_path / "c", offline_hs_runner(ecfg, True))


def test_bad_campaign_config_names_key(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("protocol: {objectives: [peak_v]}\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: key 'protocol\.objectives\.0'"):
        load_campaign(path)


def test_incomplete_bag_is_retried_then_kept_never_dropped(small_campaign, tmp_path):
    """Test 1's bag is incomplete at every attempt, test 2's only at the first: both are
    retried (every attempt in `failed` with its counts); test 1 is kept after its last retry
    with the runner's responses and bag_complete False, and the campaign goes on."""
    ccfg, ecfg = load_campaign(small_campaign)
    real = offline_hs_runner(ecfg, ccfg.hs.ideal)
    attempts: dict[int, int] = {}

    def runner(test_id, point, seed):
        attempts[test_id] = attempts.get(test_id, 0) + 1
        result = real(test_id, point, seed)
        if test_id == 1 or (test_id == 2 and attempts[2] == 1):
            counts = {"bag_complete": False, "bag_commands": 2995, "bag_measurements": 2994}
            raise IncompleteRecord(f"test {test_id}: incomplete bag", {**result, **counts})
        return {**result, "bag_complete": True}

    campaign = Campaign(ccfg, ecfg, tmp_path / "c", runner, retry_on=(IncompleteRecord,))
    summary = campaign.run()
    assert attempts[1] == 1 + ccfg.hs.max_retries and attempts[2] == 2
    assert summary["incomplete_bags"] == [1] and summary["n_tests"] == 9
    saved = json.loads((tmp_path / "c" / "campaign.json").read_text())
    kept = saved["tests"][1]
    assert kept["hs"] == real(1, {"vp": kept["vp"], "tp": kept["tp"]}, kept["seed"])  # kept
    assert not kept["bag_complete"] and kept["bag_measurements"] == 2994
    assert kept["attempts"] == 1 + ccfg.hs.max_retries
    assert saved["tests"][2]["bag_complete"] and saved["tests"][2]["attempts"] == 2
    assert [(f["id"], f["attempt"], f["bag_commands"]) for f in saved["failed"]] == (
        [(1, k, 2995) for k in range(1, 2 + ccfg.hs.max_retries)] + [(2, 1, 2995)])
