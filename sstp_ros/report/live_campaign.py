"""What the live view and the bags show of a campaign between tests: its state and surrogates.

After every refit of the protocol (each test from the initial design's last on) the supervisor
publishes the campaign state (:func:`campaign_state`, JSON) and, per discrepancy driving the
search, one PNG of the Kriging mean and of the normalised EI over the (Vp, Tp) box
(:func:`surrogate_png`). ROS-free; matplotlib's object API (no pyplot state), Agg canvas.
"""

from __future__ import annotations

import io

import numpy as np

from sstp_ros.physics.responses import RESPONSE_NAMES
from sstp_ros.protocol.acquisition import log_normalised_ei
from sstp_ros.protocol.sstp import climb_ei

GRID = 60  # points per axis of the images
LOG10_EI_FLOOR = -8.0  # colour scale floor of log10(EI/mu*)


def stopping_quantity(entry: dict) -> float:
    """The number the stopping rule compares with its threshold, from one protocol history
    entry: max over j and x of EI_j/mu*_j, the one quantity every rule has (the evidence rule
    also needs the regret gap, LOO residuals and fill distance: ``campaign_state``)."""
    return float(max(entry["max_norm_ei"]))


def current_entry(campaign) -> dict | None:
    """The history entry of the last refit if it saw every test so far (None in the initial
    design, where no surrogate exists yet)."""
    history = campaign.sstp.history
    if history and history[-1]["n_tests"] == len(campaign.tests):
        return history[-1]
    return None


def campaign_state(campaign) -> dict:
    """Tested points and their discrepancies, mu*_j, the stopping quantity and the decision."""
    p = campaign.ccfg.protocol
    state: dict = {
        "n_tests": len(campaign.tests), "n_init": p.n_init, "stopping_rule": p.stopping,
        "tol": p.tol, "max_tests": p.max_tests,
        "tests": [{"id": t["id"], **{k: t[k] for k in campaign.parameters},
                   "delta": dict(zip(RESPONSE_NAMES, t["delta"], strict=True))}
                  for t in campaign.tests],
        "maxima": campaign.maxima() if campaign.tests else {},
    }
    entry = current_entry(campaign)
    if entry is None:
        state["next"] = None if len(campaign.tests) >= p.n_init else "initial design"
        return state
    names = [RESPONSE_NAMES[j] for j in entry["objectives"]]
    state.update(
        mu_star=dict(zip(names, entry["mu_star"], strict=True)),
        x_star=dict(zip(names, entry["x_star"], strict=True)),
        max_norm_ei=dict(zip(names, entry["max_norm_ei"], strict=True)),
        stopping_quantity=stopping_quantity(entry),
        next=(None if entry["chosen_x"] is None else
              {**dict(zip(campaign.parameters, entry["chosen_x"], strict=True)),
               "step": entry["step"],
               "objective": (None if entry["chosen_j"] is None
                             else RESPONSE_NAMES[entry["chosen_j"]])}),
        stop=entry["stop"],
    )
    if "evidence" in entry:  # the evidence rule's other quantities and which of them hold
        state.update(regret_gap=dict(zip(names, entry["regret_gap"], strict=True)),
                     loo_max_z=dict(zip(names, entry["loo_max_z"], strict=True)),
                     climb_ei=dict(zip(names, climb_ei(entry), strict=True)),
                     fill_distance=entry["fill_distance"], evidence=entry["evidence"],
                     evidence_streak=entry["evidence_streak"], limits=entry["limits"])
    return state


def surrogates(campaign) -> dict[str, bytes]:
    """{response name: PNG} of every model of the last refit ({} in the initial design)."""
    entry = current_entry(campaign)
    if entry is None:
        return {}
    sstp = campaign.sstp
    return {RESPONSE_NAMES[j]: surrogate_png(RESPONSE_NAMES[j], sstp.models[j], sstp.bounds,
                                             sstp.X, mu_star, entry["chosen_x"])
            for j, mu_star in zip(entry["objectives"], entry["mu_star"], strict=True)}


def surrogate_png(name: str, model, bounds: np.ndarray, X: np.ndarray, mu_star: float,
                  chosen: list[float] | None, grid: int = GRID) -> bytes:
    """Kriging mean (left) and log10 of the normalised EI (right) over the (Vp, Tp) box, with
    the tested points (white) and the next test (red star), as PNG bytes. A 3-D campaign's
    plane is the one through the next test's gamma_p (the box's middle when none)."""
    from matplotlib.figure import Figure  # here: the state alone (every test) needs no plotting

    from sstp_ros.report.figures import LABELS, SCALE

    vp = np.linspace(*bounds[0], grid)
    tp = np.linspace(*bounds[1], grid)
    VP, TP = np.meshgrid(vp, tp)
    pts = [VP.ravel(), TP.ravel()]
    plane = ""
    if len(bounds) == 3:
        gamma_p = chosen[2] if chosen is not None else float(np.mean(bounds[2]))
        pts.append(np.full(VP.size, gamma_p))
        plane = f", plane gamma_p = {gamma_p:.3f}"
    mu, sd = model.predict(np.column_stack(pts), return_std=True)
    log10_ei = log_normalised_ei(mu, sd, mu_star) / np.log(10)
    fig = Figure(figsize=(9, 3.6), dpi=80, layout="constrained")
    axes = fig.subplots(1, 2)
    panels = ((mu.reshape(VP.shape) * SCALE[name], f"Kriging mean: {LABELS[name]}", "viridis"),
              (np.maximum(log10_ei.reshape(VP.shape), LOG10_EI_FLOOR),
               r"$\log_{10}$ EI / $\mu^*$", "magma"))
    for ax, (data, title, cmap) in zip(axes, panels, strict=True):
        mesh = ax.pcolormesh(vp, tp, data, cmap=cmap, shading="auto")
        fig.colorbar(mesh, ax=ax)
        ax.plot(X[:, 0], X[:, 1], "o", mfc="w", mec="k", ms=5)
        if chosen is not None:
            ax.plot(*chosen[:2], "r*", ms=14, mec="k")
        ax.set(xlabel="Vp [m/s]", ylabel="Tp [s]", title=title)
    fig.suptitle(f"{name}: {len(X)} tests, mu* = {mu_star * SCALE[name]:.4g}{plane}")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
