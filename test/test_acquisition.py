"""Log-EI: agreement with the textbook formula, no underflow, and its maximisation."""

import numpy as np
import pytest
from scipy.stats import norm

from sstp_ros.protocol.acquisition import log_h, log_normalised_ei, maximise_ei
from sstp_ros.protocol.design import sample
from sstp_ros.protocol.kriging import Kriging


def test_log_h_matches_direct_formula_where_that_is_accurate():
    z = np.linspace(-8.0, 5.0, 500)
    direct = norm.pdf(z) + z * norm.cdf(z)
    np.testing.assert_allclose(log_h(z), np.log(direct), rtol=1e-9, atol=1e-12)


def test_log_h_is_finite_and_monotone_far_in_the_tail():
    z = -np.logspace(0.5, 12, 400)[::-1]  # -1e12 ... -3
    v = log_h(z)
    assert np.all(np.isfinite(v))
    assert np.all(np.diff(v) > 0)
    # asymptote: h(z) ~ phi(z) / z^2
    np.testing.assert_allclose(v[:5], -0.5 * z[:5] ** 2 - 0.5 * np.log(2 * np.pi)
                               - 2 * np.log(-z[:5]), rtol=1e-12)
    # continuity across the branch points
    for z0 in (-1.0, -1.0 / np.sqrt(np.finfo(float).eps)):
        a, b = log_h(np.array([z0 * (1 - 1e-9), z0 * (1 + 1e-9)]))
        assert abs(a - b) < 1e-6 * max(1.0, abs(a))


def test_normalised_ei_matches_paper_eq9():
    mu, sd, mu_star = np.array([1.0, 2.5, 3.0]), np.array([0.5, 0.2, 1e-3]), 3.0
    z = (mu_star - mu) / sd
    ei = (mu - mu_star) * (1 - norm.cdf(z)) + sd * norm.pdf(z)
    np.testing.assert_allclose(np.exp(log_normalised_ei(mu, sd, mu_star)), ei / mu_star,
                               rtol=1e-9)


def test_normalised_ei_orders_points_where_plain_ei_is_zero():
    mu = np.array([0.0, 0.0, 0.5])
    sd = np.array([1e-3, 2e-3, 1e-3])
    plain = (mu - 10) * norm.cdf((mu - 10) / sd) + sd * norm.pdf((mu - 10) / sd)
    assert np.all(plain == 0.0)
    v = log_normalised_ei(mu, sd, 10.0)
    assert np.all(np.isfinite(v)) and v[1] > v[0] and v[2] > v[0]


def test_zero_mu_star_is_guarded():
    v = log_normalised_ei(np.zeros(3), np.full(3, 1e-3), 0.0, scale_floor=1e-6)
    assert np.all(np.isfinite(v))
    assert np.allclose(v, np.log(1e-3 * norm.pdf(0) / 1e-6))


@pytest.fixture
def model_2d():
    bounds = np.array([[0.0, 1.0], [0.0, 1.0]])
    X = sample(8, bounds, seed=3)
    y = np.exp(-20 * ((X[:, 0] - 0.7) ** 2 + (X[:, 1] - 0.3) ** 2))
    return Kriging(bounds=bounds, random_state=0).fit(X, y), bounds, X


def test_refinement_improves_on_the_candidates(model_2d):
    model, bounds, X = model_2d
    cands = sample(64, bounds, seed=5)
    coarse = maximise_ei(model, bounds, cands, n_refine=0)
    fine = maximise_ei(model, bounds, cands, n_refine=3)
    assert fine.log_ei >= coarse.log_ei
    assert np.all((fine.x >= bounds[:, 0]) & (fine.x <= bounds[:, 1]))
    # mu* is at least the best candidate mean and is where the model says it is
    assert fine.mu_star >= model.predict(cands).max() - 1e-12
    np.testing.assert_allclose(model.predict(fine.x_star[None])[0], fine.mu_star)
    dense = sample(2**14, bounds, seed=9)
    mu, sd = model.predict(dense, return_std=True)
    assert fine.log_ei >= log_normalised_ei(mu, sd, fine.mu_star).max() - 1e-3


def test_excluded_points_are_not_proposed(model_2d):
    model, bounds, X = model_2d
    cands = np.vstack([X, sample(32, bounds, seed=5)])
    acq = maximise_ei(model, bounds, cands, exclude=X, min_distance=0.05)
    assert np.min(np.linalg.norm(X - acq.x, axis=1)) >= 0.05
