"""Side by side: an OpenSees-NS campaign against the built-in NS campaign (same config otherwise).

    python bench/opensees_campaign_maxima.py runs/m/opensees runs/m/builtin

Compares the tests both campaigns have finished (a prefix: with equal responses the protocol
picks the same points), prints the worst per-test relative difference of the HS and CS
responses and a Markdown table of the maxima of the three discrepancies
(docs/opensees_campaign.md).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from sstp_ros.physics.responses import RESPONSE_NAMES


def relative(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def main(opensees_dir: str, builtin_dir: str) -> int:
    ours = json.loads((Path(opensees_dir) / "campaign.json").read_text())["tests"]
    base = json.loads((Path(builtin_dir) / "campaign.json").read_text())["tests"]
    n = min(len(ours), len(base))
    finished = f"{len(ours)} / {len(base)} finished"
    ours, base = ours[:n], base[:n]
    moved = max(max(relative(x["vp"], y["vp"]), relative(x["tp"], y["tp"]))
                for x, y in zip(ours, base, strict=True))
    print(f"first {n} tests of each ({finished}); the points differ by {moved:.1e} at most "
          "(relative)")
    for kind in ("hs", "cs"):
        worst = max(relative(x[kind][k], y[kind][k])
                    for x, y in zip(ours, base, strict=True) for k in RESPONSE_NAMES)
        print(f"worst relative difference of a {kind.upper()} response: {worst:.1e}")
    print("\n| max discrepancy | built-in NS | OpenSees NS | relative | at (Vp, Tp), test |")
    print("| --- | --- | --- | --- | --- |")
    for j, name in enumerate(RESPONSE_NAMES):
        b = max(base, key=lambda t: t["delta"][j])
        o = max(ours, key=lambda t: t["delta"][j])
        print(f"| delta {name} | {b['delta'][j]:.6g} | {o['delta'][j]:.6g} | "
              f"{relative(o['delta'][j], b['delta'][j]):.1e} | "
              f"({o['vp']:.3f}, {o['tp']:.3f}), {o['id']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
