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


@pytest.fixture
def small_campaign(tmp_path):
    """Verification #2 on a 6 s record with a small budget: the same code, fast."""
    exp = yaml.safe_load(Path("config/structure_2dof.yaml").read_text())
    exp["simulation"]["duration"] = 6.0
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(exp))
    camp = yaml.safe_load(Path("config/verification2.yaml").read_text())
    camp["experiment"] = "exp.yaml"
    camp["protocol"].update(max_tests=9, min_tests=9, n_candidates=512)
    path = tmp_path / "campaign.yaml"
    path.write_text(yaml.safe_dump(camp))
    return path


class Crash(RuntimeError):
    pass


def test_resumed_campaign_equals_uninterrupted(small_campaign, tmp_path):
    ccfg, ecfg = load_campaign(small_campaign)
    whole = Campaign(ccfg, ecfg, tmp_path / "whole", offline_hs_runner(ecfg, ccfg.hs.ideal))
    whole.run()

    runs = []
    real = offline_hs_runner(ecfg, ccfg.hs.ideal)

    def crashing(test_id, vp, tp, seed):
        if test_id == 6:
            raise Crash
        runs.append(test_id)
        return real(test_id, vp, tp, seed)

    with pytest.raises(Crash):
        Campaign(ccfg, ecfg, tmp_path / "cut", crashing).run()
    saved = json.loads((tmp_path / "cut" / "campaign.json").read_text())
    assert [t["id"] for t in saved["tests"]] == list(range(6))  # nothing recorded was lost

    def counting(test_id, vp, tp, seed):
        runs.append(test_id)
        return real(test_id, vp, tp, seed)

    resumed = Campaign(ccfg, ecfg, tmp_path / "cut", counting, resume=True)
    resumed.run()
    assert runs == list(range(len(whole.tests)))  # no finished HS test repeated
    np.testing.assert_array_equal(resumed.sstp.X, whole.sstp.X)
    assert [t["hs"] for t in resumed.tests] == [t["hs"] for t in whole.tests]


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

    def runner(test_id, vp, tp, seed):
        attempts[test_id] = attempts.get(test_id, 0) + 1
        result = real(test_id, vp, tp, seed)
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
    assert kept["hs"] == real(1, kept["vp"], kept["tp"], kept["seed"])  # not lost
    assert not kept["bag_complete"] and kept["bag_measurements"] == 2994
    assert kept["attempts"] == 1 + ccfg.hs.max_retries
    assert saved["tests"][2]["bag_complete"] and saved["tests"][2]["attempts"] == 2
    assert [(f["id"], f["attempt"], f["bag_commands"]) for f in saved["failed"]] == (
        [(1, k, 2995) for k in range(1, 2 + ccfg.hs.max_retries)] + [(2, 1, 2995)])
