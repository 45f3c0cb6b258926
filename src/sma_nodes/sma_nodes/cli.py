"""``sma-rig``: the command line of the rig (simulate, evaluate, rig, replay, optimise, study,
bench, main). Bad arguments give a one-line error and exit status 2, never a traceback."""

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


def cmd_simulate(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    sinks: list[Callable] = []
    csv = CsvSink(Path(args.csv)) if args.csv else None
    if csv:
        sinks.append(csv)
    if args.backend == "graph":
        from sma_nodes.rig import run_graph

        result = run_graph(config, bag=args.bag, executor=args.executor,
                           timeout=args.timeout)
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
    sim.add_argument("--executor", choices=("events", "single"), default="events",
                     help="rclpy executor of the graph backend's nodes")
    sim.add_argument("--timeout", type=float, default=10.0,
                     help="graph backend: seconds to wait for a peer before giving up")
    sim.set_defaults(handler=cmd_simulate)
    return parser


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
