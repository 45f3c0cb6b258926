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

"""The model's one implementation: Preisach update, heating step and the run loop.

Written in the subset of Python that numba compiles; without numba (or with
``NUMBA_DISABLE_JIT=1``) the very same functions run interpreted. Nodes call the single-step
functions, ``simulate`` calls ``run_steps``, which calls the same single-step functions: there is
no second copy of the model that could drift. Controllers (``core/controllers``) are compiled
step functions of one signature, passed to ``run_steps`` as a first-class function.

State lives in small numpy arrays so that it can be mutated in place from compiled code:

* Preisach staircase ``stairs[k]``: corner (alpha, beta) of Appendix B.2, its two exponentials of
  eq. 5.4, F at the corner, and the running sum of the output contributions up to it;
  ``meta[0]`` = corner count. The output is ``cum[n-1] + y_base``, so an update costs one or two
  exponentials instead of the sum over every corner that B.2 recomputes.
* ``plant``: ``[T (°C), y (mm)]``.
* a controller's state: its own small array (see its module).
"""

from __future__ import annotations

import math
import os
import threading

# The compiler is loaded on the first use of a kernel function (``_load``), not at import: a
# command or node that runs no model (``sma-rig --help``, an argument error, a bag listing)
# never pays numba's import (~0.6 s here). Until then the functions below are only marked.
_MARKED: dict[str, dict] = {}  # kernel function name -> its njit options
_LOAD_LOCK = threading.Lock()
_loaded = False
_interpreted = False  # set by ``interpret``: this process runs the functions without numba


def _jit(**options):
    """Marks a kernel function, to be compiled with ``options`` when the kernel is loaded."""
    def mark(function):
        _MARKED[function.__name__] = options
        return function
    return mark


def _load() -> None:
    """Import numba (if installed and not disabled by ``SMA_NODES_NO_NUMBA``) and put every
    marked function in this module's namespace, compiled (lazily, by numba, on its first call)
    or interpreted; sets ``HAVE_NUMBA`` and the controller and run-loop signatures. Runs once;
    the module's ``__getattr__`` calls it on the first access to any of those names."""
    global _loaded, _njit, _types, HAVE_NUMBA, CONTROLLER_SIGNATURE, RUN_SIGNATURE
    with _LOAD_LOCK:
        if _loaded:
            return
        try:  # the compiler is optional: the package works, slowly, without it
            if os.environ.get("SMA_NODES_NO_NUMBA") or _interpreted:
                raise ImportError("numba disabled by SMA_NODES_NO_NUMBA or interpret()")
            from numba import njit, types

            have = os.environ.get("NUMBA_DISABLE_JIT", "0") in ("", "0")
            f64 = types.float64
            vector = types.float64[::1]
            # a controller's step: (parameters, state, reference, contraction, t_ns, limits)
            # -> current
            controller = f64(vector, vector, f64, f64, f64, vector)

            def readonly(dtype):
                return types.Array(dtype, 1, "C", readonly=True)

            run = types.int64(
                types.FunctionType(controller), vector, vector, vector,
                readonly(types.int64), readonly(f64), readonly(types.int8), vector, vector,
                vector, types.float64[:, ::1], types.int64[::1], vector, vector, vector)
        except ImportError:
            have, controller, run, types = False, None, None, None

            def njit(*args, **kwargs):
                """Stand-in decorator: leave the function interpreted."""
                if len(args) == 1 and callable(args[0]) and not kwargs:
                    return args[0]
                return lambda function: function
        _njit, _types = njit, types
        HAVE_NUMBA, CONTROLLER_SIGNATURE, RUN_SIGNATURE = have, controller, run
        for name, options in _MARKED.items():
            globals()[name] = njit(**options)(_SOURCES[name])
        _loaded = True


def interpret() -> bool:
    """Run this process's kernel interpreted (the same functions, numba never imported) if it
    is not loaded yet; returns whether it will be. A node process calls this before its first
    step (``nodes.base``): it steps the model once per message, 3-20 us a step interpreted
    against ~1 ms of ROS messaging a step, while numba would cost it ~1.2 s of CPU at start-up
    (its import and the cache's load) and its memory. Interpreted and compiled runs give the
    same numbers (tests/test_kernel_modes.py)."""
    global _interpreted
    with _LOAD_LOCK:
        if not _loaded:
            _interpreted = True
        return _interpreted


# Indices into FodSurface.packed()
(FOD_X2, FOD_X3, FOD_X4, FOD_X5, FOD_UMIN, FOD_UMAX, FOD_YBASE, FOD_YSAT, FOD_C1,
 FOD_EMIN) = range(10)
# Indices into Wire.packed()
(W_HA, W_RHOV, W_C0, W_H, W_AS, W_AF, W_MS, W_MF, W_TAMB, W_RA, W_RM, W_YMAX) = range(12)

# Columns of the staircase array
ALPHA, BETA, EXP_ALPHA, EXP_BETA, FVAL, CUM = range(6)
STAIR_COLUMNS = 6

LN100 = math.log(100.0)
NS = 1e-9  # seconds per nanosecond


# Only the two functions the run loop calls at every step are inlined by numba (inline=
# "always"): inlining their helpers as well made the first compile of the run loop twice as
# long (4.5 s against 2.2 s) for the same speed, LLVM inlining them anyway (benchmarks/).


@_jit(cache=True)
def fod_from_exp(e_alpha, e_beta, p):
    """F of eq. 5.4 from e_alpha = exp(-x2 (alpha + x3)) and e_beta = exp(-x4 (beta + x5))."""
    return p[FOD_C1] * (p[FOD_EMIN] - e_beta) / ((1.0 + e_alpha) * (1.0 + e_beta)) + p[FOD_YBASE]


@_jit(cache=True)
def _set_corner(stairs, k, alpha, beta, e_alpha, e_beta, value, total):
    stairs[k, ALPHA] = alpha
    stairs[k, BETA] = beta
    stairs[k, EXP_ALPHA] = e_alpha
    stairs[k, EXP_BETA] = e_beta
    stairs[k, FVAL] = value
    stairs[k, CUM] = total


@_jit(cache=True)
def _saturate(p, stairs, meta, top):
    """Two-corner staircase [(u_max, u_min), (u_max or u_min, same)]; return the output."""
    e_max = math.exp(-p[FOD_X2] * (p[FOD_UMAX] + p[FOD_X3]))
    e_min_beta = math.exp(-p[FOD_X4] * (p[FOD_UMIN] + p[FOD_X5]))
    _set_corner(stairs, 0, p[FOD_UMAX], p[FOD_UMIN], e_max, e_min_beta, p[FOD_YBASE], 0.0)
    if top:
        _set_corner(stairs, 1, p[FOD_UMAX], p[FOD_UMAX], e_max,
                    math.exp(-p[FOD_X4] * (p[FOD_UMAX] + p[FOD_X5])), p[FOD_YSAT],
                    p[FOD_YSAT] - p[FOD_YBASE])
    else:
        _set_corner(stairs, 1, p[FOD_UMIN], p[FOD_UMIN],
                    math.exp(-p[FOD_X2] * (p[FOD_UMIN] + p[FOD_X3])), e_min_beta,
                    p[FOD_YBASE], 0.0)
    meta[0] = 2
    return stairs[1, CUM] + p[FOD_YBASE]


@_jit(cache=True)
def preisach_reset(p, stairs, meta):
    """Negative saturation (full martensite): staircase [(u_max, u_min), (u_min, u_min)]."""
    return _saturate(p, stairs, meta, False)


@_jit(cache=True, inline="always")
def preisach_update(u, p, stairs, meta):
    """Feed input ``u`` (°C above ambient) to the reduced memory sequence; return y (mm).

    Follows Appendix B.2. The caller guarantees room for two more corners
    (``meta[0] + 2 <= len(stairs)``).
    """
    n = meta[0]
    last = stairs[n - 1, ALPHA]  # the last corner is always (u_last, u_last)
    if u == last:
        return stairs[n - 1, CUM] + p[FOD_YBASE]
    if u >= p[FOD_UMAX]:  # positive saturation: [(u_max, u_min), (u_max, u_max)]
        return _saturate(p, stairs, meta, True)
    if u <= p[FOD_UMIN]:
        return _saturate(p, stairs, meta, False)
    e_beta_u = math.exp(-p[FOD_X4] * (u + p[FOD_X5]))
    cut = n - 1
    if u > last:  # increase: cut after the last corner with alpha > u; add (u, beta_cut)
        while stairs[cut, ALPHA] <= u:
            cut -= 1
        e_alpha_u = math.exp(-p[FOD_X2] * (u + p[FOD_X3]))
        a1 = u
        b1 = stairs[cut, BETA]
        ea1 = e_alpha_u
        eb1 = stairs[cut, EXP_BETA]
    else:  # decrease: cut after the last corner with beta < u; add (alpha_cut, u)
        while stairs[cut, BETA] >= u:
            cut -= 1
        a1 = stairs[cut, ALPHA]
        b1 = u
        ea1 = stairs[cut, EXP_ALPHA]
        eb1 = e_beta_u
        e_alpha_u = math.nan  # the diagonal corner's own F is never needed after a decrease
    f1 = fod_from_exp(ea1, eb1, p)
    s1 = stairs[cut, CUM]
    if stairs[cut, BETA] != b1:
        s1 += f1 - stairs[cut, FVAL]
    _set_corner(stairs, cut + 1, a1, b1, ea1, eb1, f1, s1)
    s2 = s1
    f2 = f1
    if b1 != u:  # only an increase makes the last pair contribute: F(u, u) - F(u, beta_cut)
        f2 = fod_from_exp(e_alpha_u, e_beta_u, p)
        s2 = s1 + f2 - f1
    _set_corner(stairs, cut + 2, u, u, e_alpha_u, e_beta_u, f2, s2)
    meta[0] = cut + 3
    return s2 + p[FOD_YBASE]


@_jit(cache=True)
def heat_rate(temperature, current, resistance, heating, w):
    """dT/dt of eq. 5.2 with the heat capacity windows of eq. 5.7 (heating, i > 0) and
    eq. 5.8 (cooling, M_f <= T <= M_s; B.1's test M_s <= T <= M_f is never true)."""
    cp = w[W_C0]
    if heating:
        lo = w[W_AS]
        hi = w[W_AF]
    else:
        lo = w[W_MF]
        hi = w[W_MS]
    if lo <= temperature <= hi:
        width = abs(hi - lo)
        cp += (w[W_H] * (LN100 / width)
               * math.exp(-2.0 * (LN100 / width) * abs(temperature - 0.5 * (lo + hi))))
    return ((resistance * current * current - w[W_HA] * (temperature - w[W_TAMB]))
            / (w[W_RHOV] * cp))


@_jit(cache=True, inline="always")
def plant_step(current, dt, rk4, w, p, plant, stairs, meta):
    """Advance the wire by ``dt`` seconds with ``current`` (A) held; return the new y (mm).

    Resistance by phase fraction (eq. 5.5-5.6) from the latest contraction, divided by y_max
    (B.1 divides by u_max - u_min instead). The Preisach model is fed once, after the step.
    """
    return plant_advance(current, dt, rk4, w, w[W_TAMB], p, plant, stairs, meta)


@_jit(cache=True, inline="always")
def plant_advance(current, dt, rk4, w, t_ref, p, plant, stairs, meta):
    """``plant_step`` with the Preisach input taken as ``T - t_ref``: the bench's ambient may
    change (``w[W_TAMB]``, the heat balance's) while the transformation temperatures, which the
    surface holds relative to the nominal ambient ``t_ref``, stay."""
    temperature = plant[0]
    fraction = plant[1] / w[W_YMAX]
    resistance = fraction * w[W_RA] + (1.0 - fraction) * w[W_RM]
    heating = current > 0.0
    if rk4:
        k1 = heat_rate(temperature, current, resistance, heating, w)
        k2 = heat_rate(temperature + 0.5 * dt * k1, current, resistance, heating, w)
        k3 = heat_rate(temperature + 0.5 * dt * k2, current, resistance, heating, w)
        k4 = heat_rate(temperature + dt * k3, current, resistance, heating, w)
        temperature += dt * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
    else:
        temperature += dt * heat_rate(temperature, current, resistance, heating, w)
    y = preisach_update(temperature - t_ref, p, stairs, meta)
    plant[0] = temperature
    plant[1] = y
    return y


# -- the bench's imperfections (core/bench.py packs their constants and holds the state)

# Indices into BenchSetup.packed(): per sensor (contraction at BP_SENSOR_Y, temperature at
# BP_SENSOR_T) noise, quantum, bias, lag, delay; the driver; the environment's steps; the fault
# times (ns, inf: never) and which sensors they strike (1.0: yes); where each delay line starts
# in the state array, and its size
SENSOR_FIELDS = 5
S_NOISE, S_QUANTUM, S_BIAS, S_LAG, S_DELAY = range(SENSOR_FIELDS)
BP_SENSOR_Y, BP_SENSOR_T = 0, SENSOR_FIELDS
(BP_A_DELAY, BP_A_QUANTUM, BP_A_SLEW, BP_A_LAG, BP_T_REF, BP_AMBIENT, BP_AMBIENT_AT, BP_HA,
 BP_HA_AT, BP_FREEZE_AT, BP_OFFSET_AT, BP_OFFSET, BP_DROPOUT_AT, BP_DROPOUT_END, BP_BREAK_AT,
 BP_STUCK_AT, BP_OPEN_AT, BP_FAULT_Y, BP_FAULT_T, BP_RING_Y, BP_RING_T, BP_RING_C,
 BP_STATE_SIZE) = range(2 * SENSOR_FIELDS, 2 * SENSOR_FIELDS + 23)
BP_SIZE = BP_STATE_SIZE + 1
# Slots of the bench's state array: sample count, each sensor's lag state and last output, the
# wire's true outputs, the driver's filter state and the current that flowed last, the stuck
# current (NaN until stuck); the delay lines follow from BS_RINGS
(BS_K, BS_LAG_Y, BS_LAG_T, BS_OUT_Y, BS_OUT_T, BS_TRUE_Y, BS_TRUE_T, BS_FILTER, BS_CURRENT,
 BS_STUCK, BS_RINGS) = range(11)


@_jit(cache=True)
def bench_environment(bp, t_ns, w):
    """The ambient and convection steps due at ``t_ns``, written into the wire's constants."""
    if t_ns >= bp[BP_AMBIENT_AT]:
        w[W_TAMB] = bp[BP_AMBIENT]
    if t_ns >= bp[BP_HA_AT]:
        w[W_HA] = bp[BP_HA]


@_jit(cache=True)
def _quantise(value, quantum):
    if quantum > 0.0:
        return quantum * math.floor(value / quantum + 0.5)
    return value


@_jit(cache=True)
def _delayed(bs, ring, delay, k, value, initial):
    """A delay line of ``delay`` whole samples (before sample 0 it held ``initial``)."""
    n = delay + 1
    if k == 0:
        for i in range(n):
            bs[ring + i] = initial
    bs[ring + k % n] = value
    return bs[ring + (k + 1) % n]


@_jit(cache=True)
def _sensor(bp, bs, base, slot, k, dt, x, noise):
    """One sensor: first-order lag (exact for a signal held over dt; it starts at the first
    value), delay, bias and noise; returns the value before quantisation and faults."""
    lag = bp[base + S_LAG]
    if k == 0 or lag == 0.0:
        s = x
    else:
        s = bs[BS_LAG_Y + slot]
        s += (1.0 - math.exp(-dt / lag)) * (x - s)
    bs[BS_LAG_Y + slot] = s
    ring = int(bp[BP_RING_Y + slot])
    v = _delayed(bs, ring, int(bp[base + S_DELAY]), k, s, s)
    return v + bp[base + S_BIAS] + bp[base + S_NOISE] * noise


@_jit(cache=True)
def _measure(bp, bs, base, slot, k, t_ns, dt, x, noise):
    """One sensor's value: ``_sensor``, the offset jump if its faults strike it, the quantum;
    frozen or dropped out (if they strike it), its last value held."""
    faulty = bp[BP_FAULT_Y + slot] != 0.0
    v = _sensor(bp, bs, base, slot, k, dt, x, noise)
    if faulty and t_ns >= bp[BP_OFFSET_AT]:
        v += bp[BP_OFFSET]
    v = _quantise(v, bp[base + S_QUANTUM])
    held = t_ns >= bp[BP_FREEZE_AT] or bp[BP_DROPOUT_AT] <= t_ns < bp[BP_DROPOUT_END]
    if faulty and held and k > 0:
        v = bs[BS_OUT_Y + slot]
    bs[BS_OUT_Y + slot] = v
    return v


@_jit(cache=True)
def bench_sense(bp, bs, t_ns, dt, y, temperature, noise_y, noise_t):
    """The sensors at sample ``bs[BS_K]`` (time ``t_ns``, ``dt`` s after the sample before)
    from the wire's state ``y``, ``temperature``: writes the true outputs (0 mm once the wire
    is broken) and both sensors' values into ``bs``; returns the measured contraction. A
    sensor's offset jump comes before its quantisation; frozen or dropped out, it holds its
    last value."""
    k = int(bs[BS_K])
    if t_ns >= bp[BP_BREAK_AT]:
        y = 0.0
    bs[BS_TRUE_Y] = y
    bs[BS_TRUE_T] = temperature
    _measure(bp, bs, BP_SENSOR_T, 1, k, t_ns, dt, temperature, noise_t)
    return _measure(bp, bs, BP_SENSOR_Y, 0, k, t_ns, dt, y, noise_y)


@_jit(cache=True)
def bench_actuate(bp, bs, t_ns, dt, command):
    """The current that flows over the step of ``dt`` s from sample ``bs[BS_K]`` (time
    ``t_ns``) for the controller's ``command``: delayed by whole samples (0 A before the first
    command), DAC-quantised, then lagged and slew-limited (both from 0 A, over the step: the
    value they reach at its end is held over it); stuck at the current that flowed last, or 0 A
    once the circuit is open. Ends the sample (``bs[BS_K]`` + 1)."""
    k = int(bs[BS_K])
    if k == 0:
        bs[BS_FILTER] = 0.0
        bs[BS_CURRENT] = 0.0
    u = _delayed(bs, int(bp[BP_RING_C]), int(bp[BP_A_DELAY]), k, command, 0.0)
    u = _quantise(u, bp[BP_A_QUANTUM])
    previous = bs[BS_FILTER]
    lag = bp[BP_A_LAG]
    if lag > 0.0:
        u = previous + (1.0 - math.exp(-dt / lag)) * (u - previous)
    slew = bp[BP_A_SLEW]
    if slew > 0.0:
        u = min(max(u, previous - slew * dt), previous + slew * dt)
    bs[BS_FILTER] = u
    if t_ns >= bp[BP_STUCK_AT]:
        if math.isnan(bs[BS_STUCK]):
            bs[BS_STUCK] = bs[BS_CURRENT]
        u = bs[BS_STUCK]
    if t_ns >= bp[BP_OPEN_AT]:
        u = 0.0
    bs[BS_CURRENT] = u
    bs[BS_K] = k + 1
    return u


def _run_steps(step, cparams, cstate, limits, t_ns, reference, rk4, w, p, plant, stairs, meta,
               y_out, temp_out, current_out):
    """Closed loop over samples 0..m-1 of a chunk: the controller ``step`` at sample j, then the
    plant to sample j+1. ``t_ns`` has m+1 entries. Writes current_out[j], y_out[j+1],
    temp_out[j+1].

    ``step`` is any controller's compiled step function (``CONTROLLER_SIGNATURE``: parameters,
    state, reference, contraction, time in ns, current limits -> current); numba types it as a
    first-class function, so this one loop, compiled once and cached, runs every controller.

    Returns the number of steps done: fewer than m only when the staircase needs more room
    (the caller grows it and calls again from there).

    Compiled on first use (``kernel.run_steps``), so that the nodes, which take single steps,
    do not load it at import.
    """
    m = len(t_ns) - 1
    capacity = len(stairs)
    for j in range(m):
        if meta[0] + 2 > capacity:
            return j
        current = step(cparams, cstate, reference[j], plant[1], float(t_ns[j]), limits)
        current_out[j] = current
        dt = (t_ns[j + 1] - t_ns[j]) * NS
        y_out[j + 1] = plant_step(current, dt, rk4[j] != 0, w, p, plant, stairs, meta)
        temp_out[j + 1] = plant[0]
    return m


_BOUND: dict = {}  # step function -> its first-class function object
_STEPS: dict = {}  # step function -> its dispatcher, compiled for CONTROLLER_SIGNATURE


def first_class(step):
    """``step`` as ``run_steps`` takes it: compiled, a first-class function object whose
    address is looked up once (numba's Wrapper Address Protocol) - passing the dispatcher itself
    costs a signature lookup on every call, ~0.1 ms, as long as a short run; interpreted, the
    function itself."""
    _load()
    if not HAVE_NUMBA or CONTROLLER_SIGNATURE is None:
        return step
    bound = _BOUND.get(step)
    if bound is None:
        dispatcher = compiled(step)
        from numba.experimental.function_type import _get_wrapper_address  # with numba only

        class Bound(_types.WrapperAddressProtocol):
            address = _get_wrapper_address(dispatcher, CONTROLLER_SIGNATURE)

            def __wrapper_address__(self) -> int:
                return self.address

            def signature(self):
                return CONTROLLER_SIGNATURE

        bound = _BOUND[step] = Bound()
    return bound


def controller(function):
    """Marks a controller's step function (``CONTROLLER_SIGNATURE``): the function itself,
    compiled by ``compiled`` (or ``first_class``) on its first use and cached, so that
    ``run_steps`` can take it as a first-class function; interpreted without numba. Compiling
    on first use, not at import, means a command or node compiles only the controllers it runs
    (each takes seconds without numba's cache), and one that runs none loads no numba."""
    return function


def compiled(step):
    """``step`` compiled for ``CONTROLLER_SIGNATURE`` (or loaded from numba's cache): the one
    signature that both a call from Python (a node's step) and ``run_steps`` use, so that one
    cache entry serves both and neither compiles another. Interpreted: ``step`` itself."""
    _load()
    if CONTROLLER_SIGNATURE is None:
        return step
    dispatcher = _STEPS.get(step)
    if dispatcher is None:
        dispatcher = step if hasattr(step, "compile") else _njit(cache=True)(step)
        if hasattr(dispatcher, "compile") and not dispatcher.signatures:
            dispatcher.compile(CONTROLLER_SIGNATURE)
        _STEPS[step] = dispatcher
    return dispatcher


class Deferred:
    """A function of another core module compiled like the kernel's (``jit``), on its first
    call from Python, so that importing its module loads no numba. Inside, it reaches the
    kernel's functions as ``kernel.plant_step`` (resolved when it compiles); compiled code
    cannot call it (it is not a numba function)."""

    def __init__(self, function, options: dict) -> None:
        self.function, self.options, self._compiled = function, options, None
        self.__doc__, self.__name__ = function.__doc__, function.__name__

    def __call__(self, *args):
        if self._compiled is None:
            _load()
            self._compiled = _njit(**self.options)(self.function)
        return self._compiled(*args)


def jit(**options):
    """Decorator: ``function`` compiled with numba's ``njit(**options)`` on its first call."""
    return lambda function: Deferred(function, options)


_SOURCES = {name: globals().pop(name) for name in _MARKED}  # reached through __getattr__
_LAZY = {"HAVE_NUMBA", "CONTROLLER_SIGNATURE", "RUN_SIGNATURE", *_MARKED}


def __getattr__(name: str):
    """The kernel's functions and ``HAVE_NUMBA`` load the compiler (``_load``) on first access;
    ``run_steps`` is ``_run_steps`` compiled with ``RUN_SIGNATURE`` (cached) on first use."""
    if name in _LAZY:
        _load()
        return globals()[name]
    if name == "run_steps":
        _load()
        function = (_run_steps if RUN_SIGNATURE is None
                    else _njit(RUN_SIGNATURE, cache=True)(_run_steps))
        globals()["run_steps"] = function
        return function
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
