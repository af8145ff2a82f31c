"""The `sstp` command: one entry point for simulations, nodes, campaigns and reports."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sstp_ros.config import ConfigError, load_experiment


def _print(result: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")


def cmd_modal(args) -> int:
    from sstp_ros.physics.structure import Structure

    s = Structure.from_config(load_experiment(args.config))
    f = s.frequencies_hz()
    _print({"frequencies_hz": f.tolist(), "periods_s": (1 / f).tolist()}, args.json)
    return 0


def cmd_simulate(args) -> int:
    from sstp_ros.physics.simulate import simulate

    cfg = load_experiment(args.config)
    if args.dt is not None:
        sim = cfg.simulation.model_copy(update={"dt": args.dt})
        cfg = cfg.model_copy(update={"simulation": sim})
    res = simulate(cfg, args.vp, args.tp, model=args.model, ideal=not args.lab, seed=args.seed)
    out = {k: float(v[0]) for k, v in res.responses.items()}
    out.update(
        vp=args.vp, tp=args.tp, model=args.model, dt=cfg.simulation.dt,
        duration=cfg.simulation.duration, steps=res.steps,
        integrator=cfg.simulation.integrator, ground_motion=cfg.ground_motion.model_dump(),
    )
    _print(out, args.json)
    return 0


def cmd_mc_map(args) -> int:
    from sstp_ros.report.figures import mc_map_figure
    from sstp_ros.report.mc_map import compute_mc_map, save_mc_map

    cfg = load_experiment(args.config)
    out = Path(args.out)
    mc = compute_mc_map(cfg, args.n)
    save_mc_map(mc, out / "mc_map.npz")
    png = mc_map_figure(mc, out / "mc_map.png")
    maxima = {k: mc.maximum(k) for k in mc.hs}
    _print({"grid": args.n, "data": str(out / "mc_map.npz"), "figure": str(png),
            "maxima": maxima}, args.json)
    return 0


def cmd_figures(args) -> int:
    from sstp_ros.report.figures import figure3_pulses, hysteresis_figure

    cfg = load_experiment(args.config)
    out = Path(args.out)
    paths = []
    if "3" in args.which:
        paths.append(figure3_pulses(cfg, out, n=args.pulses))
    if "4" in args.which:
        paths.append(hysteresis_figure(cfg, 0.44, 2.20, out / "figure4_hysteresis.png"))
    _print({"figures": [str(p) for p in paths]}, args.json)
    return 0


def cmd_bench(args) -> int:
    from sstp_ros.benchmarks import bench_mc

    if args.what == "mc":
        _print(bench_mc(load_experiment(args.config), args.samples), args.json)
        return 0
    raise SystemExit(f"unknown benchmark {args.what!r}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sstp", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp, json_flag=True):
        sp.add_argument("--config", default=None, help="experiment YAML (default: paper's 2-DOF)")
        if json_flag:
            sp.add_argument("--json", action="store_true", help="print one JSON object")

    sp = sub.add_parser("modal", help="linearised eigenfrequencies of the structure")
    common(sp)
    sp.set_defaults(func=cmd_modal)

    sp = sub.add_parser("simulate", help="one offline test (HS or CS model)")
    common(sp)
    sp.add_argument("--vp", type=float, required=True, help="pulse peak velocity [m/s]")
    sp.add_argument("--tp", type=float, required=True, help="pulse period [s]")
    sp.add_argument("--model", choices=("hs", "cs"), default="hs")
    sp.add_argument("--dt", type=float, default=None, help="time step [s] (default: config)")
    sp.add_argument("--lab", action="store_true",
                    help="HS through the configured actuator plant and sensor noise")
    sp.add_argument("--seed", type=int, default=0, help="sensor-noise seed (with --lab)")
    sp.set_defaults(func=cmd_simulate)

    sp = sub.add_parser("mc-map", help="Monte Carlo grid of the three discrepancies")
    common(sp)
    sp.add_argument("--n", type=int, default=40, help="grid points per axis")
    sp.add_argument("--out", default="runs/mc-map")
    sp.set_defaults(func=cmd_mc_map)

    sp = sub.add_parser("figures", help="the paper's Figures 3 and 4 as PNG")
    common(sp)
    sp.add_argument("--which", nargs="+", default=["3", "4"], choices=("3", "4"))
    sp.add_argument("--pulses", type=int, default=1000)
    sp.add_argument("--out", default="runs/figures")
    sp.set_defaults(func=cmd_figures)

    sp = sub.add_parser("bench", help="benchmarks (print figures)")
    common(sp)
    sp.add_argument("what", choices=("mc",))
    sp.add_argument("--samples", type=int, default=1000)
    sp.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"sstp: config error:\n{exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
