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

"""``optimiser``: finds the parameters of a controller plug-in (``controller``, default ``pid``)
that minimise J1, J2 or J3 for a reference, by Nelder-Mead (thesis coefficients) from several
starts or a global method (differential evolution, CMA-ES, TPE), and publishes its progress.

Backends: ``graph`` drives the rig's plant/controller/reference nodes running under
``rig_namespace`` (each evaluation: parameters set on the controller node, run reset and
started through the services, recorded to a bag, cost read back from it); ``inproc`` runs the
same evaluations in process. Publishes ``~/progress`` (JSON per evaluation) and ``~/result``
(JSON, latched), then exits. With ``journal`` set, an interrupted optimisation resumes.
"""

from __future__ import annotations

import json

from std_msgs.msg import String

from sma_nodes.app.optimise import BACKENDS, OptimiseSettings, best_params, run_optimisation
from sma_nodes.core import RunConfig
from sma_nodes.core import controllers as registry
from sma_nodes.core.costs import COSTS
from sma_nodes.core.optimise import DEFAULT_METHOD, METHODS
from sma_nodes.core.simulate import CONTROLLER
from sma_nodes.nodes import config
from sma_nodes.nodes.base import STATUS_QOS, JobStopped, RigNode, run_task


class OptimiserNode(RigNode):
    interpreted_kernel = False  # its in-process backend runs whole simulations

    def __init__(self) -> None:
        super().__init__("optimiser")
        config.declare_reference(self)
        config.declare_scheme(self)
        config.declare_limits(self)
        config.declare_model(self)
        self.declare_spec(CONTROLLER)
        self.declare("cost", "j1", "cost to minimise", choices=COSTS)
        self.declare("backend", "graph", "graph (runs through the rig's nodes) or inproc",
                     choices=BACKENDS)
        self.declare("rig_namespace", "/", "graph backend: namespace of the running rig")
        self.declare("starts", 8, "number of starting points", 1, 10_000)
        self.declare("seed", 1, "seed of the random starting points and global methods", 0,
                     2**31 - 1)
        self.declare("start", [0.0], "given starting points, flattened (for pid: "
                     "kp,ki,kd,kp,ki,kd,...); [0.0] for none")
        self.declare("method", DEFAULT_METHOD, "search method", choices=METHODS)
        self.declare("max_evaluations", 0, "nelder-mead: evaluations per start; a global method: "
                     "of the whole search; 0 for the method's default", 0, 1_000_000)
        self.declare("journal", "", "journal file to record and resume from ('' for none)")
        self.declare("bag_dir", "bags", "graph backend: folder of the evaluation bags")
        self.declare("timeout", 10.0, "graph backend: seconds to wait for a rig node", 0.1, 3600.0)
        self.validate(self.current_values())
        self.progress_pub = self.create_publisher(String, "~/progress", STATUS_QOS)
        self.result_pub = self.create_publisher(String, "~/result", STATUS_QOS)

    def validate(self, values: dict) -> None:
        self.run_config(values)
        self.settings(values)

    def run_config(self, values: dict) -> RunConfig:
        params = registry.get(values["controller"]).params()
        return RunConfig(config.reference_from(values), params, config.scheme_from(values),
                         config.wire_from(values), config.surface_from(values),
                         config.limits_from(values))

    def settings(self, values: dict) -> OptimiseSettings:
        return OptimiseSettings.from_options(
            registry.get(values["controller"]).space(), values["start"],
            **{**values, "max_evaluations": values["max_evaluations"] or None,
               "journal": values["journal"] or None})

    def optimise(self, stop) -> dict:
        values = self.current_values()
        run_config = self.run_config(values)

        def on_update(progress: dict) -> None:
            if stop.done():
                raise JobStopped("interrupted; the journal keeps the evaluations done so far")
            self.progress_pub.publish(String(data=json.dumps(progress)))

        self.set_state("running", f"optimising {values['cost']}")
        result = run_optimisation(run_config, self.settings(values),
                                  report=lambda text: self.get_logger().info(text.strip()),
                                  on_update=on_update)
        best = best_params(run_config, result.x)
        summary = {"controller": best.controller, **best.as_dict(), "method": values["method"],
                   "cost": result.cost,
                   "evaluations": result.evaluations,
                   "reused_from_journal": result.reused, "wall_time_s": result.wall_time_s,
                   "backend": values["backend"]}
        self.result_pub.publish(String(data=json.dumps(summary)))
        self.set_state("done", f"best cost {result.cost:.6g}")
        self.get_logger().info(f"optimum: {summary}")
        return summary


def main(args=None) -> int:
    return run_task(OptimiserNode, lambda node, stop: node.optimise(stop) and None, args)


if __name__ == "__main__":
    raise SystemExit(main())
