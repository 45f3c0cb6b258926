# Copyright 2026 sma_nodes developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""One function per command: its arguments in (``options`` turns them into what the layers below
take), one call to ``app`` (or ``ros``/``bags``), and what comes back printed (``format``).

The workflows are imported inside each command: ``app.jobs`` loads rclpy, Fast DDS, numba's
kernels and matplotlib on the way (about 1.5 s on the 2-core machine, idle), which ``--help``,
an argument error and every other command must not wait for."""

from __future__ import annotations

import argparse
import sys

from sma_nodes.cli import format as fmt
from sma_nodes.cli import options
from sma_nodes.cli.format import print_json
from sma_nodes.cli.options import config_from_args, external_run, optimise_settings
from sma_nodes.errors import UsageError
from sma_nodes.files import check_new_file, open_new_file


def progress(args: argparse.Namespace):
    """Progress lines to stderr, unless the command prints JSON."""
    if getattr(args, "json", False):
        return lambda _text: None
    return lambda text: print(text, file=sys.stderr, flush=True)


def cmd_simulate(args: argparse.Namespace) -> int:
    from sma_nodes.app import jobs

    options.check_attach(args)
    if args.controller == "external":
        if args.compose:
            raise UsageError("--compose: --controller external is a process of its own, "
                             "it cannot be composed")
        config, namespace, spawn = external_run(args)
        summary = jobs.external_run_job(config, namespace, spawn, args.bag, args.csv,
                                        args.executor, args.timeout, args.force,
                                        live=options.live_view(args))
    else:
        summary = jobs.run_job(config_from_args(args), args.backend, args.bag, args.csv,
                               args.executor, args.timeout, args.attach, force=args.force,
                               compose=args.compose, live=options.live_view(args))
    print_json(summary) if args.json else print(fmt.format_costs(summary))
    return 0


def cmd_rig(args: argparse.Namespace) -> int:
    from sma_nodes.app import jobs

    if args.realtime and args.controller == "external":
        raise UsageError("--realtime: --controller external runs in lockstep only")
    if not 0 <= args.priority <= 99:
        raise UsageError(f"--priority {args.priority}: must be in [0, 99]")
    run = cmd_realtime if args.realtime else cmd_simulate
    options.live_view(args)  # refused before the folder is made
    if args.bag:
        return run(args)
    # a bad run is refused before the folder is made
    external_run(args) if args.controller == "external" else config_from_args(args)
    if args.csv:
        check_new_file(args.csv, "--csv", args.force)
    with jobs.new_run_folder("bags", "rig_%Y%m%d_%H%M%S") as folder:
        args.bag = str(folder)
        return run(args)


def cmd_realtime(args: argparse.Namespace) -> int:
    from sma_nodes.ros.runs import run_realtime

    if args.attach:
        raise UsageError("--realtime starts its own nodes: it cannot --attach")
    summary = run_realtime(config_from_args(args), args.bag, timing=args.timing,
                           priority=args.priority, executor=args.executor,
                           timeout=args.timeout, compose=args.compose,
                           live=options.live_view(args))
    print_json(summary) if args.json else print(fmt.format_realtime(summary))
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    from sma_nodes.nodes.config import params_yaml

    text = params_yaml(config_from_args(args), args.mode)
    if args.out:
        with open_new_file(args.out, "--out", args.force) as out:
            out.write(text)
    else:
        print(text, end="")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from sma_nodes.app.jobs import evaluate_job

    summary = evaluate_job(args.bag, namespace=args.namespace,
                           reference_topic=args.reference_topic,
                           contraction_topic=args.contraction_topic,
                           frequency=args.frequency, cycles=args.cycles,
                           amplitude=args.amplitude, score=args.score)
    print_json(summary) if args.json else print(fmt.format_evaluation(summary))
    return 0


def cmd_bag_recover(args: argparse.Namespace) -> int:
    from sma_nodes.bags.recover import recover_bag

    result = recover_bag(args.bag, args.out)
    print_json(result) if args.json else print(fmt.format_recovered(result))
    return 0


def cmd_bag_layout(args: argparse.Namespace) -> int:
    from sma_nodes.bags.foxglove import layout

    text = layout(args.namespace or "")
    if args.out:
        try:
            with open(args.out, "x", encoding="utf-8") as handle:
                handle.write(text)
        except FileExistsError:
            raise UsageError(f"--out {args.out}: exists; not overwritten") from None
        except OSError as error:
            raise UsageError(f"--out {args.out}: {error.strerror}") from None
    else:
        print(text, end="")
    return 0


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


def cmd_optimise(args: argparse.Namespace) -> int:
    from sma_nodes.app import jobs

    options.check_attach(args)
    if args.require and (args.controller == "external" or args.compare or args.frequencies
                         or args.population or args.population_samples is not None):
        raise UsageError(f"--require {args.require[0]}: bounds a nominal optimisation only "
                         "(not yet --controller external, --compare or robust tuning)")
    if args.controller == "external":
        return cmd_tune_external(args)
    if args.tune:
        raise UsageError(f"--tune {args.tune[0]}: tunes a foreign controller's parameters: "
                         "add --controller external (a registered controller's parameters "
                         "are tuned without it)")
    if args.frequencies or args.population or args.population_samples is not None:
        return cmd_robust(args)
    if args.cluster and (args.journal or args.backend == "graph"):
        raise UsageError(f"--cluster {args.cluster} runs the starts in process on the cluster: "
                         "drop --journal / --backend graph (or give --frequencies)")
    config = config_from_args(args, with_controller=False)
    if args.compare:
        return cmd_compare(args, config)
    summary, best = jobs.optimise_job(config, optimise_settings(args, config), progress(args))
    print_json(summary) if args.json else print(fmt.format_optimum(summary, best))
    return 0


def cmd_tune_external(args: argparse.Namespace) -> int:
    """optimise --controller external: tune the foreign node's parameters through the graph."""
    from sma_nodes.app.jobs import tune_job

    config, settings, spawn = options.tune_settings(args)
    summary = tune_job(config, settings, settings.space, spawn, progress(args))
    print_json(summary) if args.json else print(fmt.format_tuned(summary))
    return 0


def cmd_robust(args: argparse.Namespace) -> int:
    """A robust optimisation over a band of frequencies and a sampled wire population."""
    from sma_nodes.app import jobs
    from sma_nodes.app.reports import format_table

    config = config_from_args(args, with_controller=False)
    settings = options.robust_settings(args, config)
    summary, result = jobs.robust_job(config, settings, args.population, args.cluster,
                                      args.workers, args.journal, args.plot,
                                      progress=not args.json)
    if args.json:
        print_json(summary)
    else:
        print(format_table(result))
        print(fmt.format_runs(summary))
    return 0


def cmd_compare(args: argparse.Namespace, config) -> int:
    from sma_nodes.app.jobs import compare_job

    if args.seeds is None or args.budget is None:
        raise UsageError("--compare needs --seeds N and --budget RUNS")
    summary = compare_job(config, optimise_settings(args, config),
                          [m.strip() for m in args.compare.split(",")], args.seeds,
                          args.budget, args.plot, args.force, progress(args))
    print_json(summary) if args.json else print(fmt.format_comparison(summary))
    return 0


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


def cmd_study(args: argparse.Namespace) -> int:
    from sma_nodes.app.jobs import study_job

    summary = study_job(args.out, args.force, args.starts, args.seed, args.cycles, args.e_star,
                        tuple(n.strip() for n in args.controllers.split(",") if n.strip()),
                        args.wire_file, args.method, args.max_evaluations, args.cluster,
                        args.workers, args.journal, progress=not args.json)
    print_json(summary) if args.json else print(fmt.format_study(summary))
    return 0


def cmd_controllers(args: argparse.Namespace) -> int:
    from sma_nodes.core import controllers

    described = [controllers.get(name).describe() for name in controllers.names()]
    print_json({"controllers": described}) if args.json else print(
        fmt.format_controllers(described))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from sma_nodes.app.bench import run_bench, run_optimiser_suite

    if args.optimiser:
        return run_optimiser_suite(args.optimiser_args)
    figures = run_bench(quick=args.quick, log=progress(args))
    print_json(figures) if args.json else print(fmt.format_figures(figures))
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    from sma_nodes.app.jobs import identify_job
    from sma_nodes.core.identify import Noise

    summary, done = identify_job(
        args.bags, args.fit, args.wire, Noise(args.noise_contraction, args.noise_temperature),
        namespace=args.namespace, out=args.out, report=args.report, starts=args.starts,
        seed=args.seed, max_evaluations=args.max_evaluations, max_step=args.max_step,
        grid=args.grid, progress=progress(args))
    if args.json:
        print_json(summary)
    if not done.result.converged:
        print(f"sma-rig identify: {done.result.message}; nothing written", file=sys.stderr)
        return 1
    if not args.json:
        print(fmt.format_identification(done.result, done.wire_path))
    return 0


def cmd_excite(args: argparse.Namespace) -> int:
    from sma_nodes.app.excite import run_excitation
    from sma_nodes.core.excitation import Excitation
    from sma_nodes.core.wirefile import load_wire

    excitation = Excitation(duration=args.duration, seed=args.seed, hold_min=args.hold_min,
                            hold_max=args.hold_max, current_max=args.current_max)
    done = run_excitation(excitation, args.bag, dt=args.dt,
                          wire_file=load_wire(args.wire) if args.wire else None,
                          executor=args.executor, timeout=args.timeout, progress=progress(args))
    summary = done.summary()
    print_json(summary) if args.json else print(fmt.format_excitation(summary))
    return 0 if summary["equals_in_process"] else 1
