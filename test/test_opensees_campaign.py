"""An OpenSees model as the NS: the shipped script, its CS site, and a campaign run with it.

openseespy is the NS here (a real OpenSees, one process per run). The reference is the same
script with its one element line replaced by OpenSees's own ``zeroLength`` + ``BoucWen``
(alpha 0, ko = A, the same n, gamma and beta, Ao = 1, no degradation: the paper's CS).
"""

import time
from pathlib import Path

import numpy as np
import pytest

from sstp_ros.config import load_experiment
from sstp_ros.opensees_ns import OpenSeesScript
from sstp_ros.physics.responses import responses_from_history
from sstp_ros.physics.simulate import ground_acceleration, simulate

pytest.importorskip("openseespy", reason="the opensees extra: pip install '.[opensees]'")

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "config" / "opensees" / "two_dof.py"
EXPERIMENT = ROOT / "config" / "structure_2dof.yaml"
GENERIC_CLIENT = ('ops.element("genericClient", 3, "-node", 1, 2, "-dof", 1, "-dof", 1, '
                  '"-server", port, host)')
#: the paper's CS in OpenSees: BoucWen(alpha, ko, n, gamma, beta, Ao, deltaA, deltaNu, deltaEta)
OPENSEES_BOUC_WEN = """ops.uniaxialMaterial("BoucWen", 3, 0.0, 4.0e5, 1.0, 10.0, 20.0, 1.0,
                     0.0, 0.0, 0.0)
ops.element("zeroLength", 3, 1, 2, "-mat", 3, "-dir", 1, "-doRayleigh", 1)
ops.recorder("Element", "-file", str(out / "ps_force.txt"), "-precision", 16, "-time",
             "-ele", 3, "force")"""


def run_script(script: OpenSeesScript, ecfg, vp: float, tp: float, port: int,
               out: Path) -> None:
    ag = ground_acceleration(ecfg, vp, tp)[0]
    started = time.monotonic()
    proc = script.start(ag, ecfg.simulation.dt, ecfg.simulation.duration, port, out)
    script.finish(proc, started)


def opensees_bouc_wen(tmp_path: Path, ecfg, vp: float, tp: float) -> dict[str, float]:
    """The shipped script, its PS element line swapped for OpenSees's own Bouc-Wen spring."""
    source = SCRIPT.read_text()
    assert source.count(GENERIC_CLIENT) == 1  # the one line a lab changes
    reference = tmp_path / "two_dof_bouc_wen.py"
    reference.write_text(source.replace(GENERIC_CLIENT, OPENSEES_BOUC_WEN))
    out = tmp_path / f"bouc_wen_{vp}_{tp}"
    run_script(OpenSeesScript(reference, timeout=120), ecfg, vp, tp, port=0, out=out)
    du = np.loadtxt(out / "ps_deformation.txt")[:, 1:2]
    r = np.loadtxt(out / "ps_force.txt")[:, 2:3]  # the force on node 2: +r
    return responses_from_history(du, r)


def relative(a: dict, b: dict) -> dict[str, float]:
    return {k: abs(a[k] - b[k]) / abs(b[k]) for k in b}


def test_script_with_opensees_bouc_wen_is_the_builtin_cs(tmp_path):
    """The script's structure is the experiment's: with OpenSees's Bouc-Wen as the PS it gives
    the built-in CS (``sstp simulate --model cs``) within 0.5 % at a point of the box."""
    ecfg = load_experiment(EXPERIMENT)
    vp, tp = 0.44, 2.20
    ours = {k: float(v[0]) for k, v in simulate(ecfg, vp, tp, "cs").responses.items()}
    theirs = opensees_bouc_wen(tmp_path, ecfg, vp, tp)
    assert max(relative(theirs, ours).values()) < 0.005, (theirs, ours)
