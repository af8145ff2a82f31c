"""Per-iteration cost of the surrogate: fit on 30 tests, predict mean and std on 10^4 candidates,
and one whole SSTP iteration (three discrepancies: fits plus EI maximisation).

Run: python bench/kriging.py  (prints figures, asserts nothing)
"""

import time

import numpy as np

from sstp_ros.protocol import SSTP, Kriging, sample

BOUNDS = np.array([[0.177, 0.607], [0.957, 3.098]])  # the paper's (Vp, Tp) box


def _f(X):
    return np.sin(8 * X[:, 0]) * X[:, 1] + 0.1 * X[:, 1] ** 2


def main(n_train: int = 30, n_pred: int = 10_000, repeats: int = 5) -> None:
    X = sample(n_train, BOUNDS, seed=0)
    C = sample(n_pred, BOUNDS, seed=1)
    print(f"Kriging bench: {n_train} points, {n_pred} candidates, best of {repeats}")
    for kwargs in ({}, {"nugget": "estimate"}, {"optimizer": "loo"}, {"trend": "linear"},
                   {"correlation": "gaussian"}):
        fit, pred = [], []
        for r in range(repeats):
            t0 = time.perf_counter()
            model = Kriging(bounds=BOUNDS, random_state=r, **kwargs).fit(X, _f(X))
            t1 = time.perf_counter()
            model.predict(C, return_std=True)
            t2 = time.perf_counter()
            fit.append(t1 - t0)
            pred.append(t2 - t1)
        label = ", ".join(f"{k}={v}" for k, v in kwargs.items()) or "defaults"
        print(f"  {label:<22} fit {1e3 * min(fit):7.1f} ms   predict {1e3 * min(pred):6.1f} ms")
    Y = np.column_stack([_f(X), X[:, 0] * X[:, 1], np.cos(3 * X[:, 1])])
    sstp = SSTP.from_state(X, Y, bounds=BOUNDS)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sstp.ask()
        times.append(time.perf_counter() - t0)
    print(f"  SSTP.ask, 3 discrepancies, {sstp.n_candidates} candidates: {1e3 * min(times):.0f} ms")


if __name__ == "__main__":
    main()
