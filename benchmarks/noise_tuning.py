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

"""What sensor noise does to the J1 optimum PID of 0.25 Hz, and what the derivative filter and
robust tuning buy back (issue 27, item 4; the table of docs/robust.md#tuning-against-noise).

Runs the ``sma-rig optimise`` commands it prints (each ``--json``) for the PID rows, then
scores every optimum on the ideal bench and on the noisy bench over ``--held-out`` noise seeds
that no search saw (``--first-held-out``, ``--first-held-out`` + 1, ...). Rows:

1. the ideal-bench optimum PID (``--method auto``, the default global search; scored on both
   benches), and for comparison the local optimum of the thesis gains' valley that 4 seeded
   Nelder-Mead starts find (``--method nelder-mead --starts 4``: its large kd differentiates
   the noise);
2. the PID re-tuned on one noise seed (``--noise-seed 0``), Nelder-Mead from row 1's gains;
3. the PID tuned robustly: ``--population nominal --population-samples N``, the mean e_n over
   N noise seeds drawn from ``--seed`` (the thesis's wire each time), Nelder-Mead from row 1's
   gains;
4. the PID with a derivative filter (``pid-2dof`` with kp, ki, kd and tf searched; b = c = 1,
   tt = 0, i.e. the thesis's PID plus the filter) tuned on the ideal bench (``auto``, from row
   1's gains and tf = 0.05 s: what the filter buys without noise), and on noise seed 0
   (Nelder-Mead from that optimum);
5. the same tuned robustly over the same N noise seeds as row 3, Nelder-Mead from row 4's
   ideal-bench optimum.

The noisy searches are local (Nelder-Mead from the ideal optimum, within a budget): a noisy run
is the bench's Python loop (0.04-0.05 s), so an ``auto`` search of 1,000-2,500 runs x N seeds
would take 7-17 min a robust row.

Rows 4-5 call the objective ``sma-rig optimise`` builds (``BandObjective``, the members of
``Population.sample``) through the API, with the search narrowed to (kp, ki, kd, tf): the CLI
searches all seven parameters of pid-2dof (whose anti-windup, when the table was measured,
diverged for tt below about half a sample interval and ended such searches; capped since).

Prints the Markdown table and writes everything to ``--out`` (JSON)::

    .venv/bin/python benchmarks/noise_tuning.py --out benchmarks/noise_tuning-2core.json
    .venv/bin/python benchmarks/noise_tuning.py --sensor-noise 0.5 \
        --out benchmarks/noise_tuning-0.5mm-2core.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sma_nodes.app.robust import BandObjective, Member, load_population
from sma_nodes.core import FodSurface, RunConfig, SquareWave, Wire
from sma_nodes.core.optimise import optimise as search
from sma_nodes.core.simulate import run_cost
from sma_nodes.core.space import SearchSpace

SMA_RIG = str(Path(sys.executable).with_name("sma-rig"))
FREQUENCY, CYCLES = 0.25, 2
COMMON = ["--frequency", str(FREQUENCY), "--cycles", str(CYCLES), "--cost", "j1",
          "--seed", "1", "--json"]
LOCAL = [*COMMON, "--method", "nelder-mead"]
NOISE = {"sensor_noise": 0.05, "sensor_quantum": 0.01, "current_delay": 1}  # --sensor-noise


def bench_options() -> list[str]:
    """``NOISE`` as ``sma-rig`` options."""
    return [v for name, value in NOISE.items()
            for v in (f"--{name.replace('_', '-')}", str(value))]
NAMES = {"pid": ("kp", "ki", "kd"),
         "pid-2dof": ("kp", "ki", "kd", "tf", "b_weight", "c_weight", "tt")}


def optimise(args: list[str]) -> tuple[dict, float, list[str]]:
    command = [SMA_RIG, "optimise", *args]
    print("$ " + " ".join(["sma-rig", "optimise", *args]), file=sys.stderr, flush=True)
    began = time.perf_counter()
    out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    return json.loads(out), time.perf_counter() - began, ["sma-rig", "optimise", *args]


FILTERED = ("kp", "ki", "kd", "tf")  # pid-2dof searched with b = c = 1, tt = 0


def filtered_pid(config: RunConfig, x) -> RunConfig:
    """The ``configure`` adapter of rows 4 and 5: (kp, ki, kd, tf) -> a pid-2dof run."""
    return config.with_values(**dict(zip(FILTERED, map(float, x))))


def tune_filtered(start: list[float], noise_seed: int | None, samples: int,
                  budget: int | None, noisy: bool = True, method: str = "nelder-mead"):
    """Rows 4 (one noise seed) and 5 (``samples`` seeds drawn as ``--population nominal``
    draws them), and the filtered PID's ideal-bench optimum (``noisy`` False): ``method``
    over (kp, ki, kd, tf) from ``start``."""
    config = RunConfig(SquareWave(FREQUENCY, CYCLES)).with_values(
        controller="pid-2dof", **(NOISE if noisy else {}), noise_seed=noise_seed or 0)
    members = ((Member(Wire(), FodSurface()),) if noise_seed is not None
               else load_population("nominal").sample(samples, 1, config.bench))
    objective = BandObjective(config, (FREQUENCY,), members, configure=filtered_pid)
    space = SearchSpace(tuple(d for d in config.space().dimensions if d.name in FILTERED))
    began = time.perf_counter()
    result = search(objective, space, [np.array(start)], method=method,
                    max_evaluations=budget, seed=1)
    params = {**dict(zip(FILTERED, map(float, result.x))), "b_weight": 1.0, "c_weight": 1.0,
              "tt": 0.0}
    summary = {"evaluations": result.evaluations, "runs": result.evaluations * len(members),
               "method": method, "agreement": result.agreement,
               "bench_draws": [dict(m.bench) for m in members if m.bench],
               **params}
    command = (f"python benchmarks/noise_tuning.py: pid-2dof over {FILTERED}, "
               + ("the ideal bench" if not noisy
                  else f"noise seed {noise_seed}" if noise_seed is not None
                  else f"{samples} noise seeds drawn (--population nominal, --seed 1)")
               + f", {method} ({budget or 'its default'} evaluations) from {start}")
    return summary, time.perf_counter() - began, [command]


def multiple(agreement: str | None) -> bool:
    """Whether an ``agreement`` ("3/4") counts more than one search."""
    return bool(agreement) and not agreement.endswith("/1")


def params_of(summary: dict, controller: str) -> dict:
    """The optimum's parameters, from a nominal or a robust ``--json`` summary."""
    source = summary["robust"]["params"] if "robust" in summary else summary
    return {name: float(source[name]) for name in NAMES[controller]}


def scores(controller: str, params: dict, seeds: list[int]) -> dict:
    """e_n (J1) on the ideal bench and on the noisy bench over ``seeds``."""
    base = RunConfig(SquareWave(FREQUENCY, CYCLES)).with_values(controller=controller,
                                                                **params)
    ideal = run_cost(base, "j1", True)
    noisy = np.array([run_cost(base.with_values(**NOISE, noise_seed=s), "j1", True)
                      for s in seeds])
    return {"ideal": ideal, "noisy": noisy.tolist(), "mean": float(noisy.mean()),
            "sd": float(noisy.std(ddof=1)), "worst": float(noisy.max())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--held-out", type=int, default=20)
    parser.add_argument("--first-held-out", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=8, help="robust: noise seeds drawn")
    parser.add_argument("--pid-evaluations", type=int, default=300,
                        help="Nelder-Mead budget of a PID search on the noisy bench")
    parser.add_argument("--pid2dof-evaluations", type=int, default=400,
                        help="Nelder-Mead budget of a filtered-PID search (kp, ki, kd, tf)")
    parser.add_argument("--robust-pid-evaluations", type=int, default=300)
    parser.add_argument("--robust-pid2dof-evaluations", type=int, default=400)
    parser.add_argument("--sensor-noise", type=float, default=NOISE["sensor_noise"],
                        help="the noisy bench's sensor noise, mm (sd)")
    parser.add_argument("--out", help="write the results here (JSON)")
    args = parser.parse_args()
    NOISE["sensor_noise"] = args.sensor_noise
    seeds = list(range(args.first_held_out, args.first_held_out + args.held_out))
    rows = []

    def row(label: str, controller: str, summary: dict, wall: float, command: list[str]):
        params = params_of(summary, controller)
        drawn = [d["noise_seed"] for d in summary.get("bench_draws", ())]
        if set(drawn) & set(seeds) or 0 in seeds:
            raise SystemExit(f"held-out seeds {seeds} overlap the tuning seeds {drawn}")
        rows.append({"row": label, "controller": controller, "params": params,
                     "tuning_noise_seeds": drawn, "wall_time_s": wall,
                     "evaluations": summary.get("evaluations",
                                                summary.get("robust", {}).get("evaluations")),
                     "runs": summary.get("runs", summary.get("evaluations")),
                     "agreement": summary.get("agreement",
                                              summary.get("robust", {}).get("agreement")),
                     "command": command, **scores(controller, params, seeds)})
        print(f"{label}: {rows[-1]['mean']:.4f} +- {rows[-1]['sd']:.4f} ({wall:.0f} s)",
              file=sys.stderr, flush=True)
        return params

    ideal, wall, command = optimise([*COMMON, "--method", "auto"])
    x = row("ideal-bench optimum PID", "pid", ideal, wall, command)
    row("PID, the thesis gains' valley (a local optimum)", "pid",
        *optimise([*LOCAL, "--starts", "4"]))
    start = ",".join(f"{x[n]:.6g}" for n in NAMES["pid"])
    start_filtered = [float(f"{x[n]:.6g}") for n in NAMES["pid"]] + [0.05]
    one = [*LOCAL, *bench_options(), "--noise-seed", "0", "--starts", "1"]
    row("PID tuned on noise seed 0", "pid",
        *optimise([*one, "--start", start, "--max-evaluations", str(args.pid_evaluations)]))
    robust = [*LOCAL, *bench_options(), "--population", "nominal", "--population-samples",
              str(args.samples), "--robust-only", "--starts", "1"]
    row(f"PID tuned robustly over {args.samples} noise seeds", "pid",
        *optimise([*robust, "--start", start,
                   "--max-evaluations", str(args.robust_pid_evaluations)]))
    print("$ (API) filtered PID on the ideal bench", file=sys.stderr, flush=True)
    f = row("filtered PID (pid-2dof, tf) tuned on the ideal bench", "pid-2dof",
            *tune_filtered(start_filtered, 0, 1, None, noisy=False, method="auto"))
    start_filtered = [float(f"{f[n]:.6g}") for n in FILTERED]
    print("$ (API) filtered PID on noise seed 0", file=sys.stderr, flush=True)
    row("filtered PID (pid-2dof, tf) tuned on noise seed 0", "pid-2dof",
        *tune_filtered(start_filtered, 0, 1, args.pid2dof_evaluations))
    print(f"$ (API) filtered PID over {args.samples} noise seeds", file=sys.stderr, flush=True)
    row(f"filtered PID (pid-2dof, tf) tuned robustly over {args.samples} noise seeds",
        "pid-2dof", *tune_filtered(start_filtered, None, args.samples,
                                   args.robust_pid2dof_evaluations))

    print(f"| controller | parameters | e_n ideal bench | e_n noisy, mean ± sd over "
          f"{len(seeds)} held-out seeds | worst | search |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        text = ", ".join(f"{n} {v:.4g}" for n, v in r["params"].items())
        print(f"| {r['row']} | {text} | {r['ideal']:.4f} | {r['mean']:.4f} ± {r['sd']:.4f} | "
              f"{r['worst']:.4f} | {r['runs']} runs, {r['wall_time_s']:.0f} s"
              f"{', agreement ' + r['agreement'] if multiple(r['agreement']) else ''} |")
    if args.out:
        Path(args.out).write_text(json.dumps({
            "frequency": FREQUENCY, "cycles": CYCLES, "noise": NOISE, "held_out_seeds": seeds,
            "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                        "platform": platform.platform()},
            "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
