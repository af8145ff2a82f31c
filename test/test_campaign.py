"""The offline campaign: persisted after every test, resumable with identical decisions."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from sstp_ros.campaign import Campaign, load_campaign, noise_seed, offline_hs_runner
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
