"""Kriging against its defining equations, scikit-learn and brute force."""

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Matern

from sstp_ros.protocol.kriging import Kriging

BOUNDS = np.array([[0.0, 2.0], [-1.0, 1.0]])


def _f(X):
    return np.sin(3 * X[:, 0]) + X[:, 1] ** 2 + 0.5 * X[:, 0]


@pytest.fixture
def data():
    rng = np.random.default_rng(1)
    X = BOUNDS[:, 0] + rng.random((15, 2)) * np.ptp(BOUNDS, axis=1)
    return X, _f(X)


def _sklearn(model, X, y, kernel_cls):
    """sklearn GPR with the same (fixed) hyperparameters, on the same unit-box inputs."""
    kernel = ConstantKernel(model.sigma2_, "fixed") * kernel_cls(model.theta_, "fixed")
    U = (X - BOUNDS[:, 0]) / np.ptp(BOUNDS, axis=1)
    gpr = GaussianProcessRegressor(kernel, alpha=model.nugget_ * model.sigma2_, optimizer=None)
    return gpr.fit(U, y), lambda Xn: (Xn - BOUNDS[:, 0]) / np.ptp(BOUNDS, axis=1)


@pytest.mark.parametrize("corr,kernel_cls", [("matern52", Matern), ("gaussian", RBF)])
def test_simple_kriging_equals_sklearn(data, corr, kernel_cls):
    X, y = data
    model = Kriging(trend="none", correlation=corr, nugget=1e-4, bounds=BOUNDS,
                    random_state=0).fit(X, y)
    kern = kernel_cls if corr == "gaussian" else (lambda t, f: Matern(t, f, nu=2.5))
    gpr, unit = _sklearn(model, X, y, kern)
    Xt = BOUNDS[:, 0] + np.random.default_rng(2).random((50, 2)) * np.ptp(BOUNDS, axis=1)
    mu, sd = model.predict(Xt, return_std=True)
    mu_s, sd_s = gpr.predict(unit(Xt), return_std=True)
    np.testing.assert_allclose(mu, mu_s, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(sd, sd_s, rtol=1e-6, atol=1e-9)


def test_ordinary_kriging_is_simple_kriging_plus_trend_variance(data):
    """Constant trend: mean = beta + SK of (y - beta); variance = SK's + the GLS-trend term."""
    X, y = data
    model = Kriging(nugget=1e-6, bounds=BOUNDS, random_state=0).fit(X, y)
    gpr, unit = _sklearn(model, X, y - model.beta_[0], lambda t, f: Matern(t, f, nu=2.5))
    Xt = np.array([[1.0, 0.0], [0.3, 0.9], [200.0, 100.0]])  # the last far outside
    mu, sd = model.predict(Xt, return_std=True)
    mu_s, sd_s = gpr.predict(unit(Xt), return_std=True)
    np.testing.assert_allclose(mu, mu_s + model.beta_[0], rtol=1e-7)
    assert np.all(sd >= sd_s - 1e-9)
    # far from the data the GLS term is what is left: sigma^2 (1 + 1/(1^T R^-1 1))
    assert sd[2] > sd_s[2] * 1.01
    np.testing.assert_allclose(sd_s[2], np.sqrt(model.sigma2_), rtol=1e-6)


def test_interpolates_with_tiny_nugget(data):
    X, y = data
    model = Kriging(nugget=1e-10, bounds=BOUNDS, random_state=0).fit(X, y)
    mu, sd = model.predict(X, return_std=True)
    np.testing.assert_allclose(mu, y, atol=1e-4 * np.ptp(y))
    assert np.all(sd < 1e-3 * np.sqrt(model.sigma2_))
    rng = np.random.default_rng(3)
    _, sd_new = model.predict(rng.random((200, 2)) * 2 - [0, 1], return_std=True)
    assert np.all(sd_new >= 0) and sd_new.max() > 10 * sd.max()


def test_estimated_nugget_absorbs_noise():
    rng = np.random.default_rng(4)
    X = BOUNDS[:, 0] + rng.random((40, 2)) * np.ptp(BOUNDS, axis=1)
    y = _f(X) + 0.1 * rng.standard_normal(40)
    fixed = Kriging(nugget=1e-8, bounds=BOUNDS, random_state=0).fit(X, y)
    noisy = Kriging(nugget="estimate", bounds=BOUNDS, random_state=0).fit(X, y)
    assert noisy.log_likelihood_ > fixed.log_likelihood_
    noise_var = noisy.nugget_ * noisy.sigma2_  # should be ~ 0.1^2
    assert 0.1**2 / 4 < noise_var < 0.1**2 * 4
    Xt = BOUNDS[:, 0] + rng.random((500, 2)) * np.ptp(BOUNDS, axis=1)
    assert np.sqrt(np.mean((noisy.predict(Xt) - _f(Xt)) ** 2)) < 0.1


def test_ml_optimum_beats_a_grid(data):
    X, y = data
    model = Kriging(bounds=BOUNDS, random_state=0).fit(X, y)
    grid = np.logspace(-2, 1, 15)
    best_grid = max(model.log_likelihood([a, b]) for a in grid for b in grid)
    assert model.log_likelihood_ >= best_grid - 1e-6
    np.testing.assert_allclose(model.log_likelihood(model.theta_), model.log_likelihood_)


@pytest.mark.parametrize("trend", ["constant", "linear", "quadratic"])
def test_closed_form_loo_equals_refit_without_point(data, trend):
    X, y = data
    model = Kriging(trend=trend, nugget=1e-3, bounds=BOUNDS, random_state=0).fit(X, y)
    loo_mu, loo_sd = model.loo_predictions()
    for i in (0, 7, 14):
        keep = np.arange(len(y)) != i
        sub = Kriging(trend=trend, nugget=model.nugget_, optimizer=None, theta0=model.theta_,
                      bounds=BOUNDS).fit(X[keep], y[keep])
        mu_i, sd_i = sub.predict(X[i : i + 1], return_std=True)
        np.testing.assert_allclose(loo_mu[i], mu_i[0], rtol=1e-8)
        # same correlation model, different sigma^2 estimate; LOO std is of a noisy value
        expected = model.sigma2_ * (sd_i[0] ** 2 / sub.sigma2_ + model.nugget_)
        np.testing.assert_allclose(loo_sd[i] ** 2, expected, rtol=1e-6)


def test_loo_optimizer_reduces_loo_error(data):
    X, y = data
    ml = Kriging(bounds=BOUNDS, random_state=0).fit(X, y)
    cv = Kriging(optimizer="loo", bounds=BOUNDS, random_state=0).fit(X, y)
    def loo_mse(m):
        return np.mean((m.loo_predictions()[0] - y) ** 2)

    assert loo_mse(cv) <= loo_mse(ml)


def test_reports_original_units(data):
    X, y = data
    a = Kriging(bounds=BOUNDS, random_state=0).fit(X, y)
    b = Kriging(bounds=BOUNDS, random_state=0).fit(X, 1000.0 * y + 5.0)
    np.testing.assert_allclose(b.theta_, a.theta_, rtol=1e-3)
    np.testing.assert_allclose(b.sigma2_, 1e6 * a.sigma2_, rtol=1e-3)
    np.testing.assert_allclose(b.beta_[0], 1000.0 * a.beta_[0] + 5.0, rtol=1e-5)
    np.testing.assert_allclose(b.predict(X[:3]), 1000.0 * a.predict(X[:3]) + 5.0, rtol=1e-5)


def test_rejects_bad_input():
    with pytest.raises(ValueError):
        Kriging(trend="cubic")
    with pytest.raises(ValueError):
        Kriging(trend="quadratic").fit(np.random.default_rng(0).random((5, 2)), np.arange(5.0))
    with pytest.raises(ValueError):
        Kriging().fit(np.zeros((3, 1)), [0.0, np.nan, 1.0])
