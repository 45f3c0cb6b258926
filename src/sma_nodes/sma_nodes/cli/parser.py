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

"""The command line's parser: every command and option of ``sma-rig``. Run options are derived
from the run schema (``core.schema`` specs: name, type, default, range, unit, help), controller
options from the registered controllers; each command's handler is the name of its function in
``commands``, which is imported only once the arguments parse (``--help`` and an argument error
never load the workflows)."""

from __future__ import annotations

import argparse
import math
import re

from sma_nodes import topics
from sma_nodes.app.robust import AGGREGATES, RISKS
from sma_nodes.core import controllers
from sma_nodes.core.bench import GROUPS, SCORES
from sma_nodes.core.costs import COSTS
from sma_nodes.core.identify import DEFAULT_FIT, FITTABLE, GRIDS, Noise
from sma_nodes.core.optimise import BUDGETS, DEFAULT_METHOD, METHODS
from sma_nodes.core.response import REQUIRABLE
from sma_nodes.core.schema import specs
from sma_nodes.core.timing import TIMINGS
from sma_nodes.errors import ParameterError
from sma_nodes.nodes.config import LIMITS, REFERENCE, SCHEME, SURFACE, WIRE

EXIT_USAGE = 2
DESCRIPTION = ("the rig of an SMA wire: simulate, run through ROS, record and evaluate bags, "
               "optimise controllers, study, identify a wire")


def one_line(message: str) -> str:
    r"""An error message as one line: a typed value's newline, tab or other control character
    is shown escaped (``\n``), not printed."""
    return re.sub(r"[\x00-\x1f\x7f]", lambda m: repr(m.group())[1:-1], message)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message; an empty value is refused naming its option
    (never taken as "not given"), and ``-inf``, ``-1e5`` are values, not options."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(
            r"^-(\d|\.\d)|^-(inf|infinity|nan)$", re.IGNORECASE)  # also -1,0,0 (no option
        # starts with a digit)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {one_line(message)}\n")

    def _get_value(self, action, arg_string):  # every option's and argument's value
        if (isinstance(arg_string, str) and not arg_string.strip()
                and action.nargs != argparse.PARSER):  # a command's own parser checks its words
            raise argparse.ArgumentError(action, f"{arg_string!r}: an empty value (give one, "
                                         "or leave the option out)")
        return super()._get_value(action, arg_string)


# ---------------------------------------------------------------- shared argument groups

def _spec_option(group, spec, *aliases: str) -> None:
    """One option derived from a run parameter's declaration (default None: not given)."""
    kwargs = {"dest": spec.dest, "default": None, "help": spec.help(),
              "metavar": spec.name.rpartition(".")[2].upper()}
    if spec.choices:
        kwargs.update(choices=spec.choices, metavar=None)
    else:
        kwargs["type"] = {int: _whole, float: _real}.get(spec.kind, spec.kind)
    group.add_argument(spec.option, *aliases, **kwargs)


def _real(text: str) -> float:
    """A float option: a number that fits a double (``1e400`` is refused, not taken as inf)."""
    number = float(text)  # a ValueError: argparse's "invalid float value: 'x'"
    if math.isinf(number) and "inf" not in text.lower():
        raise argparse.ArgumentTypeError(f"{text!r}: out of the range of a double")
    return number


_real.__name__ = "float"  # argparse names the type in its message


def _timeout(text: str) -> float:
    """Seconds to wait for a peer or subscriber: in [0.01, 3600] (as the nodes declare it),
    checked also where the option is not used (an in-process run)."""
    seconds = _real(text)
    if not (math.isfinite(seconds) and 0.01 <= seconds <= 3600.0):
        raise argparse.ArgumentTypeError(f"timeout = {seconds!r}: must be in [0.01, 3600] s")
    return seconds


def _port(text: str) -> int:
    """A TCP port, 0-65535 (0: any free one)."""
    port = int(text)  # a ValueError: argparse's "invalid int value: 'x'"
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port = {port}: must be in [0, 65535]")
    return port


_port.__name__ = "int"


def _rate(text: str) -> float:
    """A rate in Hz, as the live node declares its max_rate: in [0.01, 100000]."""
    rate = _real(text)
    if not (math.isfinite(rate) and 0.01 <= rate <= 100000.0):
        raise argparse.ArgumentTypeError(f"rate = {rate!r}: must be in [0.01, 100000] Hz")
    return rate


def _namespace(text: str) -> str:
    try:
        return topics.check_namespace(text)
    except ParameterError as error:
        raise argparse.ArgumentTypeError(f"{text!r}: {error.reason}") from None


def _topic(text: str) -> str:
    try:
        return topics.check_topic(text)
    except ParameterError as error:
        raise argparse.ArgumentTypeError(f"{text!r}: {error.reason}") from None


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
    for name, cls in GROUPS.items():  # the bench's imperfections (docs/bench.md), all off
        group = parser.add_argument_group(f"bench: {name} (docs/bench.md; default: perfect)")
        for spec in specs(cls):
            _spec_option(group, spec)
    control = parser.add_argument_group("controller (sma-rig controllers lists them)")
    control.add_argument("--controller", default="pid", choices=(*controllers.names(), "external"),
                         help="controller plug-in (default pid); external: a node of yours "
                         "that speaks the lockstep contract (docs/foreign-controllers.md), "
                         "found under --namespace")
    if gains:
        for name, (spec, owners) in controller_options().items():
            option = "--" + name.replace("_", "-")
            control.add_argument(option, dest=f"controller__{name}", type=_real, default=None,
                                 metavar="VALUE",
                                 help=f"{', '.join(owners)}: {spec.help()}")
    control.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                         help="any run parameter by its schema (ROS) name, e.g. "
                         "--set wire.convection=80 --set kp=2 (repeatable)")


def add_graph_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("through the ROS graph")
    group.add_argument("--executor", choices=("events", "single"), default="events",
                       help="rclpy executor of the node processes")
    group.add_argument("--timeout", type=_timeout, default=10.0,
                       help="seconds to wait for a peer before giving up")
    group.add_argument("--attach", metavar="NAMESPACE", type=_namespace,
                       help="run on plant/controller/reference nodes already running under "
                       "NAMESPACE (started with the run's parameters) instead of starting them")
    group.add_argument("--namespace", metavar="NS", type=_namespace,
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
    group = parser.add_argument_group("robust: a band of frequencies, a population of wires")
    group.add_argument("--frequencies", metavar="F1,F2,...",
                       help="the band, Hz (default: --frequency)")
    group.add_argument("--aggregate", choices=AGGREGATES, default="mean",
                       help="of e_n over the band, per wire")
    group.add_argument("--weights", metavar="W1,W2,...", help="--aggregate weighted: one "
                       "weight a frequency")
    group.add_argument("--population", metavar="FILE", help="a population file (tolerances, "
                       "bench.* entries such as bench.current_delay: {choice: [0, 1, 2]}) or "
                       "a fitted wire file (its standard errors) or nominal (the thesis's "
                       "wire only: noise seeds drawn); default: the thesis's wire, diameter "
                       "+-5 %%, convection +-20 %%, ambient 20-30 °C")
    group.add_argument("--population-samples", type=int, metavar="N",
                       help="wires drawn (seeded by --seed; default 16); on a noisy bench "
                       "(--sensor-noise etc.) each with its own noise seed (from --seed and "
                       "--noise-seed)")
    group.add_argument("--risk", default="mean", help=f"over the wires: {RISKS}")
    group.add_argument("--robust-only", action="store_true", help="skip the nominal and "
                       "per-frequency optima it is compared with")
    group.add_argument("--plot", metavar="PNG", help="robust: e_n against frequency for the "
                       "robust and the nominal controller, with the population's band; "
                       "--compare: e_n against runs (default compare_<cost>.png); never "
                       "overwritten (--compare: unless --force)")


def add_optimise_arguments(parser: argparse.ArgumentParser) -> None:
    budgets = ", ".join(f"{m} {n}" for m, n in BUDGETS.items() if m != "nelder-mead")

    group = parser.add_argument_group("optimiser")
    group.add_argument("--cost", choices=COSTS, default="j1",
                       help="j1-j3: the thesis's; iae, ise, itae: over the step responses")
    group.add_argument("--require", action="append", metavar="NAME<=BOUND",
                       help="a bound on every step response (repeatable; names "
                       f"{', '.join(REQUIRABLE)}; e.g. overshoot<=5 settling<=2.0; a step is "
                       "r - y at its first sample): a run that breaks one is infeasible; the "
                       "result says which are active")
    group.add_argument("--starts", type=int, default=8, help="number of starting points")
    group.add_argument("--start", action="append", metavar="X1,X2,...",
                       help="a given starting point, the controller's parameters in order "
                       "(pid: KP,KI,KD; repeatable); random ones fill up --starts")
    group.add_argument("--seed", type=int, default=1, help="seed of the random starts")
    group.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                       help="auto (independent global searches until they agree, the "
                       "default), nelder-mead (multi-start, the thesis's) or a global search")
    group.add_argument("--max-evaluations", type=int, default=None,
                       help="nelder-mead: per start (fminsearch: 200 x 3 = 600); a global "
                       f"method: its whole search (defaults {budgets})")
    group.add_argument("--lean", action=argparse.BooleanOptionalAction, default=None,
                       help="auto: searches of at most 100 runs and a 50-run polish, for "
                       "runs that cost seconds (the default with --backend graph and "
                       "--controller external; --no-lean: the full searches there too)")
    group.add_argument("--bounds", action="append", metavar="NAME=LOW:HIGH",
                       help="search NAME only within [LOW, HIGH] (repeatable; default: the "
                       "controller's declared bounds, see sma-rig controllers)")
    group.add_argument("--workers", type=int, default=None,
                       help="worker processes for the starts (default: one per core)")


# ---------------------------------------------------------------- the commands

def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sma-rig", description=DESCRIPTION)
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
    sim.set_defaults(handler="cmd_simulate")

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
                          help="SCHED_FIFO priority of the plant's timing thread; with node "
                          "processes, every other thread of the plant's and the controller's "
                          "processes at one below (at least 1), with Fast DDS's asynchronous "
                          "publication (needs the privilege; default 0: normal scheduling)")
    live = rig.add_argument_group("live view (docs/rig.md: Live view)")
    live.add_argument("--live", action="store_true",
                      help="serve the run over the Foxglove WebSocket protocol while it goes "
                      "(Foxglove: Open connection -> Foxglove WebSocket -> ws://localhost:8765; "
                      "layout share/foxglove/sma_rig.json)")
    live.add_argument("--live-port", type=_port, metavar="PORT",
                      help="--live: TCP port (default 8765; 0: any free port)")
    live.add_argument("--live-rate", type=_rate, metavar="HZ",
                      help="--live: samples per topic and second of the run's time, at most "
                      "(default 50)")
    rig.set_defaults(handler="cmd_rig", backend="graph")

    par = commands.add_parser("params", help="a ROS 2 parameters file that sets plant, "
                              "controller and reference up for a run (for ros2 run ... "
                              "--params-file, then rig --attach)")
    add_run_arguments(par)
    par.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    par.add_argument("--out", metavar="FILE", help="write it here instead of printing it")
    par.add_argument("--force", action="store_true", help="replace an existing --out file")
    par.set_defaults(handler="cmd_params")

    ev = commands.add_parser("evaluate", help="J1, J2, J3 of a recorded run, from its bag "
                             "(any rig's: MCAP or SQLite3, grid or receipt stamps)")
    ev.add_argument("bag", help="bag folder or one of its files")
    ev.add_argument("--namespace", type=_namespace,
                    help="the rig's namespace, if the bag holds several")
    ev.add_argument("--reference-topic", metavar="TOPIC", type=_topic,
                    help="default: */reference")
    ev.add_argument("--contraction-topic", metavar="TOPIC", type=_topic,
                    help="default: */wire/contraction if the bag has it, else */contraction")
    ev.add_argument("--score", choices=SCORES, default=None,
                    help="wire: the wire's true contraction (wire/contraction); measured: "
                    "what the sensor gave (contraction); default: the run record's, else wire")
    wave = ev.add_argument_group("square wave (default: the run record, else recovered "
                                 "from the recorded reference)")
    wave.add_argument("--frequency", type=_real, help="Hz")
    wave.add_argument("--cycles", type=int)
    wave.add_argument("--amplitude", type=_real, help="q, mm")
    ev.add_argument("--json", action="store_true")
    ev.set_defaults(handler="cmd_evaluate")

    bag = commands.add_parser("bag", help="bag tools: recover an unfinished bag, a Foxglove "
                              "layout")
    bag_commands = bag.add_subparsers(dest="bag_command", required=True, parser_class=_Parser)
    rec = bag_commands.add_parser("recover", help="rebuild a bag whose recorder died (every "
                                  "complete chunk; the source is left as it is)")
    rec.add_argument("bag", help="the unfinished bag folder or .mcap file")
    rec.add_argument("--out", help="new bag folder (default: BAG_recovered)")
    rec.add_argument("--json", action="store_true")
    rec.set_defaults(handler="cmd_bag_recover")
    lay = bag_commands.add_parser("layout", help="the Foxglove layout for a rig's topics")
    lay.add_argument("--namespace", type=_namespace, help="the rig's namespace, e.g. /rig1")
    lay.add_argument("--out", metavar="FILE", help="write it here (a new file)")
    lay.set_defaults(handler="cmd_bag_layout")

    rep = commands.add_parser("replay", help="publish a recorded run's topics and /clock")
    rep.add_argument("bag", help="bag folder or its .mcap file")
    rep.add_argument("--rate", type=_real, default=1.0,
                     help="1 = recorded pace, 10 = ten times faster, 0 = as fast as possible")
    rep.add_argument("--topics", nargs="+", metavar="TOPIC",
                     help="rig topics to publish (default all: /clock reference current "
                     "contraction temperature)")
    rep.add_argument("--remap", action="append", metavar="FROM:=TO")
    rep.add_argument("--namespace", type=_namespace, help="publish under this namespace")
    rep.add_argument("--wait-for", type=int, default=1,
                     help="start when every topic has this many subscribers")
    rep.add_argument("--timeout", type=_timeout, default=10.0)
    rep.set_defaults(handler="cmd_replay")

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
    opt.set_defaults(handler="cmd_optimise")

    st = commands.add_parser("study", help="re-optimise Tables 6.1-6.3, cross-evaluate, "
                             "bandwidths, report with plots")
    st.add_argument("--out", default="report", help="report folder (new or empty)")
    st.add_argument("--force", action="store_true", help="write into an existing --out folder")
    st.add_argument("--starts", type=int, default=8)
    st.add_argument("--seed", type=int, default=1)
    st.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                    help="search method of every row (auto: independent global searches "
                    "until they agree; nelder-mead: the thesis's multi-start)")
    st.add_argument("--max-evaluations", type=int, default=None,
                    help="nelder-mead: per start (600); a global method: its whole search "
                    "(default: the method's budget)")
    st.add_argument("--cycles", type=int, default=5)
    st.add_argument("--workers", type=int, default=None)
    st.add_argument("--e-star", type=_real, default=None,
                    help="e* of the bandwidth for every cost (default 0.5 J1, 0.05 J2/J3)")
    st.add_argument("--controllers", default="pid", metavar="NAME,...",
                    help="controllers to optimise and compare side by side, e.g. "
                    "pid,sliding-mode,inverse-pid (default pid)")
    st.add_argument("--wire", metavar="FILE", dest="wire_file", help="wire file to study")
    st.add_argument("--journal", metavar="PATH", help="record every finished task; a stopped "
                    "study run again with it resumes where it was")
    add_cluster_argument(st)
    st.add_argument("--json", action="store_true")
    st.set_defaults(handler="cmd_study", controller="pid", step=False, set=[])

    ctl = commands.add_parser("controllers", help="the registered controllers, their "
                              "parameters with ranges, units and search scales")
    ctl.add_argument("--json", action="store_true")
    ctl.set_defaults(handler="cmd_controllers")

    bench = commands.add_parser("bench", help="measure speed and memory on this machine")
    bench.add_argument("--quick", action="store_true", help="skip the study and the 1-hour "
                       "run; shorter graph, live and realtime runs")
    bench.add_argument("--json", action="store_true")
    bench.add_argument("--optimiser", action="store_true",
                       help="the optimiser's benchmark instead (benchmarks/optimiser_suite.py: "
                       "every method against the best-known optima); its options follow")
    bench.add_argument("optimiser_args", nargs=argparse.REMAINDER,
                       help="--optimiser: options of optimiser_suite.py (--methods, --seeds, "
                       "--workers, --case)")
    bench.set_defaults(handler="cmd_bench")

    job = commands.add_parser("main", help="the main job: optimise, verify through the graph "
                              "with a bag, evaluate the bag, compare with the thesis")
    add_run_arguments(job, gains=False)
    add_optimise_arguments(job)
    job.add_argument("--bag-dir", default="bags", help="where the verification bag goes")
    add_graph_arguments(job)
    job.set_defaults(handler="cmd_main", json=False, backend="inproc", journal=None)
    add_identify_parsers(commands)
    return parser


def add_identify_parsers(commands) -> None:
    ident = commands.add_parser(
        "identify", help="fit the wire (FOD surface, convection, ...) to recorded bags; write "
        "a wire file", description="Fit the wire model to bags of any writer that hold "
        "'current' (A), 'contraction' (mm) and, if recorded, 'temperature' (°C); simulate the "
        "model open loop on the recorded current and grid; write the fitted wire file.")
    ident.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 bag folders (MCAP or "
                       "SQLite3), each an experiment starting at ambient temperature")
    ident.add_argument("--namespace", type=_namespace, help="the rig's namespace in the bags "
                       "(when a bag holds several 'current' topics)")
    ident.add_argument("--fit", metavar="NAME,...", help="parameters to fit: a list "
                       "(x2,x3,convection) or changes to the default (+heat_capacity,-x5); "
                       f"default {','.join(DEFAULT_FIT)}; fittable: {', '.join(FITTABLE)}")
    ident.add_argument("--wire", metavar="FILE", help="wire file with the held values and "
                       "the first start (default: the thesis's Tables 5.1-5.3)")
    ident.add_argument("--out", default="wire.yaml", metavar="FILE",
                       help="the fitted wire file (refused if it exists; default wire.yaml)")
    ident.add_argument("--report", metavar="DIR", help="write PNG plots here")
    noise = Noise()
    ident.add_argument("--noise-contraction", type=_real, default=noise.contraction,
                       metavar="MM", help="contraction sensor noise, mm (weighs residuals)")
    ident.add_argument("--noise-temperature", type=_real, default=noise.temperature,
                       metavar="C", help="temperature sensor noise, °C")
    ident.add_argument("--starts", type=int, default=8, help="at most this many starts (more "
                       "than the first only when its fit is poor)")
    ident.add_argument("--seed", type=int, default=1, help="seed of the random starts")
    ident.add_argument("--max-evaluations", type=int, default=None,
                       help="model runs per start (default: scipy's, 100 x parameters)")
    ident.add_argument("--max-step", type=_real, default=0.01, metavar="S",
                       help="longest model step, s: longer sample intervals are sub-stepped")
    ident.add_argument("--grid", choices=GRIDS, default="auto",
                       help="the samples' times: the log stamps as they are, or the uniform "
                       "grid fitted through them (receipt stamps); auto: uniform when the "
                       "intervals scatter within 25 %% of their median")
    ident.add_argument("--json", action="store_true")
    ident.set_defaults(handler="cmd_identify")

    ex = commands.add_parser(
        "excite", help="an open-loop excitation run through the ROS graph, recorded (the "
        "experiment that collects identification data)")
    ex.add_argument("--duration", type=_real, default=120.0, help="seconds")
    ex.add_argument("--seed", type=int, default=1, help="seed of the random current levels")
    ex.add_argument("--bag", required=True, metavar="PATH", help="bag folder (must not exist)")
    ex.add_argument("--wire", metavar="FILE", help="the wire file the plant runs")
    ex.add_argument("--dt", type=_real, default=0.01, help="sample interval, s")
    ex.add_argument("--hold-min", type=_real, default=2.0, help="shortest hold of a level, s")
    ex.add_argument("--hold-max", type=_real, default=6.0, help="longest hold of a level, s")
    ex.add_argument("--current-max", type=_real, default=1.0, help="full current, A")
    ex.add_argument("--executor", choices=("events", "single"), default="events",
                    help="rclpy executor of the node processes")
    ex.add_argument("--timeout", type=_timeout, default=10.0,
                    help="seconds to wait for a peer before giving up")
    ex.add_argument("--json", action="store_true")
    ex.set_defaults(handler="cmd_excite")
