"""``sma-rig``: the command line of the rig (simulate, evaluate, rig, params, replay, optimise,
study, controllers, bench, main, identify, excite). It parses and prints; the work is done by
``jobs`` and the modules below. Run options are derived from the run schema. Bad arguments
give a one-line error and exit status 2, never a traceback."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from sma_nodes import lifetime
from sma_nodes.core import RunConfig
from sma_nodes.core.timing import TIMINGS
from sma_nodes.errors import SmaError
from sma_nodes.files import check_new_file, check_new_folder, new_folder, open_new_file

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

def _spec_option(group, spec, *aliases: str) -> None:
    """One option derived from a run parameter's declaration (default None: not given)."""
    kwargs = {"dest": spec.dest, "default": None, "help": spec.help(),
              "metavar": spec.name.rpartition(".")[2].upper()}
    if spec.choices:
        kwargs.update(choices=spec.choices, metavar=None)
    else:
        kwargs["type"] = spec.kind if spec.kind is not int else _whole
    group.add_argument(spec.option, *aliases, **kwargs)


def _whole(text: str) -> int:
    try:
        number = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a whole number") from None
    if not math.isfinite(number) or number != int(number):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a whole number")
    return int(number)


def controller_options() -> dict:
    """Controller parameter name -> its Spec and the controllers that have it (one option
    per name across every registered controller)."""
    from sma_nodes.core import controllers

    options: dict[str, tuple] = {}
    for name in controllers.names():
        for spec in controllers.get(name).params.specs():
            first, owners = options.get(spec.name, (spec, ()))
            options[spec.name] = (first, (*owners, name))
    return options


def add_run_arguments(parser: argparse.ArgumentParser, gains: bool = True) -> None:
    """Every run parameter as an option, derived from the run schema: reference, scheme,
    limits, model (and ``--wire FILE``), controller (``--controller``, its parameters,
    ``--set NAME=VALUE``)."""
    from sma_nodes.core.controllers import names
    from sma_nodes.nodes.config import LIMITS, REFERENCE, SCHEME, SURFACE, WIRE

    ref = parser.add_argument_group("reference")
    for spec in REFERENCE:
        _spec_option(ref, spec)
    ref.add_argument("--step", action="store_true", help="a step reference (= --reference step)")
    num = parser.add_argument_group("time stepping")
    for spec in SCHEME:
        _spec_option(num, spec)
    limits = parser.add_argument_group("current limits")
    for spec in LIMITS:
        _spec_option(limits, spec)
    model = parser.add_argument_group("model (wire and FOD surface)")
    model.add_argument("--wire", metavar="FILE", dest="wire_file",
                       help="wire file (sma-rig identify --out, or sma-rig params --wire-file "
                       "format): its wire and surface replace the thesis's; options below "
                       "override single values")
    for spec in (*WIRE, *SURFACE):
        _spec_option(model, spec, *(("--latent-heat",) if spec.name == "wire.latent_heat"
                                    else ()))
    control = parser.add_argument_group("controller (sma-rig controllers lists them)")
    control.add_argument("--controller", default="pid", choices=(*names(), "external"),
                         help="controller plug-in (default pid); external: a node of yours "
                         "that speaks the lockstep contract (README), found under --namespace")
    if gains:
        for name, (spec, owners) in controller_options().items():
            option = "--" + name.replace("_", "-")
            control.add_argument(option, dest=f"controller__{name}", type=float, default=None,
                                 metavar="VALUE",
                                 help=f"{', '.join(owners)}: {spec.help()}")
    control.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                         help="any run parameter by its schema (ROS) name, e.g. "
                         "--set wire.convection=80 --set kp=2 (repeatable)")


def run_values(args: argparse.Namespace, with_controller: bool = True) -> dict:
    """The run parameters given on the command line, by schema name: the wire file's values,
    then the options, then ``--set`` (later wins)."""
    from sma_nodes.core.schema import dump
    from sma_nodes.core.simulate import run_specs

    values: dict = {}
    if getattr(args, "wire_file", None):
        from sma_nodes.core.wirefile import load_wire

        loaded = load_wire(args.wire_file)
        values.update(dump(loaded.wire, "wire."), **dump(loaded.surface, "surface."))
    for spec in run_specs(args.controller):
        given = getattr(args, spec.dest, None)
        if given is not None and spec.name != "controller":
            values[spec.name] = given
    if args.step:
        values["reference"] = "step"
    values["controller"] = args.controller
    if with_controller:
        own = set(values) | {s.name for s in run_specs(args.controller)}
        for key, value in vars(args).items():
            if key.startswith("controller__") and value is not None:
                name = key.removeprefix("controller__")
                if name not in own:
                    raise UsageError(f"--{name.replace('_', '-')} is not a parameter of "
                                     f"{args.controller}")
                values[name] = value
    specs = {s.name: s for s in run_specs(args.controller)}
    for item in args.set:
        name, sep, text = item.partition("=")
        if not sep or name not in specs:
            raise UsageError(f"--set {item}: must be NAME=VALUE with NAME a run parameter of "
                             f"{args.controller} (e.g. {', '.join(list(specs)[-3:])})")
        if name == "controller":
            raise UsageError("--set controller=...: use --controller")
        values[name] = specs[name].parse(text)
    return values


def config_from_args(args: argparse.Namespace, with_controller: bool = True) -> RunConfig:
    values = run_values(args, with_controller)
    if "dt" in values and values.get("scheme", "v-fd") in ("v-fd", "v-rk4", "v-rkfd"):
        raise UsageError(f"--dt applies to the fixed schemes fd and rk4, not "
                         f"{values.get('scheme', 'v-fd')!r}")
    return RunConfig.from_values(values)


# ---------------------------------------------------------------- simulate

def check_attach(args: argparse.Namespace) -> None:
    if getattr(args, "namespace", None) and getattr(args, "controller", "pid") != "external":
        raise UsageError(f"--namespace {args.namespace} is where a foreign controller runs: add "
                         "--controller external (--attach runs on nodes started by hand)")
    if getattr(args, "attach", None) and getattr(args, "backend", "graph") != "graph":
        raise UsageError(f"--attach {args.attach} runs through the ROS graph: add "
                         "--backend graph")


def external_run(args: argparse.Namespace) -> tuple[RunConfig, str, bool]:
    """--controller external: the run's configuration (its controller is the foreign node;
    the PID's defaults stand in), the rig's namespace, whether to start plant and reference."""
    from sma_nodes.ros.external import DEFAULT_NAMESPACE

    if getattr(args, "backend", "graph") != "graph":
        raise UsageError("--controller external runs through the ROS graph: add --backend graph")
    if args.attach and args.namespace and args.attach != args.namespace:
        raise UsageError(f"--attach {args.attach} and --namespace {args.namespace}: give one")
    config = config_from_args(argparse.Namespace(**{**vars(args), "controller": "pid"}),
                              with_controller=False)
    return config, args.attach or args.namespace or DEFAULT_NAMESPACE, not args.attach


def cmd_simulate(args: argparse.Namespace) -> int:
    from sma_nodes.app.jobs import external_run_job, run_job

    check_attach(args)
    if args.controller == "external":
        if args.compose:
            raise UsageError("--compose: --controller external is a process of its own, "
                             "it cannot be composed")
        config, namespace, spawn = external_run(args)
        summary = external_run_job(config, namespace, spawn, args.bag, args.csv, args.executor,
                                   args.timeout)
    else:
        summary = run_job(config_from_args(args), args.backend, args.bag, args.csv,
                          args.executor, args.timeout, args.attach, force=args.force,
                          compose=args.compose)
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
    from sma_nodes.app.jobs import evaluate_job

    summary = evaluate_job(args.bag, namespace=args.namespace,
                           reference_topic=args.reference_topic,
                           contraction_topic=args.contraction_topic,
                           frequency=args.frequency, cycles=args.cycles,
                           amplitude=args.amplitude)
    if args.json:
        print_json(summary)
    else:
        inferred = summary["inferred"]
        print(format_costs(summary))
        print(f"  {inferred['samples']} samples of {inferred['topics']['reference']} and "
              f"{inferred['topics']['contraction']}, stamped {inferred['stamping']}; "
              f"reference: {inferred['reference_source']}")
        if "partial" in inferred:
            print(f"  scored: {inferred['partial']}")
    return 0


def cmd_bag_recover(args: argparse.Namespace) -> int:
    from sma_nodes.bags.recover import recover_bag

    result = recover_bag(args.bag, args.out)
    if args.json:
        print_json(result)
    else:
        print(f"recovered {result['messages']} messages from {result['chunks']} complete "
              f"chunk(s) into {result['bag']} ({result['lost_bytes']} byte(s) of the torn "
              f"end dropped); {result['source']} is unchanged")
    return 0


def cmd_bag_layout(args: argparse.Namespace) -> int:
    from sma_nodes.bags.foxglove import layout

    text = layout(args.namespace)
    if args.out:
        try:
            with open(args.out, "x", encoding="utf-8") as handle:
                handle.write(text)
        except FileExistsError:
            raise UsageError(f"--out {args.out}: exists; not overwritten") from None
    else:
        print(text, end="")
    return 0


# ---------------------------------------------------------------- optimise

def optimise_settings(args: argparse.Namespace, config: RunConfig):
    from sma_nodes.app.optimise import OptimiseSettings, search_space

    space = search_space(config, getattr(args, "bounds", None) or ())
    given = []
    for text in args.start or ():
        try:
            point = [float(v) for v in text.split(",")]
        except ValueError:
            point = None
        if point is None or len(point) != space.size:
            raise UsageError(f"--start {text}: {config.controller_name} takes "
                             f"{','.join(n.upper() for n in space.names)}")
        given.append(space.check(point, "--start"))
    return OptimiseSettings(
        cost=args.cost, starts=args.starts, seed=args.seed, given=given, method=args.method,
        max_evaluations=args.max_evaluations, backend=getattr(args, "backend", "inproc"),
        journal=args.journal, bag_dir=getattr(args, "bag_dir", "bags"), workers=args.workers,
        executor=getattr(args, "executor", "events"), timeout=getattr(args, "timeout", 10.0),
        rig_namespace=getattr(args, "attach", None) if args.backend == "graph" else None,
        cluster=getattr(args, "cluster", None), space=space,
        compose=getattr(args, "compose", False))


def tune_dimension(spec: str):
    """``--tune NAME:LOW:HIGH[:SCALE]`` -> a Dimension of the search space."""
    from sma_nodes.core.space import SCALES, Dimension

    parts = spec.split(":")
    try:
        if len(parts) not in (3, 4) or not parts[0]:
            raise ValueError
        low, high = float(parts[1]), float(parts[2])
    except ValueError:
        raise UsageError(f"--tune {spec!r}: expected NAME:LOW:HIGH[:{'|'.join(SCALES)}]") from None
    return Dimension(parts[0], low, high, parts[3] if len(parts) == 4 else "linear")


def cmd_tune_external(args: argparse.Namespace) -> int:
    """optimise --controller external: tune the foreign node's parameters through the graph."""
    from sma_nodes.app.jobs import tune_job
    from sma_nodes.app.optimise import OptimiseSettings
    from sma_nodes.core.space import SearchSpace

    config, namespace, spawn = external_run(args)
    if not args.tune:
        raise UsageError("--controller external: name the parameters to tune with "
                         "--tune NAME:LOW:HIGH (repeatable)")
    if args.journal:
        raise UsageError("--journal is not available with --controller external yet")
    if args.bounds or args.compare:
        raise UsageError("--bounds and --compare are for registered controllers: with "
                         "--controller external, --tune NAME:LOW:HIGH sets the bounds")
    space = SearchSpace(tuple(tune_dimension(spec) for spec in args.tune))
    if len(set(space.names)) < space.size:
        raise UsageError(f"--tune names a parameter twice: {', '.join(space.names)}")
    try:
        given = [space.check([float(v) for v in s.split(",")], "--start")
                 for s in args.start or []]
    except ValueError:
        raise UsageError(f"--start takes {','.join(space.names)}, got {args.start}") from None
    settings = OptimiseSettings(
        cost=args.cost, starts=args.starts, seed=args.seed, given=given, method=args.method,
        max_evaluations=args.max_evaluations, backend="graph", bag_dir=args.bag_dir,
        executor=args.executor, timeout=args.timeout, rig_namespace=namespace)
    report = ((lambda text: None) if args.json else
              (lambda text: print(text, file=sys.stderr, flush=True)))
    summary = tune_job(config, settings, space, spawn, report)
    if args.json:
        print_json(summary)
    else:
        values = " ".join(f"{n}={v:.6g}" for n, v in summary["parameters"].items())
        print(f"best parameters of {summary['controller']['node']}: {values}; "
              f"{args.cost.upper()} = {summary['cost']:.6g}, e_n = {summary['normalized']:.6g} "
              f"({summary['evaluations']} runs, {summary['wall_time_s']:.1f} s)")
    return 0


def cmd_optimise(args: argparse.Namespace) -> int:
    from sma_nodes.app.jobs import optimise_job

    check_attach(args)
    if args.controller == "external":
        return cmd_tune_external(args)
    if args.tune:
        raise UsageError("--tune tunes a foreign controller's parameters: add --controller "
                         "external (a registered controller's parameters are tuned without it)")
    if args.frequencies or args.population or args.population_samples is not None:
        return cmd_robust(args)
    if args.cluster and (args.journal or args.backend == "graph"):
        raise UsageError(f"--cluster {args.cluster} runs the starts in process on the cluster: "
                         "drop --journal / --backend graph (or give --frequencies)")
    config = config_from_args(args, with_controller=False)
    if args.compare:
        return compare_methods(args, config)
    report = ((lambda text: None) if args.json else
              (lambda text: print(text, file=sys.stderr, flush=True)))
    summary, best = optimise_job(config, optimise_settings(args, config), report)
    if args.json:
        print_json(summary)
    else:
        values = " ".join(f"{n}={v:.6g}" for n, v in best.controller.as_dict().items())
        print(f"best {config.controller_name} ({args.method}): {values}; {args.cost.upper()} = "
              f"{summary['cost']:.6g}, e_n = {summary['normalized']:.6g} "
              f"({summary['evaluations']} runs, {summary['wall_time_s']:.1f} s)")
    return 0


def float_list(option: str, text: str | None) -> tuple[float, ...]:
    if not text:
        return ()
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{option} takes comma-separated numbers, got {text!r}") from None


def cmd_robust(args: argparse.Namespace) -> int:
    """A robust optimisation over a band of frequencies and a sampled wire population."""
    from dataclasses import asdict

    from sma_nodes.app.reports import format_table, plot_robust
    from sma_nodes.app.robust import Population, RobustSettings, load_population, robust_study
    from sma_nodes.engine.tracking import study_pool

    if args.backend == "graph":
        raise UsageError("--frequencies/--population run in process or on --cluster, not "
                         "through --backend graph")
    if args.plot and Path(args.plot).exists():
        raise UsageError(f"--plot {args.plot} exists: not overwritten (choose another path)")
    config = config_from_args(args, with_controller=False)
    if config.reference.kind != "square":
        raise UsageError("--frequencies/--population need a square wave, not a step")
    given = tuple(tuple(float(v) for v in x) for x in optimise_settings(args, config).given)
    settings = RobustSettings(
        float_list("--frequencies", args.frequencies) or (config.reference.frequency,),
        cost=args.cost, aggregate=args.aggregate,
        weights=float_list("--weights", args.weights) or None, risk=args.risk,
        seed=args.seed,
        samples=16 if args.population_samples is None else args.population_samples,
        starts=args.starts, given=given, method=args.method,
        max_evaluations=args.max_evaluations, compare=not args.robust_only)
    population = load_population(args.population) if args.population else Population()
    # the journal is of one problem; more (or other) starts reuse the searches it holds
    problem = {k: v for k, v in asdict(settings).items() if k not in ("starts", "given",
                                                                      "compare")}
    header = {"settings": problem, "config": config.describe(),
              "population": population.describe()}
    with study_pool(args.cluster, args.workers, args.journal, header,
                    progress=not args.json) as pool:
        result = robust_study(config, settings, population, pool)
        reused = pool.reused
    summary = {**result.summary(), "reused_from_journal": reused}
    if args.plot:
        summary["plot"] = str(plot_robust(result, args.plot))
    if args.json:
        print_json(summary)
    else:
        print(format_table(result))
        print(f"{result.runs:,} runs in {result.wall_time_s:.1f} s"
              + (f"; plot: {summary['plot']}" if args.plot else ""))


def compare_methods(args: argparse.Namespace, config: RunConfig) -> int:
    from sma_nodes.app.optimise import run_comparison
    from sma_nodes.app.reports import plot_comparison
    from sma_nodes.core.optimise import check_budget, check_method

    if args.backend != "inproc" or args.journal:
        raise UsageError("--compare runs in process: drop --backend graph and --journal")
    if args.seeds is None or args.budget is None:
        raise UsageError("--compare needs --seeds N and --budget RUNS")
    methods = tuple(check_method(m.strip()) for m in args.compare.split(","))
    check_budget(args.seeds, "seeds")
    check_budget(args.budget, "budget")
    plot = Path(args.plot or f"compare_{args.cost}.png")
    if plot.exists() and not args.force:
        raise UsageError(f"--plot {plot} exists: choose another file or add --force")
    settings = optimise_settings(args, config)
    if not args.json:
        print(f"comparing {', '.join(methods)} on {args.cost.upper()} "
              f"({config.controller_name}): {args.seeds} seeds x at most {args.budget} runs "
              "each", file=sys.stderr, flush=True)
    comparison = run_comparison(config, settings, methods, args.seeds, args.budget)
    reference = config.reference
    plot_comparison(comparison, plot, title=f"{args.cost.upper()}, " + (
        f"{reference.frequency:g} Hz, {reference.cycles} cycles"
        if hasattr(reference, "cycles") else "step"))
    summary = {**comparison.summary(), "cost_function": args.cost,
               "controller": config.controller_name, "plot": str(plot),
               "reference": config.reference.describe()}
    if args.json:
        print_json(summary)
        return 0
    print(f"best known e_n {summary['best_known']:.6g}; runs to within "
          f"{100 * comparison.tolerance:g} % of it, median over {args.seeds} seeds "
          f"(budget {args.budget} runs)")
    print(f"{'method':24s}{'runs to 1 %':>12s}{'reached':>9s}{'final e_n median':>18s}"
          f"{'[min, max]':>22s}{'runs':>7s}{'wall s':>8s}")
    for method, m in summary["methods"].items():
        runs = "-" if m["runs_to_within_median"] is None else f"{m['runs_to_within_median']:.0f}"
        spread = f"[{m['final_min']:.5g}, {m['final_max']:.5g}]"
        print(f"{method:24s}{runs:>12s}{m['reached']:>9s}{m['final_median']:18.6g}"
              f"{spread:>22s}{m['runs_median']:7.0f}{m['wall_time_median_s']:8.1f}")
    print(f"plot: {plot}")
    return 0


# ---------------------------------------------------------------- main job

def cmd_main(args: argparse.Namespace) -> int:
    """Optimise one frequency in process, verify the optimum through the ROS graph with the
    run recorded to bags/, evaluate that bag offline, print all next to the thesis's row."""
    from sma_nodes.app.jobs import main_job

    config = config_from_args(args, with_controller=False)
    lines, agree = main_job(config, optimise_settings(args, config), args.bag_dir,
                            args.executor, args.timeout, args.attach, args.compose,
                            lambda text: print(text, flush=True))
    print("\n".join(lines))
    return 0 if agree else 1


# ---------------------------------------------------------------- study

def cmd_study(args: argparse.Namespace) -> int:
    from sma_nodes.app.reports import write_report
    from sma_nodes.app.study import run_study

    e_star = dict.fromkeys(("j1", "j2", "j3"), args.e_star) if args.e_star else None
    from sma_nodes.engine.parallel import check_workers

    check_workers(args.workers)
    if not args.force:
        check_new_folder(args.out, "--out")

    names = tuple(n.strip() for n in args.controllers.split(",") if n.strip())
    if not names or len(set(names)) != len(names):
        raise UsageError(f"--controllers {args.controllers}: a comma-separated list of "
                         "distinct controllers")
    from sma_nodes.core import controllers

    for name in names:
        controllers.get(name)
    model = config_from_args(args, with_controller=False) if args.wire_file else None
    from sma_nodes.engine.tracking import study_pool

    header = {"study": {"starts": args.starts, "seed": args.seed, "cycles": args.cycles,
                        "controllers": list(names), "wire": args.wire_file}}
    with study_pool(args.cluster, args.workers, args.journal, header,
                    progress=not args.json) as pool:
        study = run_study(starts=args.starts, seed=args.seed, cycles=args.cycles,
                          e_star=e_star, controllers=names, pool=pool, method=args.method,
                          max_evaluations=args.max_evaluations,
                          wire=model.wire if model else None,
                          surface=model.surface if model else None)
    report = write_report(study, Path(args.out), cycles=args.cycles)
    pid = study.rows_of("pid")
    summary = {"report": str(report), "method": study.method,
               "wall_time_s": study.wall_time_s, "runs": study.runs,
               "rows": len(study.rows), "controllers": list(names),
               "meets_bar": all(r.meets_bar for r in pid),
               "beats_printed": sum(r.beats_printed for r in pid),
               "bandwidth": {cost: {n: c["bandwidth"] for n, c in study.comparison(cost).items()}
                             for cost in study.frequencies}}
    if args.json:
        print_json(summary)
    else:
        text = (f"report: {report} ({study.method}, {study.runs} runs in "
                f"{study.wall_time_s:.1f} s")
        if pid:
            text += (f"; every PID row {'meets' if summary['meets_bar'] else 'does NOT meet'} "
                     f"the bar; {summary['beats_printed']}/{len(pid)} rows beat the printed e_n")
        print(text + ")")
        if len(names) > 1:
            for cost, widths in summary["bandwidth"].items():
                print(f"  {cost.upper()} bandwidth: " + ", ".join(
                    f"{n} {w if w is not None else 'none'} Hz" for n, w in widths.items()))
    return 0


# ---------------------------------------------------------------- controllers

def cmd_controllers(args: argparse.Namespace) -> int:
    from sma_nodes.core import controllers

    described = [controllers.get(name).describe() for name in controllers.names()]
    if args.json:
        print_json({"controllers": described})
        return 0
    for spec in described:
        print(f"{spec['name']}: {spec['description']} ({spec['module']})")
        for p in spec["parameters"]:
            unit = f" {p['unit']}" if p["unit"] else ""
            print(f"  {p['name']:8s} default {p['default']:<8g} range [{p['low']:g}, "
                  f"{p['high']:g}]{unit}, search {p['scale']} (starts up to "
                  f"{p['start_high']:g}): {p['description']}")
    return 0


# ---------------------------------------------------------------- bench

def cmd_bench(args: argparse.Namespace) -> int:
    from sma_nodes.app.bench import run_bench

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
    from sma_nodes.bags.reader import read_bag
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
    from sma_nodes.app.identify import run_identify
    from sma_nodes.core.identify import Noise, parse_fit
    from sma_nodes.core.wirefile import WireFile, load_wire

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
    from sma_nodes.app.excite import run_excitation
    from sma_nodes.core.excitation import Excitation
    from sma_nodes.core.wirefile import load_wire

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
    from sma_nodes.core.optimise import METHODS

    parser = _Parser(prog="sma-rig", description=__doc__)
    parser.add_argument("--plugin", action="append", metavar="MODULE",
                        help="import a module that registers controllers (repeatable)")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = commands.add_parser("simulate", help="one closed-loop run; print its costs")
    add_run_arguments(sim)
    sim.add_argument("--json", action="store_true", help="print one JSON object")
    sim.add_argument("--csv", metavar="PATH", help="write the trajectory t,r,y,T,i")
    sim.add_argument("--bag", metavar="PATH", help="record the run as a rosbag2/MCAP bag "
                     "(a new folder)")
    sim.add_argument("--force", action="store_true", help="replace an existing --csv file")
    sim.add_argument("--backend", choices=("inproc", "graph"), default="inproc",
                     help="in process, or through the ROS graph (separate node processes)")
    add_graph_arguments(sim)
    sim.set_defaults(handler=cmd_simulate)

    rig = commands.add_parser("rig", help="one run through the ROS graph (three node "
                              "processes), recorded to a bag")
    add_run_arguments(rig)
    rig.add_argument("--json", action="store_true")
    rig.add_argument("--csv", metavar="PATH")
    rig.add_argument("--bag", metavar="PATH", help="bag folder, new (default "
                     "bags/rig_<time>)")
    rig.add_argument("--force", action="store_true", help="replace an existing --csv file")
    add_graph_arguments(rig)
    realtime = rig.add_argument_group("real time")
    realtime.add_argument("--realtime", action="store_true",
                          help="run on the wall clock (mode:=realtime) at the scheme's dt and "
                          "report the period statistics instead of a lockstep run's costs")
    realtime.add_argument("--timing", choices=TIMINGS, default="thread",
                          help="what paces the plant: a thread sleeping to absolute deadlines "
                          "(clock_nanosleep) or an rclpy timer")
    realtime.add_argument("--priority", type=int, default=0, metavar="1-99",
                          help="SCHED_FIFO priority of the plant's timing thread (needs the "
                          "privilege; default 0: normal scheduling)")
    rig.set_defaults(handler=cmd_rig, backend="graph")

    par = commands.add_parser("params", help="a ROS 2 parameters file that sets plant, "
                              "controller and reference up for a run (for ros2 run ... "
                              "--params-file, then rig --attach)")
    add_run_arguments(par)
    par.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    par.add_argument("--out", metavar="FILE", help="write it here instead of printing it")
    par.add_argument("--force", action="store_true", help="replace an existing --out file")
    par.set_defaults(handler=cmd_params)

    ev = commands.add_parser("evaluate", help="J1, J2, J3 of a recorded run, from its bag "
                             "(any rig's: MCAP or SQLite3, grid or receipt stamps)")
    ev.add_argument("bag", help="bag folder or one of its files")
    ev.add_argument("--namespace", help="the rig's namespace, if the bag holds several")
    ev.add_argument("--reference-topic", metavar="TOPIC", help="default: */reference")
    ev.add_argument("--contraction-topic", metavar="TOPIC", help="default: */contraction")
    wave = ev.add_argument_group("square wave (default: the run record, else recovered "
                                 "from the recorded reference)")
    wave.add_argument("--frequency", type=float, help="Hz")
    wave.add_argument("--cycles", type=int)
    wave.add_argument("--amplitude", type=float, help="q, mm")
    ev.add_argument("--json", action="store_true")
    ev.set_defaults(handler=cmd_evaluate)

    bag = commands.add_parser("bag", help="bag tools: recover an unfinished bag, a Foxglove "
                              "layout")
    bag_commands = bag.add_subparsers(dest="bag_command", required=True, parser_class=_Parser)
    rec = bag_commands.add_parser("recover", help="rebuild a bag whose recorder died (every "
                                  "complete chunk; the source is left as it is)")
    rec.add_argument("bag", help="the unfinished bag folder or .mcap file")
    rec.add_argument("--out", help="new bag folder (default: BAG_recovered)")
    rec.add_argument("--json", action="store_true")
    rec.set_defaults(handler=cmd_bag_recover)
    lay = bag_commands.add_parser("layout", help="the Foxglove layout for a rig's topics")
    lay.add_argument("--namespace", default="", help="the rig's namespace, e.g. /rig1")
    lay.add_argument("--out", metavar="FILE", help="write it here (a new file)")
    lay.set_defaults(handler=cmd_bag_layout)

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

    opt = commands.add_parser("optimise", help="optimal controller parameters for one cost and "
                              "reference (--controller NAME, default pid)")
    add_run_arguments(opt, gains=False)
    add_optimise_arguments(opt)
    opt.add_argument("--backend", choices=("inproc", "graph"), default="inproc",
                     help="graph: every evaluation is a rig run through ROS, recorded, and its "
                     "cost read back from the bag")
    opt.add_argument("--bag-dir", default="bags", help="graph backend: where the bags go")
    add_graph_arguments(opt)
    opt.add_argument("--tune", action="append", metavar="NAME:LOW:HIGH[:SCALE]",
                     help="--controller external: a double parameter of the node to tune, "
                     "within [LOW, HIGH] (scale linear or log0; repeatable; --start then "
                     "takes the values in this order)")
    opt.add_argument("--journal", metavar="PATH", help="record every evaluation (robust: "
                     "every finished search); an interrupted optimisation resumes from it")
    add_cluster_argument(opt)
    add_robust_arguments(opt)
    opt.add_argument("--json", action="store_true")
    cmp = opt.add_argument_group("comparing methods (sample efficiency)")
    cmp.add_argument("--compare", metavar="METHODS",
                     help="comma-separated methods to compare on this problem instead of "
                     "optimising, e.g. nelder-mead,differential-evolution,cma,tpe")
    cmp.add_argument("--seeds", type=int, default=None,
                     help="--compare: seeds per method (--seed, --seed + 1, ...)")
    cmp.add_argument("--budget", type=int, default=None,
                     help="--compare: runs each search may spend")
    cmp.add_argument("--force", action="store_true", help="--compare: overwrite --plot")
    opt.set_defaults(handler=cmd_optimise)

    st = commands.add_parser("study", help="re-optimise Tables 6.1-6.3, cross-evaluate, "
                             "bandwidths, report with plots")
    st.add_argument("--out", default="report", help="report folder (new or empty)")
    st.add_argument("--force", action="store_true", help="write into an existing --out folder")
    st.add_argument("--starts", type=int, default=8)
    st.add_argument("--seed", type=int, default=1)
    st.add_argument("--method", choices=METHODS, default="nelder-mead",
                    help="search method of every row")
    st.add_argument("--max-evaluations", type=int, default=None,
                    help="nelder-mead: per start (600); a global method: its whole search "
                    "(default: the method's budget)")
    st.add_argument("--cycles", type=int, default=5)
    st.add_argument("--workers", type=int, default=None)
    st.add_argument("--e-star", type=float, default=None,
                    help="e* of the bandwidth for every cost (default 0.5 J1, 0.05 J2/J3)")
    st.add_argument("--controllers", default="pid", metavar="NAME,...",
                    help="controllers to optimise and compare side by side, e.g. "
                    "pid,sliding-mode,inverse-pid (default pid)")
    st.add_argument("--wire", metavar="FILE", dest="wire_file", help="wire file to study")
    st.add_argument("--journal", metavar="PATH", help="record every finished task; a stopped "
                    "study run again with it resumes where it was")
    add_cluster_argument(st)
    st.add_argument("--json", action="store_true")
    st.set_defaults(handler=cmd_study, controller="pid", step=False, set=[])

    ctl = commands.add_parser("controllers", help="the registered controllers, their "
                              "parameters with ranges, units and search scales")
    ctl.add_argument("--json", action="store_true")
    ctl.set_defaults(handler=cmd_controllers)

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
    group.add_argument("--namespace", metavar="NS",
                       help="--controller external: plant and reference start under NS, where "
                       "your controller runs (default /rig)")
    group.add_argument("--compose", action="store_true",
                       help="run plant, controller, reference and recorder as nodes of this one "
                       "process on one executor (as a component container would) instead of "
                       "node processes")



def add_cluster_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="run on Dask: local:N (a local cluster of N worker processes) "
                        "or tcp://HOST:PORT (a scheduler started with 'dask scheduler')")


def add_robust_arguments(parser: argparse.ArgumentParser) -> None:
    from sma_nodes.app.robust import AGGREGATES, RISKS

    group = parser.add_argument_group("robust: a band of frequencies, a population of wires")
    group.add_argument("--frequencies", metavar="F1,F2,...",
                       help="the band, Hz (default: --frequency)")
    group.add_argument("--aggregate", choices=AGGREGATES, default="mean",
                       help="of e_n over the band, per wire")
    group.add_argument("--weights", metavar="W1,W2,...", help="--aggregate weighted: one "
                       "weight a frequency")
    group.add_argument("--population", metavar="FILE", help="a population file (tolerances) "
                       "or a fitted wire file (its standard errors); default: the thesis's "
                       "wire, diameter +-5 %%, convection +-20 %%, ambient 20-30 °C")
    group.add_argument("--population-samples", type=int, metavar="N",
                       help="wires drawn (seeded by --seed; default 16)")
    group.add_argument("--risk", default="mean", help=f"over the wires: {RISKS}")
    group.add_argument("--robust-only", action="store_true", help="skip the nominal and "
                       "per-frequency optima it is compared with")
    group.add_argument("--plot", metavar="PNG", help="robust: e_n against frequency for the "
                       "robust and the nominal controller, with the population's band; "
                       "--compare: e_n against runs (default compare_<cost>.png); never "
                       "overwritten (--compare: unless --force)")


def add_optimise_arguments(parser: argparse.ArgumentParser) -> None:
    from sma_nodes.core.costs import COSTS
    from sma_nodes.core.optimise import BUDGETS, METHODS

    budgets = ", ".join(f"{m} {n}" for m, n in BUDGETS.items() if m != "nelder-mead")

    group = parser.add_argument_group("optimiser")
    group.add_argument("--cost", choices=COSTS, default="j1")
    group.add_argument("--starts", type=int, default=8, help="number of starting points")
    group.add_argument("--start", action="append", metavar="X1,X2,...",
                       help="a given starting point, the controller's parameters in order "
                       "(pid: KP,KI,KD; repeatable); random ones fill up --starts")
    group.add_argument("--seed", type=int, default=1, help="seed of the random starts")
    group.add_argument("--method", choices=METHODS, default="nelder-mead",
                       help="nelder-mead (multi-start, the thesis's) or a global search")
    group.add_argument("--max-evaluations", type=int, default=None,
                       help="nelder-mead: per start (fminsearch: 200 x 3 = 600); a global "
                       f"method: its whole search (defaults {budgets})")
    group.add_argument("--bounds", action="append", metavar="NAME=LOW:HIGH",
                       help="search NAME only within [LOW, HIGH] (repeatable; default: the "
                       "controller's declared bounds, see sma-rig controllers)")
    group.add_argument("--workers", type=int, default=None,
                       help="worker processes for the starts (default: one per core)")


def cmd_params(args: argparse.Namespace) -> int:
    from sma_nodes.nodes.config import params_yaml

    text = params_yaml(config_from_args(args), args.mode)
    if args.out:
        with open_new_file(args.out, "--out", args.force) as out:
            out.write(text)
    else:
        print(text, end="")
    return 0


def cmd_rig(args: argparse.Namespace) -> int:
    import time

    if args.realtime and args.controller == "external":
        raise UsageError("--realtime: --controller external runs in lockstep only")
    run = cmd_realtime if args.realtime else cmd_simulate
    if args.bag:
        return run(args)
    # a bad run is refused before the folder is made
    external_run(args) if args.controller == "external" else config_from_args(args)
    if args.csv:
        check_new_file(args.csv, "--csv", args.force)
    args.bag = str(new_folder("bags", time.strftime("rig_%Y%m%d_%H%M%S")))
    try:
        return run(args)
    except BaseException:
        from sma_nodes.files import remove_if_empty

        remove_if_empty(args.bag)
        raise


def cmd_realtime(args: argparse.Namespace) -> int:
    from sma_nodes.ros.runs import run_realtime

    if args.attach:
        raise UsageError("--realtime starts its own nodes: it cannot --attach")
    if not 0 <= args.priority <= 99:
        raise UsageError(f"--priority {args.priority}: must be in [0, 99]")
    config = config_from_args(args)
    summary = run_realtime(config, args.bag, timing=args.timing, priority=args.priority,
                           executor=args.executor, timeout=args.timeout, compose=args.compose)
    if args.json:
        print_json(summary)
    else:
        print(format_realtime(summary))
    return 0


def format_realtime(summary: dict) -> str:
    stats = summary["realtime"]

    def line(name: str, figures: dict) -> str:
        if figures["p50_ms"] is None:
            return f"{name:22s} -"
        return (f"{name:22s} p50 {figures['p50_ms']:.3f} ms, p99 {figures['p99_ms']:.3f} ms, "
                f"max {figures['max_ms']:.3f} ms")

    answered = stats["answered_fraction"]
    return "\n".join([
        f"realtime run at {stats['period_nominal_ms']:g} ms ({summary['timing']}), "
        f"{stats['steps']} steps in {stats['wall_s']:.3f} s wall, {stats['sim_s']:.3f} s sim "
        f"(drift {stats['drift'] or 0:.2e})",
        line("step period", stats["period"]), line("period error", stats["period_error"]),
        line("answer latency", stats["answer_latency"]),
        f"{'answered in time':22s} {stats['answered']} of {stats['steps']} "
        f"({(answered or 0) * 100:.2f} %)",
        f"{'missed deadlines':22s} {stats['missed']}; late steps {stats['late']} "
        f"(> 10 % of a period)",
        f"bag: {summary['bag']}"])


def load_plugins(argv: Sequence[str]) -> None:
    """Import the modules named by ``--plugin MODULE`` before the parser is built, so that the
    controllers they register have their options."""
    from sma_nodes.core.controllers import load_plugin

    for k, item in enumerate(argv):
        if item == "--plugin" and k + 1 < len(argv):
            load_plugin(argv[k + 1])
        elif item.startswith("--plugin="):
            load_plugin(item.partition("=")[2])


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; SIGINT and SIGTERM stop a command cleanly (bag finished, nodes
    stopped) with status 130 / 143 and one line."""
    with lifetime.signals_as_exceptions():
        command = "sma-rig"
        try:
            argv = list(sys.argv[1:] if argv is None else argv)
            load_plugins(argv)
            args = build_parser().parse_args(argv)
            command = f"sma-rig {args.command}"
            return args.handler(args)
        except (SmaError, ValueError, OSError) as error:
            print(f"{command}: error: {error}", file=sys.stderr)
            return EXIT_USAGE
        except MemoryError:
            print(f"{command}: error: out of memory (a run this long does not fit)",
                  file=sys.stderr)
            return EXIT_USAGE
        except BaseException as error:
            # the signal itself, or what it became inside an extension (an ImportError out
            # of an interrupted import, say)
            if not isinstance(error, KeyboardInterrupt) and lifetime.signalled() is None:
                raise
            status = (lifetime.exit_status(error) if isinstance(error, KeyboardInterrupt)
                      else 128 + lifetime.signalled())
            print(f"{command}: stopped by {signal_name(status)}", file=sys.stderr)
            return status


def signal_name(status: int) -> str:
    import signal

    return signal.Signals(status - 128).name


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
