"""ROS parameters <-> the core's dataclasses: one mapping, used by the nodes (to declare and
validate) and by the rig runner (to pass a RunConfig to the node processes)."""

from __future__ import annotations

from dataclasses import fields

from sma_nodes.core import SCHEMES, CurrentLimits, Gains, RunConfig, Scheme, SquareWave, Step, Wire

MODES = ("lockstep", "realtime")
PEER_TIMEOUT_S = (0.01, 3600.0)  # range of a lockstep wait on a peer (plant and rig runner)
WIRE_DESCRIPTIONS = {
    "length": ("wire length, m", 1e-3, 10.0), "diameter": ("wire diameter, m", 1e-6, 1e-2),
    "density": ("density, kg/m^3", 1.0, 1e5), "convection": ("h, W/m^2 °C", 1e-3, 1e4),
    "heat_capacity": ("c_0, J/kg °C", 1.0, 1e5), "r_austenite": ("R_a, ohm", 1e-3, 1e3),
    "r_martensite": ("R_m, ohm", 1e-3, 1e3), "a_s": ("A_s, °C", -100.0, 500.0),
    "a_f": ("A_f, °C", -100.0, 500.0), "m_s": ("M_s, °C", -100.0, 500.0),
    "m_f": ("M_f, °C", -100.0, 500.0), "latent_heat": ("H of eq. 5.7-5.8", 0.0, 1e6),
    "t_ambient": ("ambient temperature, °C", -50.0, 100.0),
    "y_max": ("maximum contraction, mm", 1e-3, 1e3),
}


def declare_mode(node) -> None:
    node.declare("mode", "lockstep", "lockstep: the plant is the time master and every step "
                 "waits for its inputs; realtime: wall-clock timers, inputs held",
                 choices=MODES, read_only=True)


def declare_reference(node) -> None:
    node.declare("reference", "square", "reference signal: square (eq. 6.1) or step",
                 choices=("square", "step"))
    node.declare("frequency", 0.25, "square wave frequency, Hz", 1e-4, 1000.0)
    node.declare("cycles", 5, "whole cycles of the square wave", 1, 1_000_000)
    node.declare("amplitude", 8.0, "q, mm", 1e-3, 12.54)
    node.declare("duration", 50.0, "step duration, s", 1e-3, 1e7)


def reference_from(values: dict) -> SquareWave | Step:
    if values["reference"] == "step":
        return Step(duration=values["duration"], amplitude=values["amplitude"])
    return SquareWave(frequency=values["frequency"], cycles=values["cycles"],
                      amplitude=values["amplitude"])


def declare_scheme(node) -> None:
    node.declare("scheme", "v-fd", "time stepping scheme (section 5.2)", choices=sorted(SCHEMES))
    node.declare("dt", 1e-3, "step of the fixed schemes fd/rk4 and of realtime mode, s",
                 1e-5, 10.0)


def scheme_from(values: dict) -> Scheme:
    return Scheme(values["scheme"], dt=values["dt"])


def declare_wire(node) -> None:
    defaults = Wire()
    for name, (description, low, high) in WIRE_DESCRIPTIONS.items():
        node.declare(f"wire.{name}", getattr(defaults, name), description, low, high)


def wire_from(values: dict) -> Wire:
    return Wire(**{f.name: values[f"wire.{f.name}"] for f in fields(Wire)})


def declare_gains(node) -> None:
    node.declare("kp", 1.1477, "proportional gain, A/mm", 0.0, 1e6)
    node.declare("ki", 0.4265, "integral gain, A/(mm s)", 0.0, 1e6)
    node.declare("kd", 1.3460, "derivative gain, A s/mm", 0.0, 1e6)


def gains_from(values: dict) -> Gains:
    return Gains(values["kp"], values["ki"], values["kd"])


def declare_limits(node) -> None:
    node.declare("current_min", 0.0, "lower current limit, A (no active cooling: 0)", 0.0, 10.0)
    node.declare("current_max", 1.0, "upper current limit, A (Table 5.2: 1 A)", 0.0, 10.0)


def limits_from(values: dict) -> CurrentLimits:
    return CurrentLimits(values["current_min"], values["current_max"])


def node_parameters(config: RunConfig, mode: str = "lockstep") -> dict[str, dict]:
    """The parameters of each rig node for a run of ``config``."""
    reference = config.reference
    ref = {"reference": reference.kind, "amplitude": reference.amplitude}
    if isinstance(reference, Step):
        ref["duration"] = reference.duration
    else:
        ref.update(frequency=reference.frequency, cycles=reference.cycles)
    scheme = {"scheme": config.scheme.name, "dt": config.scheme.dt}
    limits = {"current_min": config.limits.low, "current_max": config.limits.high}
    wire = {f"wire.{f.name}": getattr(config.wire, f.name) for f in fields(Wire)}
    sim = {"mode": mode, "use_sim_time": mode == "lockstep"}
    return {
        "plant": {**ref, **scheme, **limits, **wire, "mode": mode},
        "controller": {"kp": config.gains.kp, "ki": config.gains.ki, "kd": config.gains.kd,
                       **limits, "dt": config.scheme.dt, **sim},
        "reference": {**ref, **scheme, **sim},
    }


def params_yaml(config: RunConfig, mode: str = "lockstep") -> str:
    """A ROS 2 parameters file (``--ros-args --params-file``) that sets the plant, controller
    and reference nodes up for a run of ``config``, under any namespace."""
    import yaml

    document = {}
    for name, values in node_parameters(config, mode).items():
        nested: dict = {}
        for key, value in values.items():
            group, _, member = key.rpartition(".")
            (nested.setdefault(group, {}) if group else nested)[member] = value
        document[f"/**/{name}"] = {"ros__parameters": nested}
    return yaml.safe_dump(document, sort_keys=False)
