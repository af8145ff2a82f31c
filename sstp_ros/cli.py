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


def _with_simulation(cfg, **update):
    """The config with some simulation settings overridden (None = keep)."""
    update = {k: v for k, v in update.items() if v is not None}
    if not update:
        return cfg
    sim = cfg.simulation.model_validate({**cfg.simulation.model_dump(), **update})
    return cfg.model_copy(update={"simulation": sim})


def _test_settings(cfg, vp, tp, model: str) -> dict:
    """What a test result records about its inputs (offline and over DDS alike)."""
    return dict(
        vp=vp, tp=tp, model=model, dt=cfg.simulation.dt, duration=cfg.simulation.duration,
        integrator=cfg.simulation.integrator, ground_motion=cfg.ground_motion.model_dump(),
    )


def cmd_simulate(args) -> int:
    from sstp_ros.physics.simulate import simulate

    cfg = _with_simulation(load_experiment(args.config), dt=args.dt)
    lab = args.lab and args.model == "hs"
    res = simulate(cfg, args.vp, args.tp, model=args.model, ideal=not args.lab, seed=args.seed,
                   tracking=lab, compensation=not args.no_compensation)
    out = {k: float(v[0]) for k, v in res.responses.items()}
    out.update(_test_settings(cfg, args.vp, args.tp, args.model), steps=res.steps)
    if lab:  # RTHS tracking criteria of target vs measured displacement
        out.update({k: float(v[0]) for k, v in res.tracking.items()},
                   actuator=cfg.actuator.model_dump(),
                   compensation="none" if args.no_compensation else cfg.compensation.method)
    _print(out, args.json)
    return 0


def cmd_node(args) -> int:
    import importlib

    module = {"ns": "ns_node", "ps": "ps_node", "recorder": "recorder",
              "supervisor": "supervisor"}[args.which]
    return importlib.import_module(f"sstp_ros.nodes.{module}").main(args.ros_args)


def cmd_report(args) -> int:
    from sstp_ros.report.bag_report import report

    try:
        summary = report(Path(args.source), Path(args.out) if args.out else None)
    except (ValueError, FileNotFoundError) as exc:
        print(f"sstp: report failed: {exc}", file=sys.stderr)
        return 1
    _print(summary, args.json)
    return 0


def cmd_campaign(args) -> int:
    """The main job: an SSTP campaign, over DDS (default) or --offline in-process."""
    out = Path(args.out)

    def progress(line: str) -> None:
        print(line, file=sys.stderr if args.json else sys.stdout, flush=True)

    try:
        if args.offline:
            from sstp_ros.campaign import run_offline

            summary = run_offline(args.config, out, resume=args.resume, seed=args.seed,
                                  mc_cache=args.mc_cache, progress=progress)
            summary["ok"] = True
        else:
            from sstp_ros.campaign_launch import run_dds_campaign

            if args.seed is not None:
                raise ValueError("--seed is for --offline; set protocol.seed in the config")
            summary = run_dds_campaign(args.config, out, time_scale=args.time_scale,
                                       resume=args.resume, ps=args.ps,
                                       watchdog_timeout=args.watchdog_timeout,
                                       mc_cache=args.mc_cache, progress=progress)
    except (ValueError, FileExistsError) as exc:
        print(f"sstp: {exc}", file=sys.stderr)
        return 2
    _print(summary, args.json)
    if not summary.get("ok"):
        print(f"sstp: campaign failed: {summary.get('reason')}", file=sys.stderr)
        return 1
    return 0


def cmd_redrive(args) -> int:
    from sstp_ros.hs_test import HSTestError
    from sstp_ros.redrive import RedriveOptions, redrive

    opts = RedriveOptions(ps=args.ps, config=args.config, ideal=args.ideal, seed=args.seed,
                          record=Path(args.record) if args.record else None,
                          step_timeout=args.step_timeout)
    try:
        result = redrive(Path(args.bag), opts)
    except (HSTestError, ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"sstp: redrive failed: {exc}", file=sys.stderr)
        return 1
    _print(result, args.json)
    return 0


HS_FIGURES = ("steps", "late_steps", "late_fraction", "steps_per_s", "latency_p50_ms",
              "latency_p99_ms", "latency_max_ms", "jitter_p50_ms", "jitter_p99_ms",
              "jitter_max_ms", "wall_s")
#: the PS's servo clock in a real-time test (docs/contract.md)
SERVO_FIGURES = ("ps_paced", "servo_rate_hz", "servo_ticks", "servo_predicted_ticks",
                 "servo_slowdown_ticks", "servo_held_ticks", "servo_late_targets",
                 "servo_clamped_ticks", "servo_max_horizon_ms", "servo_overruns")


def _hs_test(cfg, opts, as_json: bool, bench: bool = False, floor: dict | None = None) -> int:
    """Run one test over DDS and print it; exit 1 with the reason when it did not complete
    or its bag (``--record``) lost samples.

    ``bench`` prints only the loop figures; otherwise the responses as ``simulate`` does.
    """
    from sstp_ros.hs_test import run_hs_test

    try:
        result = run_hs_test(cfg, opts)
    except ValueError as exc:
        print(f"sstp: {exc}", file=sys.stderr)
        return 2
    out = {"ok": result["ok"], "reason": result.get("reason", "")}
    keys = HS_FIGURES + SERVO_FIGURES
    record_keys = ("bag", "bag_commands", "bag_measurements", "bag_complete", "bag_note")
    if bench:
        out.update(dt=cfg.simulation.dt, time_scale=opts.time_scale)
        keys += record_keys
    else:
        out.update({k: result[k] for k in ("peak_du", "peak_r", "energy") if k in result})
        out.update(_test_settings(cfg, opts.vp, opts.tp, "hs"), test_id=result.get("test_id"),
                   time_scale=opts.time_scale, ideal=opts.ideal)
        keys += ("step", "abort_monotonic_s", "unanswered_s", "silence_s", *record_keys,
                 "compensation", "J1_delay_ms", "J2_rms_pct", "J3_peak_pct")
    keys += ("rt_cpu", "rt_fifo_priority", "rt_main_thread_priority", "rt_cpu_latency_us",
             "rt_notes")
    out.update({k: result[k] for k in keys if k in result})
    if bench:
        out.update(_loop_ratios(out, floor or {}))
    _print(out, as_json)
    if not out["ok"]:
        print(f"sstp: HS test failed: {out['reason']}", file=sys.stderr)
    if out.get("bag_note"):  # the record asked for is not whole: not a success either
        print(f"sstp: incomplete bag: {out['bag_note']}", file=sys.stderr)
    return 0 if out["ok"] and not out.get("bag_note") else 1


def _loop_ratios(out: dict, floor: dict) -> dict:
    """The HS loop against the machine's floor measured in the same run (docs/performance.md),
    and the servo's held/predicted fractions of its ticks."""
    ratios: dict[str, object] = dict(floor)
    ticks = out.get("servo_ticks") or 0
    if ticks:
        ratios["servo_held_fraction"] = out["servo_held_ticks"] / ticks
        ratios["servo_predicted_fraction"] = out["servo_predicted_ticks"] / ticks
        ratios["servo_late_target_fraction"] = out["servo_late_targets"] / max(1, out["steps"])
    if floor and "late_fraction" in out:
        f = floor["floor_late_fraction"]
        ratios["late_over_floor"] = out["late_fraction"] / f if f else None
        if ticks:
            ratios["held_over_floor"] = ratios["servo_held_fraction"] / f if f else None
    ratios["loadavg"] = Path("/proc/loadavg").read_text().split()[:3] \
        if Path("/proc/loadavg").exists() else None
    return ratios


def cmd_hs_test(args) -> int:
    from sstp_ros.hs_test import HSTestOptions

    cfg = load_experiment(args.config)
    opts = HSTestOptions(
        vp=args.vp, tp=args.tp, time_scale=args.time_scale, ideal=args.ideal, ps=args.ps,
        pid_file=Path(args.pid_file) if args.pid_file else None, seed=args.seed,
        watchdog_timeout=args.watchdog_timeout, record=Path(args.record) if args.record else None,
        ps_servo=args.ps_servo,
    )
    return _hs_test(cfg, opts, args.json)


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
        if args.workers is not None and args.workers < 1:
            raise SystemExit(f"sstp: --workers = {args.workers} must be >= 1")
        _print(bench_mc(load_experiment(args.config), args.samples, workers=args.workers),
               args.json)
        return 0
    if args.what == "loop":
        from sstp_ros.hs_test import HSTestOptions

        if args.rate <= 0:
            raise SystemExit(f"sstp: --rate = {args.rate} must be > 0")
        cfg = _with_simulation(load_experiment(args.config), dt=1.0 / args.rate,
                               duration=args.duration)
        if args.servo_rate is not None:
            cfg = cfg.model_copy(update={"servo": cfg.servo.model_copy(
                update={"rate_hz": float(args.servo_rate)})})
        vp, tp = (sum(b) / 2 for b in (cfg.bounds.vp, cfg.bounds.tp))
        opts = HSTestOptions(vp=vp, tp=tp, time_scale=args.time_scale, test_id="bench-loop",
                             record=Path(args.record) if args.record else None)
        floor = {}
        if args.time_scale > 0 and not args.no_floor:  # the machine's floor, same run
            from sstp_ros.udp_floor import measure

            floor = measure(args.rate, args.duration)
        return _hs_test(cfg, opts, args.json, bench=True, floor=floor)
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
    sp.add_argument("--no-compensation", action="store_true",
                    help="with --lab: switch the configured delay compensation off")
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
    sp.add_argument("what", choices=("mc", "loop"))
    sp.add_argument("--samples", type=int, default=1000, help="mc: Monte Carlo samples")
    sp.add_argument("--workers", type=int, default=None,
                    help="mc: worker processes (default: one per CPU)")
    sp.add_argument("--rate", type=float, default=1000.0, help="loop: step rate [Hz] (1/dt)")
    sp.add_argument("--duration", type=float, default=5.0, help="loop: simulated time [s]")
    sp.add_argument("--time-scale", type=float, default=1.0,
                    help="loop: 1 real time, >1 slowed, 0 lock-step")
    sp.add_argument("--record", default=None,
                    help="loop: record the test to this bag directory (recorder running)")
    sp.add_argument("--servo-rate", type=float, default=None,
                    help="loop: the PS's servo rate [Hz] (default: config, 1000); the NS step "
                         "1/rate * time scale must be a whole number of servo periods")
    sp.add_argument("--no-floor", action="store_true",
                    help="loop: skip the machine-floor UDP round trip measured first")
    sp.set_defaults(func=cmd_bench)

    sp = sub.add_parser("node", help="run a node process: ns, ps, recorder or supervisor")
    sp.add_argument("which", choices=("ns", "ps", "recorder", "supervisor"))
    sp.add_argument("ros_args", nargs=argparse.REMAINDER, help="--ros-args -p name:=value ...")
    sp.set_defaults(func=cmd_node)

    sp = sub.add_parser("hs-test", help="one HS test over DDS (NS and PS node processes)")
    common(sp)
    sp.add_argument("--vp", type=float, default=None, help="pulse peak velocity [m/s]")
    sp.add_argument("--tp", type=float, default=None, help="pulse period [s]")
    sp.add_argument("--time-scale", type=float, default=0.0,
                    help="1 real time, >1 slowed, 0 lock-step (default)")
    sp.add_argument("--ideal", action="store_true", help="ideal actuator, no sensor noise")
    sp.add_argument("--ps", choices=("emulator", "external"), default="emulator",
                    help="start the PS emulator, or use a PS node that already runs")
    sp.add_argument("--pid-file", default=None, help='write {"ns": PID, "ps": PID} here')
    sp.add_argument("--seed", type=int, default=0, help="sensor-noise seed of the emulator")
    sp.add_argument("--watchdog-timeout", type=float, default=0.1,
                    help="abort when a measurement is this late [s]")
    sp.add_argument("--record", default=None, metavar="DIR",
                    help="record every topic of the test to this bag directory")
    sp.add_argument("--ps-servo", action="store_true",
                    help="--ps external: that PS has a servo clock and paces a real-time test")
    sp.set_defaults(func=cmd_hs_test)

    sub.add_parser("record", help="record topics to a rosbag2-compatible MCAP bag "
                   "([-a | --topics T ... | --regex R] [--exclude R] -o DIR)")
    sub.add_parser("replay", help="play a bag back over DDS (BAG [--rate R] [--loop] ...; "
                   "sstp replay -h)")

    sp = sub.add_parser("redrive", help="send a recorded test's commands to a PS, compare")
    common(sp)
    sp.add_argument("bag", help="bag of the recorded test (/hs/command, /hs/measurement)")
    sp.add_argument("--ps", choices=("emulator", "external"), default="emulator",
                    help="start the PS emulator (from the bag's /hs/experiment, or --config), "
                         "or use a PS node that already runs")
    sp.add_argument("--ideal", action=argparse.BooleanOptionalAction, default=None,
                    help="emulator: ideal actuator, no noise (default: as the recorded PS "
                         "reported on /diagnostics, else not ideal)")
    sp.add_argument("--seed", type=int, default=None,
                    help="emulator: sensor-noise seed (default: as the recorded PS reported, "
                         "else 0)")
    sp.add_argument("--record", default=None, help="write the re-driven stream to this bag")
    sp.add_argument("--step-timeout", type=float, default=5.0,
                    help="give up when a command is unanswered this long [s]")
    sp.set_defaults(func=cmd_redrive)

    sp = sub.add_parser("report", help="re-analyse a bag or a campaign directory from its logs")
    sp.add_argument("source", help="a bag directory or a campaign directory (campaign.json)")
    sp.add_argument("--out", default=None, help="report directory (default: beside the source)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.set_defaults(func=cmd_report)

    sp = sub.add_parser("campaign", help="the main job: an SSTP campaign (over DDS by default)")
    sp.add_argument("--config", default="config/verification2.yaml", help="campaign YAML")
    sp.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    sp.add_argument("--out", default="runs/campaign", help="campaign directory")
    sp.add_argument("--resume", action="store_true", help="continue a stopped campaign")
    sp.add_argument("--offline", action="store_true",
                    help="emulated HS and CS in-process, no ROS")
    sp.add_argument("--time-scale", type=float, default=0.0,
                    help="1 real time, >1 slowed, 0 lock-step (default)")
    sp.add_argument("--ps", choices=("emulator", "external"), default="emulator")
    sp.add_argument("--watchdog-timeout", type=float, default=2.0,
                    help="abort a test when a measurement is this late [s]")
    sp.add_argument("--seed", type=int, default=None, help="override protocol.seed (offline)")
    sp.add_argument("--mc-cache", default="runs/cache", help="Monte Carlo map cache")
    sp.set_defaults(func=cmd_campaign)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["record"]:  # the recorder parses its own options (and --ros-args)
        from sstp_ros.nodes.recorder import main as record

        return record(argv[1:])
    if argv[:1] == ["replay"]:  # so is the replayer
        from sstp_ros.nodes.replayer import main as replay

        return replay(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"sstp: config error:\n{exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
