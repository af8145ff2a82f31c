"""Monte Carlo ("exact") discrepancy maps over the (Vp, Tp) box: the truth the SSTP is judged by.

Every sample runs the HS model (degrading specimen, ideal actuator) and the CS model
(`physics.monte_carlo`: vectorised batches over one worker process per CPU); results are
cached as .npz keyed by config and grid so figures reuse them.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sstp_ros.config import ExperimentConfig
from sstp_ros.physics.monte_carlo import monte_carlo
from sstp_ros.physics.responses import RESPONSE_NAMES


@dataclass(frozen=True)
class MCMap:
    vp: np.ndarray  # (n,) grid axis [m/s]
    tp: np.ndarray  # (n,) grid axis [s]
    hs: dict[str, np.ndarray]  # (n_tp, n_vp) per response
    cs: dict[str, np.ndarray]

    def discrepancy(self, name: str, relative: bool = False) -> np.ndarray:
        d = np.abs(self.hs[name] - self.cs[name])
        return d / np.abs(self.cs[name]) if relative else d

    def maximum(self, name: str) -> dict[str, float]:
        d = self.discrepancy(name)
        i, j = np.unravel_index(np.argmax(d), d.shape)
        return {"value": float(d[i, j]), "vp": float(self.vp[j]), "tp": float(self.tp[i])}


def compute_mc_map(cfg: ExperimentConfig, n: int = 40, workers: int | None = None) -> MCMap:
    vp_axis = np.linspace(*cfg.bounds.vp, n)
    tp_axis = np.linspace(*cfg.bounds.tp, n)
    VP, TP = np.meshgrid(vp_axis, tp_axis)
    res = monte_carlo(cfg, VP.ravel(), TP.ravel(), ("hs", "cs"), workers=workers)
    hs, cs = res["hs"], res["cs"]
    shape = VP.shape
    return MCMap(
        vp_axis, tp_axis,
        {k: v.reshape(shape) for k, v in hs.items()},
        {k: v.reshape(shape) for k, v in cs.items()},
    )


def cached_mc_map(cfg: ExperimentConfig, n: int, cache_dir: Path) -> MCMap:
    """Load the map for (cfg, n) from cache_dir, computing and storing it when absent."""
    key = hashlib.sha256(json.dumps([cfg.model_dump(mode="json"), n]).encode()).hexdigest()[:16]
    path = Path(cache_dir) / f"mc_map_{n}_{key}.npz"
    if path.exists():
        data = np.load(path)
        return MCMap(
            data["vp"], data["tp"],
            {k: data[f"hs_{k}"] for k in RESPONSE_NAMES},
            {k: data[f"cs_{k}"] for k in RESPONSE_NAMES},
        )
    mc = compute_mc_map(cfg, n)
    save_mc_map(mc, path)
    return mc


def save_mc_map(mc: MCMap, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {"vp": mc.vp, "tp": mc.tp}
    for k in RESPONSE_NAMES:
        arrays[f"hs_{k}"], arrays[f"cs_{k}"] = mc.hs[k], mc.cs[k]
        arrays[f"delta_{k}"] = mc.discrepancy(k)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)
