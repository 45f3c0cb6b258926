"""A simulated bench as imperfect as a real one (issue 27): sensors, driver, environment and
faults, all off by default, each checked against an independent fact (a closed form, a
statistic, a hand-computed sample); one run in process, through the graph and from its bag."""

import json
import math

import numpy as np
import pytest
from commands import one_line_error, sma_rig

from sma_nodes import topics
from sma_nodes.bags.evaluate import evaluate_bag
from sma_nodes.bags.reader import read_bag
from sma_nodes.core import FodSurface, Gains, Plant, RunConfig, Scheme, SquareWave, Wire
from sma_nodes.core import simulate as simulate_function
from sma_nodes.core.bench import Actuator, Bench, BenchSetup, Environment, Faults, Sensors
from sma_nodes.core.costs import compute_costs
from sma_nodes.core.simulate import CHUNK_STEPS, TRAJECTORY_FIELDS

# the in-process bench loop, to force a perfect bench through it
_simulate_module = __import__("sma_nodes.core.simulate", fromlist=["_simulate_bench"])

HEADLINE = ["--sensor-noise", "0.05", "--sensor-quantum", "0.01", "--current-delay", "2",
            "--noise-seed", "3"]
COSTS = ("j1", "j1_normalized", "j2", "j2_normalized", "j3", "j3_normalized", "iae", "ise",
         "itae")
TAU = Wire().time_constant  # 3.0378 s (section 6.1)
FAST = Scheme("fd", dt=1e-3)


def run(bench: BenchSetup, reference=None, gains=None, scheme=FAST):
    config = RunConfig(reference or SquareWave(0.25, 1), gains or Gains(), scheme, bench=bench)
    return simulate_function(config, keep_trajectory=True)


def assert_same_costs(a: dict, b: dict) -> None:
    for key in COSTS:
        assert a[key] == pytest.approx(b[key], rel=1e-12, abs=1e-12), key


@pytest.mark.quick
def test_a_noisy_quantised_delayed_run_is_one_run_in_process_through_the_graph_and_its_bag(
        tmp_path, domain):
    inproc = json.loads(sma_rig("simulate", *HEADLINE, "--json", "--bag",
                                str(tmp_path / "in")).stdout)
    graph = json.loads(sma_rig("simulate", *HEADLINE, "--json", "--backend", "graph",
                               "--bag", str(tmp_path / "graph"), timeout=600).stdout)
    offline = json.loads(sma_rig("evaluate", str(tmp_path / "graph"), "--json").stdout)
    assert_same_costs(inproc, graph)
    assert_same_costs(inproc, offline)
    assert offline["inferred"]["scored"] == "the wire's true contraction"
    assert inproc["steps"] == graph["steps"] == 11000
    ours, theirs = read_bag(tmp_path / "in"), read_bag(tmp_path / "graph")
    for key in (topics.CONTRACTION, topics.TEMPERATURE, topics.CURRENT, *topics.WIRE_SIGNALS):
        assert np.array_equal(ours.find(key).values(), theirs.find(key).values()), key
    measured = theirs.find(topics.CONTRACTION).values()
    true = theirs.find(topics.WIRE_CONTRACTION).values()
    # measured - true: Gaussian noise (0.05 mm) quantised to 0.01 mm - mean 0, spread
    # sqrt(sigma^2 + q^2/12) (Sheppard); within 4 standard errors of each
    error = measured - true
    n = len(error)
    spread = math.sqrt(0.05 ** 2 + 0.01 ** 2 / 12)
    assert abs(error.mean()) < 4 * spread / math.sqrt(n)
    assert abs(error.std() - spread) < 4 * spread / math.sqrt(2 * n)
    assert np.abs(measured / 0.01 - np.rint(measured / 0.01)).max() < 1e-9  # multiples of q
    command = theirs.find(topics.CURRENT).values()
    flowing = theirs.find(topics.WIRE_CURRENT).values()
    assert len(command) == len(flowing) == n == 11001
    assert np.array_equal(flowing[2:], command[:-2]) and np.array_equal(flowing[:2], [0, 0])
    assert command.max() > 0.5  # the controller drove the wire (a test of a delay of 0 A...)
    # the temperature sensor is perfect: what it gives is the wire's temperature
    assert np.array_equal(theirs.find(topics.TEMPERATURE).values(),
                          theirs.find(topics.WIRE_TEMPERATURE).values())


def test_every_imperfection_at_once_is_one_run_in_process_through_the_graph_and_its_bag(
        tmp_path, domain):
    everything = ["--fault-sensor", "both", "--fault-freeze-at", "2.5", "--fault-offset-at",
                  "1", "--fault-offset", "0.3", "--temperature-noise", "0.2", "--sensor-lag",
                  "0.01", "--temperature-delay", "3", "--current-slew", "20", "--current-lag",
                  "0.005", "--current-quantum", "0.01", "--ambient-step", "5",
                  "--ambient-step-at", "3", "--convection-factor", "1.5",
                  "--convection-step-at", "4", "--fault-stuck-at", "9", "--noise-seed", "7",
                  "--frequency", "0.25", "--cycles", "3"]
    inproc = json.loads(sma_rig("simulate", *everything, "--json").stdout)
    graph = json.loads(sma_rig("rig", *everything, "--json", "--bag", str(tmp_path / "g"),
                               timeout=600).stdout)
    offline = json.loads(sma_rig("evaluate", str(tmp_path / "g"), "--json").stdout)
    assert_same_costs(inproc, graph)
    assert_same_costs(inproc, offline)
    record = read_bag(tmp_path / "g").run_config()
    assert set(record["bench"]) == {"sensors", "actuator", "environment", "faults"}


def test_the_thesis_pid_run_is_unchanged_to_the_bit_with_a_perfect_bench():
    config = RunConfig(SquareWave(0.25, 5), Gains())  # Table 6.1, 0.25 Hz
    assert not config.bench.enabled and "bench" not in config.describe()
    fast = simulate_function(config, keep_trajectory=True).trajectory
    assert fast.wire_contraction is None  # the run loop of before, untouched
    perfect = _simulate_module._simulate_bench(config, True, None, CHUNK_STEPS, False)
    for name in TRAJECTORY_FIELDS:
        assert np.array_equal(getattr(fast, name), getattr(perfect.trajectory, name)), name
    tr = perfect.trajectory
    for name in ("contraction", "temperature", "current"):
        assert np.array_equal(tr.wire(name), getattr(tr, name)), name


def test_the_score_is_the_true_contraction_unless_measured(tmp_path):
    bench = BenchSetup(Sensors(bias=0.5))
    wire = run(bench)
    measured = run(BenchSetup(Sensors(bias=0.5, score="measured")))
    tr = wire.trajectory
    assert np.array_equal(tr.contraction, tr.wire_contraction + 0.5)
    reference = SquareWave(0.25, 1)
    assert wire.costs.j1 == pytest.approx(
        compute_costs(reference, tr.t_ns, tr.reference, tr.wire_contraction).j1, rel=1e-12)
    assert measured.costs.j1 == pytest.approx(
        compute_costs(reference, tr.t_ns, tr.reference, tr.contraction).j1, rel=1e-12)
    assert measured.costs.j1 != pytest.approx(wire.costs.j1, rel=1e-3)
    sma_rig("simulate", "--frequency", "0.25", "--cycles", "1", "--scheme", "fd", "--dt",
            "1e-3", "--sensor-bias", "0.5", "--bag", str(tmp_path / "b"))
    assert evaluate_bag(tmp_path / "b").costs.j1 == pytest.approx(wire.costs.j1, rel=1e-12)
    assert evaluate_bag(tmp_path / "b", score="measured").costs.j1 == pytest.approx(
        measured.costs.j1, rel=1e-12)


# ----------------------------------------------------------------- sensors, one sample at a time

class Feed:
    """A bench fed a signal of our choosing: the plant's state is set by hand per sample."""

    def __init__(self, setup: BenchSetup) -> None:
        self.plant = Plant()
        self.bench = Bench(setup, self.plant.wire)

    def sense(self, t_ns: int, y: float, temperature: float = 25.0) -> float:
        self.plant.state[:] = (temperature, y)
        value = self.bench.sense(t_ns, self.plant)
        self.bench.actuate(0.0, 1e-3)
        return value


def test_sensor_lag_is_the_first_order_closed_form():
    feed = Feed(BenchSetup(Sensors(lag=0.05, t_lag=0.2)))
    dt = 1e-3
    values = [feed.sense(0, 0.0, 25.0)]
    temps = [feed.bench.temperature]
    for k in range(1, 400):  # a step of the true value to 4 mm / 45 °C after sample 0
        values.append(feed.sense(k * 1_000_000, 4.0, 45.0))
        temps.append(feed.bench.temperature)
    k = np.arange(400)
    np.testing.assert_allclose(values, 4.0 * (1 - np.exp(-k * dt / 0.05)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(temps, 45.0 - 20.0 * np.exp(-k * dt / 0.2), rtol=0, atol=1e-11)


def test_sensor_delay_bias_and_quantum_by_hand():
    feed = Feed(BenchSetup(Sensors(delay=3, bias=0.23, quantum=0.1, t_delay=1,
                                   t_bias=-1.0)))
    signal = [0.0, 1.0, 2.0, 3.04, 4.0, 5.0]
    out = [feed.sense(k * 10_000_000, y, 30.0 + k) for k, y in enumerate(signal)]
    # delayed by 3 (sample 0's value before), + 0.23, rounded to 0.1
    assert out == pytest.approx([0.2, 0.2, 0.2, 0.2, 1.2, 2.2], abs=1e-12)
    assert feed.bench.temperature == 30.0 + 4 - 1.0  # one sample late, 1 °C low


def test_temperature_noise_has_its_spread_and_the_seed_repeats_it():
    bench = BenchSetup(Sensors(t_noise=0.3, seed=11))
    tr = run(bench).trajectory
    error = tr.temperature - tr.wire_temperature
    n = len(error)
    assert abs(error.mean()) < 4 * 0.3 / math.sqrt(n)
    assert abs(error.std() - 0.3) < 4 * 0.3 / math.sqrt(2 * n)
    lag1 = np.corrcoef(error[1:], error[:-1])[0, 1]
    assert abs(lag1) < 4 / math.sqrt(n)  # white
    again = run(bench).trajectory
    other = run(BenchSetup(Sensors(t_noise=0.3, seed=12))).trajectory
    assert np.array_equal(again.temperature, tr.temperature)
    assert not np.array_equal(other.temperature, tr.temperature)
    assert np.array_equal(tr.contraction, tr.wire_contraction)  # the other sensor is perfect


# ----------------------------------------------------------------- the driver

def drive(actuator: Actuator, commands, dt=1e-3, faults: Faults | None = None):
    bench = Bench(BenchSetup(actuator=actuator, faults=faults or Faults()), Wire())
    plant = Plant()
    out = []
    for k, command in enumerate(commands):
        bench.sense(round(k * dt * 1e9), plant)
        out.append(bench.actuate(command, dt))
    return np.array(out)


def test_driver_quantum_delay_slew_and_lag_by_hand():
    assert drive(Actuator(quantum=0.1), [0.37, 0.34, 0.05]) == pytest.approx([0.4, 0.3, 0.1])
    assert list(drive(Actuator(delay=2), [0.1, 0.2, 0.3, 0.4])) == [0.0, 0.0, 0.1, 0.2]
    k = np.arange(20)
    np.testing.assert_allclose(drive(Actuator(slew=100.0), [1.0] * 20),
                               np.minimum(1.0, 0.1 * (k + 1)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(drive(Actuator(lag=5e-3), [0.8] * 20),
                               0.8 * (1 - np.exp(-(k + 1) * 1e-3 / 5e-3)), rtol=0, atol=1e-12)


def test_a_stuck_driver_and_an_open_heater():
    commands = np.linspace(0.0, 1.0, 50)
    stuck = drive(Actuator(), commands, faults=Faults(stuck_at=0.02))  # sample 20
    assert np.array_equal(stuck[:20], commands[:20]) and (stuck[20:] == commands[19]).all()
    opened = drive(Actuator(), commands, faults=Faults(open_at=0.03))
    assert np.array_equal(opened[:30], commands[:30]) and (opened[30:] == 0.0).all()


def test_an_open_heater_lets_the_wire_cool_with_its_time_constant():
    tr = run(BenchSetup(faults=Faults(open_at=1.0)), SquareWave(0.05, 1)).trajectory
    t = tr.t_ns * 1e-9
    after = t >= 1.0
    assert (tr.wire_current[after] == 0.0).all() and tr.current[after].max() > 0.5
    t0 = np.flatnonzero(after)[0]
    theta = tr.wire_temperature - 25.0
    expected = theta[t0] * np.exp(-(t[after] - t[t0]) / TAU)  # eq. 6.4's cooling
    np.testing.assert_allclose(theta[after], expected, rtol=2e-3, atol=1e-6)


# ----------------------------------------------------------------- environment

def test_an_ambient_step_heats_an_idle_wire_to_the_new_ambient_with_its_time_constant():
    idle = Gains(0.0, 0.0, 0.0)  # no current at all: only the surroundings move the wire
    bench = BenchSetup(environment=Environment(ambient_step=10.0, ambient_at=1.0))
    tr = run(bench, SquareWave(0.05, 1), idle).trajectory
    t = tr.t_ns * 1e-9
    assert (tr.wire_current == 0.0).all()
    assert (tr.wire_temperature[t <= 1.0] == 25.0).all()
    later = t > 1.0
    np.testing.assert_allclose(tr.wire_temperature[later],
                               35.0 - 10.0 * np.exp(-(t[later] - 1.0) / TAU), rtol=0, atol=2e-3)
    # the transformation temperatures stay: at 35 °C (10 above the nominal ambient) the wire
    # is on its ascending major branch F(θ, θ), not at 0 above a moved ambient
    theta = tr.wire_temperature[-1] - 25.0
    assert tr.wire_contraction[-1] == pytest.approx(float(FodSurface().surface(theta, theta)),
                                                    rel=1e-9)
    assert tr.wire_contraction[-1] > 0.01


def test_a_convection_step_halves_the_time_constant():
    idle = Gains(0.0, 0.0, 0.0)
    bench = BenchSetup(environment=Environment(ambient_step=10.0, ambient_at=0.0,
                                               convection_factor=2.0, convection_at=0.0))
    tr = run(bench, SquareWave(0.1, 1), idle).trajectory
    t = tr.t_ns * 1e-9
    np.testing.assert_allclose(tr.wire_temperature, 35.0 - 10.0 * np.exp(-2 * t / TAU),
                               rtol=0, atol=4e-3)


# ----------------------------------------------------------------- sensor and wire faults

def test_a_frozen_sensor_holds_its_last_value():
    tr = run(BenchSetup(faults=Faults(freeze_at=0.5))).trajectory
    t = tr.t_ns * 1e-9
    k = np.flatnonzero(t >= 0.5)[0]
    assert np.array_equal(tr.contraction[:k], tr.wire_contraction[:k])
    assert (tr.contraction[k:] == tr.wire_contraction[k - 1]).all()
    assert tr.wire_contraction[k:].max() > tr.contraction[k] + 1.0  # the wire went on


def test_an_offset_jump_and_a_dropout():
    tr = run(BenchSetup(faults=Faults(offset_at=0.5, offset=-0.7))).trajectory
    t = tr.t_ns * 1e-9
    assert np.array_equal(tr.contraction[t < 0.5], tr.wire_contraction[t < 0.5])
    np.testing.assert_allclose((tr.contraction - tr.wire_contraction)[t >= 0.5], -0.7,
                               rtol=0, atol=1e-12)
    tr = run(BenchSetup(faults=Faults(dropout_at=0.5, dropout_for=0.3))).trajectory
    t = tr.t_ns * 1e-9
    k = np.flatnonzero(t >= 0.5)[0]
    out = (t >= 0.5) & (t < 0.8)
    assert (tr.contraction[out] == tr.wire_contraction[k - 1]).all()
    assert np.array_equal(tr.contraction[~out], tr.wire_contraction[~out])  # back after it
    assert tr.wire_contraction[out].max() > tr.wire_contraction[k - 1] + 0.5


def test_the_faults_strike_the_temperature_sensor_when_told():
    faults = Faults(sensor="temperature", freeze_at=0.5, offset_at=0.2, offset=3.0)
    tr = run(BenchSetup(faults=faults)).trajectory
    t = tr.t_ns * 1e-9
    assert np.array_equal(tr.contraction, tr.wire_contraction)  # not struck
    jumped = (t >= 0.2) & (t < 0.5)
    np.testing.assert_allclose((tr.temperature - tr.wire_temperature)[jumped], 3.0, rtol=0,
                               atol=1e-12)
    k = np.flatnonzero(t >= 0.5)[0]
    assert (tr.temperature[k:] == tr.wire_temperature[k - 1] + 3.0).all()
    both = run(BenchSetup(faults=Faults(sensor="both", freeze_at=0.5))).trajectory
    assert (both.contraction[k:] == both.wire_contraction[k - 1]).all()
    assert (both.temperature[k:] == both.wire_temperature[k - 1]).all()


def test_a_broken_wire_shows_no_contraction_but_still_heats():
    tr = run(BenchSetup(faults=Faults(break_at=1.0))).trajectory
    t = tr.t_ns * 1e-9
    assert tr.wire_contraction[t < 1.0].max() > 1.0
    assert (tr.wire_contraction[t >= 1.0] == 0.0).all() and (tr.contraction[t >= 1.0] == 0).all()
    heating = (t >= 1.0) & (t < 2.0)
    assert tr.current[heating].min() > 0.9  # the controller pushes on an error of 8 mm ...
    assert tr.wire_temperature[heating][-1] > tr.wire_temperature[heating][0] + 5  # ... heat


# ----------------------------------------------------------------- the schema

def test_bench_parameters_are_refused_with_one_line():
    one_line_error(sma_rig("simulate", "--sensor-noise", "-1", ok=False),
                   "Sensors.noise = -1.0: must be in [0, 100]")
    one_line_error(sma_rig("simulate", "--set", "current_delay=1.5", ok=False),
                   "current_delay = 1.5: must be")
    one_line_error(sma_rig("simulate", "--convection-factor", "0", ok=False),
                   "Environment.convection_factor = 0.0: must be in (0, 1000]")
    one_line_error(sma_rig("simulate", "--current-delay", "2.5", ok=False),
                   "'2.5': must be a whole number")


def test_the_run_record_and_node_parameters_carry_the_bench():
    from sma_nodes.nodes.config import node_parameters

    bench = BenchSetup(Sensors(noise=0.05, seed=3), Actuator(delay=2),
                       faults=Faults(open_at=4.0))
    config = RunConfig(SquareWave(0.25, 2), bench=bench)
    record = config.describe()
    assert set(record["bench"]) == {"sensors", "actuator", "faults"}
    assert RunConfig.from_dict(json.loads(json.dumps(record))) == config
    assert RunConfig.from_values(config.values()) == config
    plant = node_parameters(config)["plant"]
    assert plant["sensor_noise"] == 0.05 and plant["current_delay"] == 2
    assert plant["noise_seed"] == 3 and plant["fault_open_at"] == 4.0
    assert "sensor_noise" not in node_parameters(config)["controller"]  # it sees the sensors


def test_docs_list_every_bench_parameter():
    from pathlib import Path

    from sma_nodes.core.bench import bench_specs

    text = (Path(__file__).parents[1] / "docs" / "bench.md").read_text()
    for spec in bench_specs():
        assert f"| `{spec.name}` | `{spec.option}` |" in text, spec.name
