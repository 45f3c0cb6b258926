"""``sma-rig``: the command line of the rig (simulate, evaluate, rig, replay, optimise, study,
bench, main, identify, excite). Bad arguments give a one-line error and exit status 2, never a
traceback."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from sma_nodes.core import SCHEMES, Gains, RunConfig, Scheme, SquareWave, Step, Wire, simulate
from sma_nodes.errors import SmaError

EXIT_USAGE = 2


class UsageError(SmaError):
    """A command-line argument is wrong (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _json_default(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    raise TypeError(f"not JSON serialisable: {value!r}")


def print_json(data: dict) -> None:
    print(json.dumps(data, default=_json_default, sort_keys=False))


# ---------------------------------------------------------------- shared argument groups

def add_run_arguments(parser: argparse.ArgumentParser, gains: bool = True) -> None:
    """Reference, scheme, model and (optionally) gains: what defines a run."""
    ref = parser.add_argument_group("reference")
    ref.add_argument("--frequency", type=float, default=0.25, help="square wave, Hz")
    ref.add_argument("--cycles", type=int, default=5, help="whole cycles of the square wave")
    ref.add_argument("--amplitude", type=float, default=8.0, help="q, mm")
    ref.add_argument("--step", action="store_true", help="a step reference instead")
    ref.add_argument("--duration", type=float, default=50.0, help="step duration, s")
    num = parser.add_argument_group("time stepping")
    num.add_argument("--scheme", choices=sorted(SCHEMES), default="v-fd")
    num.add_argument("--dt", type=float, default=None,
                     help="step of the fixed schemes fd/rk4, s (default 0.001)")
    model = parser.add_argument_group("model")
    model.add_argument("--latent-heat", type=float, default=Wire().latent_heat,
                       help="H of eq. 5.7-5.8 (thesis code: 0.0618)")
    if gains:
        pid = parser.add_argument_group("PID gains (Table 6.1, 0.25 Hz by default)")
        pid.add_argument("--kp", type=float, default=1.1477)
        pid.add_argument("--ki", type=float, default=0.4265)
        pid.add_argument("--kd", type=float, default=1.3460)


def reference_from_args(args: argparse.Namespace) -> SquareWave | Step:
    if args.step:
        return Step(duration=args.duration, amplitude=args.amplitude)
    return SquareWave(frequency=args.frequency, cycles=args.cycles, amplitude=args.amplitude)


def config_from_args(args: argparse.Namespace, gains: Gains | None = None) -> RunConfig:
    scheme = Scheme(args.scheme)
    if args.dt is not None:
        if scheme.variable:
            raise UsageError(f"--dt applies to the fixed schemes fd and rk4, not {args.scheme!r}")
        scheme = Scheme(args.scheme, dt=args.dt)
    if gains is None:
        gains = Gains(args.kp, args.ki, args.kd)
    return RunConfig(reference=reference_from_args(args), gains=gains, scheme=scheme,
                     wire=Wire(latent_heat=args.latent_heat))


# ---------------------------------------------------------------- simulate

class CsvSink:
    """Streams a run's samples to a CSV file: t (s), r (mm), y (mm), T (°C), i (A)."""

    def __init__(self, path: Path) -> None:
        import numpy as np

        self._np = np
        self.file = open(path, "w", encoding="utf-8")  # noqa: SIM115 - closed by close()
        self.file.write("t,r,y,T,i\n")

    def __call__(self, part) -> None:
        columns = self._np.column_stack([part.t, part.reference, part.contraction,
                                         part.temperature, part.current])
        self._np.savetxt(self.file, columns, delimiter=",", fmt="%.17g")

    def close(self) -> None:
        self.file.close()


def check_attach(args: argparse.Namespace) -> None:
    if getattr(args, "attach", None) and getattr(args, "backend", "graph") != "graph":
        raise UsageError(f"--attach {args.attach} runs through the ROS graph: add "
                         "--backend graph")


def cmd_simulate(args: argparse.Namespace) -> int:
    check_attach(args)
    config = config_from_args(args)
    sinks: list[Callable] = []
    csv = CsvSink(Path(args.csv)) if args.csv else None
    if csv:
        sinks.append(csv)
    if args.backend == "graph":
        from sma_nodes.rig import run_graph

        result = run_graph(config, bag=args.bag, executor=args.executor,
                           timeout=args.timeout, attach=args.attach)
        if csv:
            csv(result.trajectory)
    else:
        writer = None
        if args.bag:
            from sma_nodes.bag import BagWriter

            writer = BagWriter(args.bag, config)
            sinks.append(writer.write_chunk)
        try:
            result = simulate(config, sink=(lambda part: [s(part) for s in sinks])
                              if sinks else None)
        finally:
            if writer:
                writer.close()
    if csv:
        csv.close()
    summary = {**result.summary(), "backend": args.backend, "scheme": config.scheme.name,
               "reference": config.reference.describe(),
               "gains": {"kp": config.gains.kp, "ki": config.gains.ki, "kd": config.gains.kd}}
    if args.bag:
        summary["bag"] = str(args.bag)
    if args.json:
        print_json(summary)
    else:
        print(format_costs(summary))
    return 0


def format_costs(summary: dict) -> str:
    lines = [f"{summary['steps']} steps, {summary['sim_time_s']:.3f} s simulated in "
             f"{summary['wall_time_s'] * 1e3:.2f} ms"]
    for name in ("j1", "j2", "j3"):
        value = summary.get(name)
        if value is None:
            lines.append(f"  {name.upper()}: undefined for a step reference")
        else:
            normalized = summary[name + "_normalized"]
            lines.append(f"  {name.upper()} = {value:.6g}   e_n = {normalized:.6g}")
    return "\n".join(lines)


# ---------------------------------------------------------------- evaluate

def cmd_evaluate(args: argparse.Namespace) -> int:
    import time

    from sma_nodes.bag import evaluate_bag

    began = time.perf_counter()
    evaluation = evaluate_bag(args.bag)
    wall = time.perf_counter() - began
    summary = {**evaluation.costs.as_dict(), "samples": evaluation.samples,
               "steps": evaluation.samples - 1, "sim_time_s": evaluation.sim_time_s,
               "wall_time_s": wall, "bag": str(args.bag),
               "reference": evaluation.config["reference"],
               "gains": evaluation.config.get("gains")}
    if args.json:
        print_json(summary)
    else:
        print(format_costs(summary))
    return 0


# ---------------------------------------------------------------- optimise

def thesis_row(cost: str, config: RunConfig) -> tuple | None:
    from sma_nodes.core.thesis import thesis_row as row

    return row(cost, "step" if isinstance(config.reference, Step) else
               config.reference.frequency)


def run_optimisation(args: argparse.Namespace, config: RunConfig):
    from sma_nodes.optimiser import OptimiseSettings
    from sma_nodes.optimiser import run_optimisation as run

    try:
        given = [tuple(map(float, s.split(","))) for s in args.start] if args.start else []
    except ValueError:
        raise UsageError(f"--start takes KP,KI,KD, got {args.start}") from None
    settings = OptimiseSettings(
        cost=args.cost, starts=args.starts, seed=args.seed, given=given, method=args.method,
        max_evaluations=args.max_evaluations, backend=getattr(args, "backend", "inproc"),
        journal=args.journal, bag_dir=getattr(args, "bag_dir", "bags"), workers=args.workers,
        executor=getattr(args, "executor", "events"), timeout=getattr(args, "timeout", 10.0),
        rig_namespace=getattr(args, "attach", None) if args.backend == "graph" else None)
    report = ((lambda text: None) if args.json else
              (lambda text: print(text, file=sys.stderr, flush=True)))
    return run(config, settings, report)


def time_stamp(prefix: str) -> str:
    import time

    return time.strftime(f"{prefix}_%Y%m%d_%H%M%S")


def cmd_optimise(args: argparse.Namespace) -> int:
    check_attach(args)
    config = config_from_args(args, gains=Gains(0.0, 0.0, 0.0))
    result = run_optimisation(args, config)
    final = simulate(config.with_gains(result.gains)).costs
    row = thesis_row(args.cost, config)
    summary = {"kp": result.gains.kp, "ki": result.gains.ki, "kd": result.gains.kd,
               "cost": result.cost, "normalized": final.value(args.cost, True),
               "evaluations": result.evaluations, "wall_time_s": result.wall_time_s,
               "reused_from_journal": result.reused,
               "cost_function": args.cost, "method": args.method,
               "reference": config.reference.describe(), "backend": args.backend}
    if row:
        summary["thesis"] = {"kp": row[0], "ki": row[1], "kd": row[2], "normalized": row[3],
                             "normalized_on_this_model": simulate(config.with_gains(
                                 Gains(*row[:3]))).costs.value(args.cost, True)}
    if args.json:
        print_json(summary)
    else:
        print(f"best gains: kp={result.gains.kp:.6g} ki={result.gains.ki:.6g} "
              f"kd={result.gains.kd:.6g}; {args.cost.upper()} = {result.cost:.6g}, "
              f"e_n = {summary['normalized']:.6g} ({result.evaluations} runs, "
              f"{result.wall_time_s:.1f} s)")
    return 0


# ---------------------------------------------------------------- main job

def cmd_main(args: argparse.Namespace) -> int:
    """Optimise one frequency in process, verify the optimum through the ROS graph with the
    run recorded to bags/, evaluate that bag offline, print all next to the thesis's row."""

    from sma_nodes.bag import evaluate_bag
    from sma_nodes.rig import run_graph

    config = config_from_args(args, gains=Gains(0.0, 0.0, 0.0))
    print(f"1. optimising {args.cost.upper()} for {config.reference.describe()} "
          f"({args.starts} starts, seed {args.seed}, in process)", flush=True)
    result = run_optimisation(args, config)
    best = config.with_gains(result.gains)
    local = simulate(best)
    bag = Path(args.bag_dir) / time_stamp(f"main_{args.cost}")
    print(f"2. verifying through the ROS graph (3 node processes), recording {bag}", flush=True)
    graph = run_graph(best, bag=bag, executor=args.executor, timeout=args.timeout,
                      attach=args.attach)
    print(f"3. evaluating {bag} offline", flush=True)
    offline = evaluate_bag(bag)
    name = args.cost
    row = thesis_row(name, config)
    lines = [f"{'':28s}{'Kp':>10s}{'Ki':>10s}{'Kd':>10s}{'e_n':>12s}"]
    g = result.gains
    lines.append(f"{'optimum, in process':28s}{g.kp:10.4f}{g.ki:10.4f}{g.kd:10.4f}"
                 f"{local.costs.value(name, True):12.6f}")
    lines.append(f"{'optimum, through the graph':28s}{'':30s}{graph.costs.value(name, True):12.6f}")
    lines.append(f"{'optimum, from the bag':28s}{'':30s}{offline.costs.value(name, True):12.6f}")
    if row:
        on_model = simulate(config.with_gains(Gains(*row[:3]))).costs.value(name, True)
        lines.append(f"{'thesis row (printed)':28s}{row[0]:10.4f}{row[1]:10.4f}{row[2]:10.4f}"
                     f"{row[3]:12.6f}")
        lines.append(f"{'thesis gains, this model':28s}{'':30s}{on_model:12.6f}")
    agree = abs(graph.costs.value(name) - local.costs.value(name)) <= 1e-12 * max(
        1.0, abs(local.costs.value(name)))
    lines.append(f"graph run {'equals' if agree else 'DIFFERS FROM'} the in-process run; "
                 f"{graph.steps} steps through the graph at {graph.steps / graph.wall_time_s:.0f}"
                 f" steps/s; optimisation {result.evaluations} runs in "
                 f"{result.wall_time_s:.1f} s")
    print("\n".join(lines))
    return 0 if agree else 1


# ---------------------------------------------------------------- study

def cmd_study(args: argparse.Namespace) -> int:
    from sma_nodes.core.study import run_study
    from sma_nodes.report import write_report

    e_star = dict.fromkeys(("j1", "j2", "j3"), args.e_star) if args.e_star else None

    def progress(row, result) -> None:
        if not args.json:
            print(f"  {row.cost.upper()} {row.frequency}: start done, cost {result.cost:.6g}",
                  file=sys.stderr, flush=True)

    study = run_study(starts=args.starts, seed=args.seed, cycles=args.cycles,
                      workers=args.workers, e_star=e_star, progress=progress)
    report = write_report(study, Path(args.out), cycles=args.cycles)
    summary = {"report": str(report), "wall_time_s": study.wall_time_s, "runs": study.runs,
               "rows": len(study.rows), "meets_bar": all(r.meets_bar for r in study.rows),
               "beats_printed": sum(r.beats_printed for r in study.rows)}
    if args.json:
        print_json(summary)
    else:
        print(f"report: {report} ({study.runs} runs in {study.wall_time_s:.1f} s; every row "
              f"{'meets' if summary['meets_bar'] else 'does NOT meet'} the bar; "
              f"{summary['beats_printed']}/{len(study.rows)} rows beat the printed e_n)")
    return 0


# ---------------------------------------------------------------- bench

def cmd_bench(args: argparse.Namespace) -> int:
    from sma_nodes.bench import run_bench

    figures = run_bench(quick=args.quick,
                        log=(lambda *a: None) if args.json else
                        (lambda text: print(text, file=sys.stderr, flush=True)))
    if args.json:
        print_json(figures)
    else:
        for key, value in figures.items():
            print(f"{key:28s} {value:.6g}" if isinstance(value, float) else f"{key:28s} {value}")
    return 0


# ---------------------------------------------------------------- replay

def cmd_replay(args: argparse.Namespace) -> int:
    from sma_nodes.bag import read_bag
    from sma_nodes.nodes import replay

    read_bag(args.bag)  # a broken bag fails here, with its one-line message
    ros_args = ["--ros-args", "-p", f"bag:={args.bag}", "-p", f"rate:={float(args.rate)!r}",
                "-p", f"wait_for_subscribers:={args.wait_for}",
                "-p", f"timeout:={float(args.timeout)!r}"]
    if args.topics:
        ros_args += ["-p", "topics:=[" + ",".join(f"'{t}'" for t in args.topics) + "]"]
    if args.remap:
        ros_args += ["-p", "remap:=[" + ",".join(f"'{r}'" for r in args.remap) + "]"]
    if args.namespace:
        ros_args += ["-r", f"__ns:={args.namespace}"]
    return replay.main(["sma-rig-replay", *ros_args])


# ---------------------------------------------------------------- identify, excite

def cmd_identify(args: argparse.Namespace) -> int:
    from sma_nodes.core.identify import Noise, parse_fit
    from sma_nodes.core.wirefile import WireFile, load_wire
    from sma_nodes.identification import run_identify

    fit = parse_fit(args.fit)
    base = load_wire(args.wire) if args.wire else WireFile()
    progress = ((lambda text: None) if args.json else
                (lambda text: print(text, file=sys.stderr, flush=True)))
    done = run_identify(args.bags, fit, base=base, namespace=args.namespace,
                        noise=Noise(args.noise_contraction, args.noise_temperature),
                        out=args.out, report=args.report, starts=args.starts, seed=args.seed,
                        max_evaluations=args.max_evaluations, max_step=args.max_step,
                        grid=args.grid, progress=progress)
    result = done.result
    summary = {**result.summary(), "bags": [str(b) for b in args.bags],
               "out": str(done.wire_path) if done.wire_path else None,
               "report": [str(p) for p in done.report]}
    if args.json:
        print_json(summary)
    if not result.converged:
        print(f"sma-rig identify: {result.message}; nothing written", file=sys.stderr)
        return 1
    if not args.json:
        lines = [f"{'parameter':14s}{'start':>12s}{'fitted':>14s}{'std. error':>12s}"]
        for name in result.names:
            lines.append(f"{name:14s}{result.start[name]:12.6g}{result.values[name]:14.7g}"
                         f"{result.standard_errors[name]:12.3g}")
        rms = result.residual_rms
        lines.append(f"residual RMS {rms['contraction']:.4g} mm"
                     + (f", {rms['temperature']:.4g} °C" if "temperature" in rms else "")
                     + f" (reduced chi-square {result.reduced_chi_square:.3g}); "
                     f"{result.evaluations} model runs in {result.wall_time_s:.1f} s"
                     + (f"; wrote {done.wire_path}" if done.wire_path else ""))
        if result.at_bounds:
            lines.append(f"note: {result.message}")
        print("\n".join(lines))
    return 0


def cmd_excite(args: argparse.Namespace) -> int:
    from sma_nodes.core.excitation import Excitation
    from sma_nodes.core.wirefile import load_wire
    from sma_nodes.excite import run_excitation

    excitation = Excitation(duration=args.duration, seed=args.seed, hold_min=args.hold_min,
                            hold_max=args.hold_max, current_max=args.current_max)
    wire_file = load_wire(args.wire) if args.wire else None
    progress = ((lambda text: None) if args.json else
                (lambda text: print(text, file=sys.stderr, flush=True)))
    done = run_excitation(excitation, args.bag, dt=args.dt, wire_file=wire_file,
                          executor=args.executor, timeout=args.timeout, progress=progress)
    summary = done.summary()
    if args.json:
        print_json(summary)
    else:
        print(f"{summary['steps']} steps ({summary['sim_time_s']:.1f} s) through the graph in "
              f"{summary['wall_time_s']:.1f} s, recorded to {summary['bag']}; the run "
              f"{'equals' if summary['equals_in_process'] else 'DIFFERS FROM'} the in-process "
              f"open loop (max difference {summary['max_difference_mm']:.3g} mm)")
    return 0 if summary["equals_in_process"] else 1


# ---------------------------------------------------------------- entry point

def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sma-rig", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = commands.add_parser("simulate", help="one closed-loop run; print its costs")
    add_run_arguments(sim)
    sim.add_argument("--json", action="store_true", help="print one JSON object")
    sim.add_argument("--csv", metavar="PATH", help="write the trajectory t,r,y,T,i")
    sim.add_argument("--bag", metavar="PATH", help="record the run as a rosbag2/MCAP bag")
    sim.add_argument("--backend", choices=("inproc", "graph"), default="inproc",
                     help="in process, or through the ROS graph (separate node processes)")
    add_graph_arguments(sim)
    sim.set_defaults(handler=cmd_simulate)

    rig = commands.add_parser("rig", help="one run through the ROS graph (three node "
                              "processes), recorded to a bag")
    add_run_arguments(rig)
    rig.add_argument("--json", action="store_true")
    rig.add_argument("--csv", metavar="PATH")
    rig.add_argument("--bag", metavar="PATH", help="bag folder (default bags/rig_<time>)")
    add_graph_arguments(rig)
    rig.set_defaults(handler=cmd_rig, backend="graph")

    par = commands.add_parser("params", help="a ROS 2 parameters file that sets plant, "
                              "controller and reference up for a run (for ros2 run ... "
                              "--params-file, then rig --attach)")
    add_run_arguments(par)
    par.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    par.add_argument("--out", metavar="FILE", help="write it here instead of printing it")
    par.set_defaults(handler=cmd_params)

    ev = commands.add_parser("evaluate", help="J1, J2, J3 of a recorded run, from its bag")
    ev.add_argument("bag", help="bag folder or its .mcap file")
    ev.add_argument("--json", action="store_true")
    ev.set_defaults(handler=cmd_evaluate)

    rep = commands.add_parser("replay", help="publish a recorded run's topics and /clock")
    rep.add_argument("bag", help="bag folder or its .mcap file")
    rep.add_argument("--rate", type=float, default=1.0,
                     help="1 = recorded pace, 10 = ten times faster, 0 = as fast as possible")
    rep.add_argument("--topics", nargs="+", metavar="TOPIC",
                     help="rig topics to publish (default all: /clock reference current "
                     "contraction temperature)")
    rep.add_argument("--remap", action="append", metavar="FROM:=TO")
    rep.add_argument("--namespace", help="publish under this namespace")
    rep.add_argument("--wait-for", type=int, default=1,
                     help="start when every topic has this many subscribers")
    rep.add_argument("--timeout", type=float, default=10.0)
    rep.set_defaults(handler=cmd_replay)

    opt = commands.add_parser("optimise", help="optimal PID gains for one cost and reference")
    add_run_arguments(opt, gains=False)
    add_optimise_arguments(opt)
    opt.add_argument("--backend", choices=("inproc", "graph"), default="inproc",
                     help="graph: every evaluation is a rig run through ROS, recorded, and its "
                     "cost read back from the bag")
    opt.add_argument("--bag-dir", default="bags", help="graph backend: where the bags go")
    add_graph_arguments(opt)
    opt.add_argument("--journal", metavar="PATH", help="record every evaluation; an "
                     "interrupted optimisation resumes from it")
    opt.add_argument("--json", action="store_true")
    opt.set_defaults(handler=cmd_optimise)

    st = commands.add_parser("study", help="re-optimise Tables 6.1-6.3, cross-evaluate, "
                             "bandwidths, report with plots")
    st.add_argument("--out", default="report", help="report folder")
    st.add_argument("--starts", type=int, default=8)
    st.add_argument("--seed", type=int, default=1)
    st.add_argument("--cycles", type=int, default=5)
    st.add_argument("--workers", type=int, default=None)
    st.add_argument("--e-star", type=float, default=None,
                    help="e* of the bandwidth for every cost (default 0.5 J1, 0.05 J2/J3)")
    st.add_argument("--json", action="store_true")
    st.set_defaults(handler=cmd_study)

    bench = commands.add_parser("bench", help="measure speed and memory on this machine")
    bench.add_argument("--quick", action="store_true", help="skip the study and the 1-hour run")
    bench.add_argument("--json", action="store_true")
    bench.set_defaults(handler=cmd_bench)

    job = commands.add_parser("main", help="the main job: optimise, verify through the graph "
                              "with a bag, evaluate the bag, compare with the thesis")
    add_run_arguments(job, gains=False)
    add_optimise_arguments(job)
    job.add_argument("--bag-dir", default="bags", help="where the verification bag goes")
    add_graph_arguments(job)
    job.set_defaults(handler=cmd_main, json=False, backend="inproc", journal=None)
    add_identify_parsers(commands)
    return parser


def add_identify_parsers(commands) -> None:
    from sma_nodes.core.identify import DEFAULT_FIT, FITTABLE, GRIDS, Noise

    ident = commands.add_parser(
        "identify", help="fit the wire (FOD surface, convection, ...) to recorded bags; write "
        "a wire file", description="Fit the wire model to bags of any writer that hold "
        "'current' (A), 'contraction' (mm) and, if recorded, 'temperature' (°C); simulate the "
        "model open loop on the recorded current and grid; write the fitted wire file.")
    ident.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 bag folders (MCAP or "
                       "SQLite3), each an experiment starting at ambient temperature")
    ident.add_argument("--namespace", help="the rig's namespace in the bags (when a bag holds "
                       "several 'current' topics)")
    ident.add_argument("--fit", metavar="NAME,...", help="parameters to fit: a list "
                       "(x2,x3,convection) or changes to the default (+heat_capacity,-x5); "
                       f"default {','.join(DEFAULT_FIT)}; fittable: {', '.join(FITTABLE)}")
    ident.add_argument("--wire", metavar="FILE", help="wire file with the held values and "
                       "the first start (default: the thesis's Tables 5.1-5.3)")
    ident.add_argument("--out", default="wire.yaml", metavar="FILE",
                       help="the fitted wire file (refused if it exists; default wire.yaml)")
    ident.add_argument("--report", metavar="DIR", help="write PNG plots here")
    noise = Noise()
    ident.add_argument("--noise-contraction", type=float, default=noise.contraction,
                       metavar="MM", help="contraction sensor noise, mm (weighs residuals)")
    ident.add_argument("--noise-temperature", type=float, default=noise.temperature,
                       metavar="C", help="temperature sensor noise, °C")
    ident.add_argument("--starts", type=int, default=8, help="at most this many starts (more "
                       "than the first only when its fit is poor)")
    ident.add_argument("--seed", type=int, default=1, help="seed of the random starts")
    ident.add_argument("--max-evaluations", type=int, default=None,
                       help="model runs per start (default: scipy's, 100 x parameters)")
    ident.add_argument("--max-step", type=float, default=0.01, metavar="S",
                       help="longest model step, s: longer sample intervals are sub-stepped")
    ident.add_argument("--grid", choices=GRIDS, default="auto",
                       help="the samples' times: the log stamps as they are, or the uniform "
                       "grid fitted through them (receipt stamps); auto: uniform when the "
                       "intervals scatter within 25 %% of their median")
    ident.add_argument("--json", action="store_true")
    ident.set_defaults(handler=cmd_identify)

    ex = commands.add_parser(
        "excite", help="an open-loop excitation run through the ROS graph, recorded (the "
        "experiment that collects identification data)")
    ex.add_argument("--duration", type=float, default=120.0, help="seconds")
    ex.add_argument("--seed", type=int, default=1, help="seed of the random current levels")
    ex.add_argument("--bag", required=True, metavar="PATH", help="bag folder (must not exist)")
    ex.add_argument("--wire", metavar="FILE", help="the wire file the plant runs")
    ex.add_argument("--dt", type=float, default=0.01, help="sample interval, s")
    ex.add_argument("--hold-min", type=float, default=2.0, help="shortest hold of a level, s")
    ex.add_argument("--hold-max", type=float, default=6.0, help="longest hold of a level, s")
    ex.add_argument("--current-max", type=float, default=1.0, help="full current, A")
    ex.add_argument("--executor", choices=("events", "single"), default="events",
                    help="rclpy executor of the node processes")
    ex.add_argument("--timeout", type=float, default=10.0,
                    help="seconds to wait for a peer before giving up")
    ex.add_argument("--json", action="store_true")
    ex.set_defaults(handler=cmd_excite)


def add_graph_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("through the ROS graph")
    group.add_argument("--executor", choices=("events", "single"), default="events",
                       help="rclpy executor of the node processes")
    group.add_argument("--timeout", type=float, default=10.0,
                       help="seconds to wait for a peer before giving up")
    group.add_argument("--attach", metavar="NAMESPACE",
                       help="run on plant/controller/reference nodes already running under "
                       "NAMESPACE (started with the run's parameters) instead of starting them")


def add_optimise_arguments(parser: argparse.ArgumentParser) -> None:
    from sma_nodes.core.costs import COSTS
    from sma_nodes.core.optimise import MAX_EVALUATIONS, METHODS

    group = parser.add_argument_group("optimiser")
    group.add_argument("--cost", choices=COSTS, default="j1")
    group.add_argument("--starts", type=int, default=8, help="number of starting points")
    group.add_argument("--start", action="append", metavar="KP,KI,KD",
                       help="a given starting point (repeatable); random ones fill up --starts")
    group.add_argument("--seed", type=int, default=1, help="seed of the random starts")
    group.add_argument("--method", choices=METHODS, default="nelder-mead")
    group.add_argument("--max-evaluations", type=int, default=MAX_EVALUATIONS,
                       help="per start (fminsearch: 200 x 3)")
    group.add_argument("--workers", type=int, default=None,
                       help="worker processes for the starts (default: one per core)")


def cmd_params(args: argparse.Namespace) -> int:
    from sma_nodes.nodes.config import params_yaml

    text = params_yaml(config_from_args(args), args.mode)
    if args.out:
        Path(args.out).write_text(text)
    else:
        print(text, end="")
    return 0


def cmd_rig(args: argparse.Namespace) -> int:
    import time

    if not args.bag:
        args.bag = str(Path("bags") / time.strftime("rig_%Y%m%d_%H%M%S"))
    return cmd_simulate(args)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except (SmaError, ValueError, OSError) as error:
        print(f"sma-rig {args.command}: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
