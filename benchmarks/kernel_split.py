"""Where the scalar run's time goes, for every controller, measured side by side in one process:
the compiled run loop alone (``kernel.run_steps`` with the controller as a first-class function,
as ``simulate`` calls it), the same loop specialised per controller (a closure that numba
compiles with the controller's step as a constant, so LLVM can inline it: what issue 14's
"kernel at the limit" tried), and the whole ``simulate()`` (grid, plant and controller set-up,
cost accumulation). Prints JSON; best of ``--repeats`` each.

    python benchmarks/kernel_split.py --repeats 50 > kernel_split.json
"""

import argparse
import json
import os
import platform
import time

import numpy as np
from numba import njit

from sma_nodes.app.bench import controller_config
from sma_nodes.core import controllers, kernel, simulate
from sma_nodes.core.simulate import CHUNK_STEPS, Controller, Plant, grid_chunks


def specialised(step):
    """``kernel._run_steps`` with ``step`` fixed at compile time (not cached: a closure)."""
    inlined = njit(inline="always")(step.py_func)
    plant_step, ns = kernel.plant_step, kernel.NS

    @njit
    def loop(cparams, cstate, limits, t_ns, reference, rk4, w, p, plant, stairs, meta, y_out,
             temp_out, current_out):
        m = len(t_ns) - 1
        capacity = len(stairs)
        for j in range(m):
            if meta[0] + 2 > capacity:
                return j
            current = inlined(cparams, cstate, reference[j], plant[1], float(t_ns[j]), limits)
            current_out[j] = current
            dt = (t_ns[j + 1] - t_ns[j]) * ns
            y_out[j + 1] = plant_step(current, dt, rk4[j] != 0, w, p, plant, stairs, meta)
            temp_out[j + 1] = plant[0]
        return m

    return lambda *arrays: loop(*arrays[1:])


def loop_seconds(config, loop, step) -> tuple[float, np.ndarray]:
    """Seconds inside the run loop for one run of ``config`` (set-up excluded), and y."""
    plant = Plant(config.wire, config.surface)
    controller = Controller(config.controller, config.limits, config.wire, config.surface)
    inside, ys = 0.0, []
    for t_ns, rk4, r in grid_chunks(config.scheme, config.reference, CHUNK_STEPS):
        m = len(rk4)
        y, temperature, current = np.empty(m + 1), np.empty(m + 1), np.empty(m + 1)
        y[0], temperature[0] = plant.contraction, plant.temperature
        done = 0
        while done < m:
            pre = plant.preisach
            began = time.perf_counter()
            done += loop(step, controller.packed, controller.state, controller.packed_limits,
                         t_ns[done:], r[done:], rk4[done:], plant.packed, pre.packed,
                         plant.state, pre.stairs, pre.meta, y[done:], temperature[done:],
                         current[done:])
            inside += time.perf_counter() - began
            if done < m:
                pre.grow()
        ys.append(y[:-1])
    return inside, np.concatenate(ys)


parser = argparse.ArgumentParser()
parser.add_argument("--repeats", type=int, default=50)
args = parser.parse_args()
result = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
                     f"{platform.python_version()}", "load_average_start": list(os.getloadavg())}
for name in controllers.names():
    config = controller_config(name)
    spec = controllers.get(name)
    paths = {"first_class": (kernel.run_steps, kernel.first_class(spec.step)),
             "specialised": (specialised(spec.step), None)}
    steps = simulate(config).steps
    ys = {path: loop_seconds(config, *arguments)[1] for path, arguments in paths.items()}
    best = {path: min(loop_seconds(config, *arguments)[0] for _ in range(args.repeats))
            for path, arguments in paths.items()}
    whole = float("inf")
    for _ in range(args.repeats):
        began = time.perf_counter()
        simulate(config)
        whole = min(whole, time.perf_counter() - began)
    result[name] = {
        "steps": steps,
        "loop_first_class_steps_per_s": steps / best["first_class"],
        "loop_specialised_steps_per_s": steps / best["specialised"],
        "specialised_to_first_class": best["first_class"] / best["specialised"],
        "simulate_steps_per_s": steps / whole,
        "loop_share_of_simulate": best["first_class"] / whole,
        "same_result": bool(np.array_equal(ys["first_class"], ys["specialised"])),
    }
result["load_average_end"] = list(os.getloadavg())
print(json.dumps(result, indent=1))
