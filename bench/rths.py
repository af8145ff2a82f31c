"""The RTHS benchmark's scorecard: N uncertain plants per record, per compensator, offline
(batched) and over DDS in real time.

The test is ``config/rths_benchmark.yaml`` (docs/rths.md) with its record and compensator
replaced: El Centro, Kobe, Maule at the config's scale (50 %), read by name and sha256 from
$SSTP_RECORDS (else config/ground_motions/; PROVENANCE.md there says where to get them), each
run for its own length; plant i drawn from seed + i. Per record and compensator it prints J2
[%], J4 [%] and the FEI delay [ms] as mean / std / min / max over the plants, the FEI
amplitude's mean, and J2's mean in the same tests with noise-free transducers (J2 counts the
benchmark's 16 um displacement noise: ~2 % of El Centro 50 %'s rms x_t by itself). A batch
one of whose plants trips the actuator's limits (a test that ran away) is reported as
diverged, with the trip.

Offline: every plant of a record and compensator in one batch (``simulate(..., tests=N)``,
lock-step, the NS's step through the plant's 4096 Hz clock). ``--dds``: each plant a real-time
test over DDS (``run_hs_test`` at --time-scale 1; the plant's seed in its experiment, which a
bag's /hs/experiment records with ``--record DIR``), after the same plants offline, and a bare
UDP round trip at the NS's rate measured in the same run (``sstp_ros.system.udp_floor``): the
loop's late fraction and latency against it.

Compensators: none; polynomial (``--poly-delay``, ``--poly-order``, ``--poly-window``); ATS
(``--ats-delay``, ``--ats-window``); AMB as the config has it (the benchmark's calibrated gains
and starting model, not tuned here). The polynomial and ATS defaults were chosen at the NS's 1
kHz on Kobe 50 %, plants 1000-1019 (``--records kobe --seed 1000 --no-noise-free``): the
polynomial's 20 ms, order 2, 40 steps was the best of leads 12-32 ms, orders 1-3 and windows
20-240 (order 2 diverges from 22 ms at 40 steps, order 1 at 16-24 ms, order 3 at 26-32 ms);
ATS's first estimate moves its result by < 0.1 point (20-26 ms). They are reported on plants
0-19 (the default): docs/rths.md.

    python bench/rths.py [--config config/rths_benchmark.yaml] [--records elcentro,kobe,maule]
        [--plants 20] [--seed 0] [--compensators none,polynomial,ats,amb] [--no-noise-free]
        [--dds [--record DIR] [--floor-seconds 30]] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sstp_ros.core.config import (  # noqa: E402
    PACKAGE_CONFIG_DIR,
    CompensationConfig,
    ExperimentConfig,
    NoiseConfig,
    RecordConfig,
    load_experiment,
    records_folder,
)
from sstp_ros.physics.actuator import ActuatorFault  # noqa: E402
from sstp_ros.physics.ground_motion import read_record  # noqa: E402
from sstp_ros.physics.rths_criteria import CRITERIA, scorecard  # noqa: E402
from sstp_ros.physics.simulate import simulate  # noqa: E402

#: the benchmark's records (FermandoisLab/RobustAMBCvRTHS, "1. AMB_Linear/"; PROVENANCE.md)
RECORDS = {
    "elcentro": ("ElCentroAccelNoScaling.mat",
                 "bebbf17a168a213537fda430e3cd8dd644e08994ced5290c7e5b294fceb081cc"),
    "kobe": ("KobeAccelNoScaling.mat",
             "39ba229fc98c0c7227e35f69e5611e31ee1baabffdac2b6872782746a4577be0"),
    "maule": ("MauleAccelNoScaling.mat",
              "5b210fd75d6cdd4dee45e69f39bde7b93f10c47899a74a3d572aeabddac9f8e3"),
}
#: the real-time loop's figures compared with the floor (``udp_floor.measure``'s keys)
LOOP = (("late_fraction", "floor_late_fraction"), ("latency_p50_ms", "floor_rtt_p50_ms"),
        ("latency_p99_ms", "floor_rtt_p99_ms"))
# what else a real-time run says of itself: the guard's peak, the servo's late and held
SERVO = ("stability_max", "servo_late_targets", "servo_held_ticks", "servo_overruns")


def compensation(name: str, args: argparse.Namespace, cfg: ExperimentConfig,
                 ) -> CompensationConfig:
    if name == "none":
        return CompensationConfig()
    if name == "polynomial":
        return CompensationConfig(method="polynomial", delay=args.poly_delay,
                                  order=args.poly_order, window=args.poly_window)
    if name == "ats":
        return CompensationConfig(method="ats", delay=args.ats_delay,
                                  ats_window=args.ats_window)
    if name == "amb":
        if cfg.compensation.method != "amb":
            raise SystemExit(f"{args.config}: compensation.method is not amb")
        return cfg.compensation
    raise SystemExit(f"unknown compensator {name!r} (none, polynomial, ats, amb)")


def experiment(cfg: ExperimentConfig, config: Path, record: str, comp: CompensationConfig,
               seed: int) -> ExperimentConfig:
    """The config's test on ``record`` (its whole length), compensated by ``comp``, plants
    from ``seed``."""
    file, sha256 = RECORDS[record]
    gm = RecordConfig(type="record", file=str(records_folder(config) / file), sha256=sha256,
                      scale=cfg.ground_motion.scale)
    dt = cfg.simulation.dt
    steps = math.ceil(read_record(gm).end_time() / dt - 1e-9)
    plant = cfg.actuator.servo_hydraulic.model_copy(update={"seed": seed})
    return cfg.model_copy(update={
        "ground_motion": gm, "compensation": comp,
        "simulation": cfg.simulation.model_copy(update={"duration": steps * dt}),
        "actuator": cfg.actuator.model_copy(update={"servo_hydraulic": plant})})


def offline(cfg: ExperimentConfig, plants: int, seed: int, noise_free: bool) -> dict:
    """The batch's criteria per plant, or why it stopped."""
    t0 = time.perf_counter()
    try:
        res = simulate(cfg, ideal=False, seed=seed, tracking=True, tests=plants)
    except ActuatorFault as exc:
        return {"diverged": str(exc), "wall_s": time.perf_counter() - t0}
    runs = [{"plant": seed + i, **{k: float(res.tracking[k][i]) for k in CRITERIA}}
            for i in range(plants)]
    if noise_free:
        quiet = simulate(cfg.model_copy(update={"noise": NoiseConfig()}), ideal=False,
                         seed=seed, tracking=True, tests=plants)
        for i, run in enumerate(runs):
            run["J2_noise_free_pct"] = float(quiet.tracking["J2_rms_pct"][i])
    return {"runs": runs, "scorecard": card(runs), "wall_s": time.perf_counter() - t0}


def card(runs: list[dict]) -> dict:
    """The scorecard of the runs' criteria (not of their plants' seeds)."""
    return scorecard([{k: v for k, v in r.items() if k != "plant"} for r in runs])


def over_dds(cfg: ExperimentConfig, record: str, comp: str, plants: int, seed: int,
             bags: Path | None) -> dict:
    """Each plant one real-time test over DDS: its criteria and loop figures."""
    from sstp_ros.launch.hs import run_hs_test
    from sstp_ros.launch.options import HSTestOptions

    runs, failed, servo_runs, incomplete, t0 = [], [], [], [], time.perf_counter()
    for s in range(seed, seed + plants):
        plant = cfg.actuator.servo_hydraulic.model_copy(update={"seed": s})
        one = cfg.model_copy(update={"actuator": cfg.actuator.model_copy(
            update={"servo_hydraulic": plant})})
        test_id = f"rths-{record}-{comp}-plant{s}"
        result = run_hs_test(one, HSTestOptions(
            vp=None, tp=None, time_scale=1.0, seed=s, test_id=test_id,
            record=None if bags is None else bags / test_id))
        if not result["ok"]:
            failed.append(f"plant {s}: {result.get('reason')}")
            print(f"#   plant {s}: failed: {result.get('reason')}", flush=True)
            continue
        run = {"plant": s, **{k: float(result[k]) for k in (*CRITERIA, *(a for a, _ in LOOP))}}
        runs.append(run)
        servo = {k: result.get(k) for k in SERVO}
        if bags is not None:
            servo["bag_complete"] = result.get("bag_complete")
            if not result.get("bag_complete"):
                incomplete.append(f"plant {s}: {result.get('bag_note')}")
        servo_runs.append({"plant": s, **servo})
        print(f"#   plant {s}: J2 {run['J2_rms_pct']:.3f} J4 {run['J4_pct']:.3f} delay "
              f"{run['FEI_delay_ms']:.3f} ms late {run['late_fraction']:.2e} p99 "
              f"{run['latency_p99_ms']:.3f} ms; "
              + " ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                         for k, v in servo.items()), flush=True)
    out = {"failed": failed, "runs": runs, "servo": servo_runs, "bags_incomplete": incomplete,
           "wall_s": time.perf_counter() - t0}
    for note in incomplete:
        print(f"#   bag incomplete, {note}", flush=True)
    if runs:
        out["scorecard"] = card(runs)
    return out


def cell(card: dict, name: str) -> str:
    c = card[name]
    return f"{c['mean']:7.3f} {c['std']:6.3f} {c['min']:7.3f} {c['max']:7.3f}"


def row(record: str, comp: str, where: str, r: dict) -> str:
    head = f"{record:9s} {comp:10s} {where:7s}|"
    if "scorecard" not in r:
        return f"{head} diverged: {r.get('diverged') or r.get('failed')}"
    s = r["scorecard"]
    quiet = (f"{s['J2_noise_free_pct']['mean']:7.3f}" if "J2_noise_free_pct" in s
             else "      -")
    return (f"{head} {cell(s, 'J2_rms_pct')} {quiet} | {cell(s, 'J4_pct')} | "
            f"{cell(s, 'FEI_delay_ms')} | {s['FEI_amplitude']['mean']:6.4f} | "
            f"{len(r['runs']):3d} {r['wall_s']:6.0f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=PACKAGE_CONFIG_DIR / "rths_benchmark.yaml")
    ap.add_argument("--records", default=",".join(RECORDS))
    ap.add_argument("--plants", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0, help="plant i: seed + i")
    ap.add_argument("--compensators", default="none,polynomial,ats,amb")
    ap.add_argument("--poly-delay", type=float, default=0.020, help="s, its lead")
    ap.add_argument("--poly-order", type=int, default=2)
    ap.add_argument("--poly-window", type=int, default=40, help="NS steps")
    ap.add_argument("--ats-delay", type=float, default=0.024, help="s, its first estimate")
    ap.add_argument("--ats-window", type=int, default=1000, help="NS steps")
    ap.add_argument("--no-noise-free", action="store_true",
                    help="skip the noise-free run of each batch (J2 without sensor noise)")
    ap.add_argument("--dds", action="store_true",
                    help="also each plant over DDS in real time, with the UDP floor")
    ap.add_argument("--floor-seconds", type=float, default=30.0)
    ap.add_argument("--record", type=Path, default=None, help="--dds: a bag per test here")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    cfg = load_experiment(args.config)
    comps = args.compensators.split(",")
    records = args.records.split(",")
    for name in records:
        if name not in RECORDS:
            raise SystemExit(f"unknown record {name!r} ({', '.join(RECORDS)})")
    print(f"# RTHS benchmark ({args.config}), plants {args.seed}..{args.seed + args.plants - 1}"
          f", records at {100 * cfg.ground_motion.scale:g} %, NS dt {cfg.simulation.dt:g} s, "
          f"plant {cfg.actuator.servo_hydraulic.rate_hz:g} Hz; polynomial "
          f"{1e3 * args.poly_delay:g} ms order {args.poly_order} window {args.poly_window}; "
          f"ATS {1e3 * args.ats_delay:g} ms window {args.ats_window}")
    print("# record   comp       where  |      J2 [%] mean std min max  no-noise |"
          "      J4 [%] mean std min max   |  FEI delay [ms] mean std min max | FEI A  | "
          "  n wall_s")
    results = []
    floor = {}
    if args.dds:
        from sstp_ros.system.udp_floor import measure

        floor = measure(1.0 / cfg.simulation.dt, args.floor_seconds)
        print(f"# UDP floor at {floor['floor_rate_hz']:g} Hz, {args.floor_seconds:g} s: late "
              f"{floor['floor_late_fraction']:.2e}, rtt p50 {floor['floor_rtt_p50_ms']:.3f} "
              f"p99 {floor['floor_rtt_p99_ms']:.3f} max {floor['floor_rtt_max_ms']:.3f} ms",
              flush=True)
    for record in records:
        for comp in comps:
            exp = experiment(cfg, args.config, record, compensation(comp, args, cfg),
                             args.seed)
            r = offline(exp, args.plants, args.seed, not args.no_noise_free)
            print(row(record, comp, "offline", r), flush=True)
            results.append({"record": record, "compensator": comp, "where": "offline", **r})
            if not args.dds:
                continue
            d = over_dds(exp, record, comp, args.plants, args.seed, args.record)
            print(row(record, comp, "dds", d), flush=True)
            results.append({"record": record, "compensator": comp, "where": "dds", **d})
            if "scorecard" in d and "runs" in r:
                alone = {b["plant"]: b["J4_pct"] for b in r["runs"]}
                j4 = [a["J4_pct"] - alone[a["plant"]] for a in d["runs"]]
                print(f"#   J4 over DDS - offline, per plant: mean {sum(j4) / len(j4):+.3f}, "
                      f"largest {max(j4, key=abs):+.3f} points", flush=True)
                for loop, base in LOOP:
                    c = d["scorecard"][loop]
                    ratio = c["mean"] / floor[base] if floor[base] else math.inf
                    print(f"#   {loop}: mean {c['mean']:.4g} (max {c['max']:.4g}), floor "
                          f"{floor[base]:.4g}: ratio {ratio:.3g}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"floor": floor, "results": results}, indent=1))


if __name__ == "__main__":
    main()
