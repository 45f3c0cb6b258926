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

"""``plant``: the simulated SMA wire on its bench. Subscribes ``current`` (A); publishes
``contraction`` (mm) and ``temperature`` (°C) as its sensors give them, and the wire's true
``wire/contraction``, ``wire/temperature`` and ``wire/current`` (the current that flows). The
model is ``wire.*`` and ``surface.*`` (the run schema's), with defaults from ``wire_file`` when
given (a fitted wire from ``sma-rig identify``); the bench's imperfections are the schema's
sensor, driver, environment and fault parameters (``core.bench``, all off by default). In
lockstep mode it is the time master: it publishes ``/clock`` and steps only when the
controller's current for the present step has arrived."""

from __future__ import annotations

import json
import math
import threading
import time

from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMessage
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.core import Plant
from sma_nodes.core.bench import Bench
from sma_nodes.core.timing import TIMINGS, PeriodStats, sleep_until
from sma_nodes.errors import ParameterError
from sma_nodes.nodes import config
from sma_nodes.nodes.base import (
    DATA_QOS,
    JobStopped,
    RigNode,
    float64_of,
    run,
    set_thread_priority,
)


class PlantNode(RigNode):
    """The wire model of the core behind the rig's topics and a start/reset/stop service."""

    def __init__(self, **kwargs) -> None:
        """``kwargs`` go to ``rclpy.node.Node`` (namespace, context, parameter_overrides, ...:
        a composed rig builds the node in its own process)."""
        super().__init__("plant", **kwargs)
        config.declare_mode(self)
        config.declare_reference(self)
        config.declare_scheme(self)
        config.declare_limits(self)
        config.declare_model(self)
        config.declare_bench(self)
        self.declare("timing", "thread", "realtime: what paces the steps - thread (a "
                     "dedicated thread sleeping to absolute deadlines, clock_nanosleep) or "
                     "timer (an rclpy timer of the executor)", choices=TIMINGS, read_only=True)
        self.declare("priority", 0, "realtime, timing thread: SCHED_FIFO priority of the "
                     "timing thread (1-99; needs the privilege), 0: normal scheduling",
                     0, 99, read_only=True)
        self.declare_process_priority()
        self.declare("timeout", 10.0, "lockstep: seconds to wait for the controller's current "
                     "before the run fails", *config.PEER_TIMEOUT_S)
        self.validate(self.current_values())
        self.mode = self.param("mode")
        self.plant: Plant | None = None  # built by configure
        self.limits = config.limits_from(self.current_values())
        self.add_post_set_parameters_callback(
            lambda _p: setattr(self, "limits", config.limits_from(self.current_values())))
        self.contraction_pub = self.create_publisher(Float64, topics.CONTRACTION, DATA_QOS)
        self.temperature_pub = self.create_publisher(Float64, topics.TEMPERATURE, DATA_QOS)
        self.wire_pubs = {key: self.create_publisher(Float64, key, DATA_QOS)
                          for key in topics.WIRE_SIGNALS}
        self.clock_pub = (self.create_publisher(ClockMessage, topics.CLOCK, DATA_QOS)
                          if self.mode == "lockstep" else None)
        self.create_subscription(Float64, topics.CURRENT, self.on_current, DATA_QOS, raw=True)
        self.create_service(Trigger, "~/start", self.on_start)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.create_service(Trigger, "~/stop", self.on_stop)
        self.run_id = 0
        self.total = 0  # lockstep: the run's steps
        self.clamped = 0  # currents outside the limits, clamped (since the last start)
        self.replaced = 0  # non-finite currents, replaced by 0 A (since the last start)
        self.current = 0.0  # realtime: the last valid current, held
        self.timer = None
        self.thread: threading.Thread | None = None
        self.halt = threading.Event()
        self.stats: PeriodStats | None = None
        self.summary: dict | None = None
        self.get_logger().info(f"plant ready ({self.mode})")

    # -- life cycle

    def on_configure_node(self) -> None:
        """Load (or compile) the step now, before the node is active: neither a realtime
        deadline nor the controller's first answer must wait for it (a cold compile took ~1 min
        here under load; cached, ~0.1 s)."""
        values = self.current_values()
        self.new_plant(values).step(0.5, 1e-3)
        self.plant = self.new_plant(values)
        self.limits = config.limits_from(values)

    def on_deactivate_node(self) -> None:
        self.stop_run("idle", "stopped")

    def on_cleanup_node(self) -> None:
        self.stop_run("idle", "reset")
        self.plant = None
        self.current = 0.0

    def validate(self, values: dict) -> None:
        config.scheme_from(values).check_steps(config.reference_from(values))
        config.limits_from(values)
        config.wire_from(values)
        config.surface_from(values)
        if config.bench_from(values).enabled and values.get("mode") == "realtime":
            raise ParameterError("mode", "realtime", "the bench's imperfections (sensor, "
                                 "driver, environment, fault parameters) run in lockstep only")

    @staticmethod
    def new_plant(values: dict) -> Plant:
        """The wire at ambient, full martensite, with the model the parameters give."""
        return Plant(config.wire_from(values), config.surface_from(values))

    # -- input checks

    def clean_current(self, value: float) -> float:
        """NaN/±inf -> 0 A (no heating), below/above the limits -> clamped; warn once per kind."""
        low, high = self.limits.low, self.limits.high
        if not math.isfinite(value):
            self.replaced += 1
            self.warn_once("nonfinite", f"current {value!r} A is not finite: using 0 A")
            return 0.0
        if value < low:
            self.clamped += 1
            self.warn_once("low", f"current {value!r} A below {low} A: clamped")
            return low
        if value > high:
            self.clamped += 1
            self.warn_once("high", f"current {value!r} A above {high} A: clamped")
            return high
        return value

    # -- services

    def on_reset(self, _request, response):
        if self.lifecycle == "unconfigured":
            response.success, response.message = False, "reset refused: configure it first"
            return response
        self.stop_run("idle", "reset")
        self.plant = self.new_plant(self.current_values())
        self.current = 0.0
        response.success, response.message = True, "plant reset to ambient, full martensite"
        return response

    def on_stop(self, _request, response):
        was = self.state
        self.stop_run("idle", "stopped")
        response.success, response.message = True, f"stopped (was {was})"
        return response

    def on_start(self, _request, response):
        if self.refuse_unless_active(response, "start"):
            return response
        if self.state == "running":
            response.success, response.message = False, "a run is already going"
            return response
        values = self.current_values()
        self.plant = self.new_plant(values)
        self.bench = Bench(config.bench_from(values), self.plant.wire)
        self.reference = config.reference_from(values)
        self.scheme = config.scheme_from(values)
        self.run_id += 1
        self.steps = 0
        self.clamped = self.replaced = 0
        if self.mode == "lockstep":
            self.t_ns, self.rk4 = self.scheme.grid(self.reference)
            self.k = 0
            self.total = len(self.rk4)
            self.set_state("running", f"run {self.run_id}", run=self.run_id, steps=self.total)
            self.publish_sample()
        else:
            self.start_realtime()
        response.success, response.message = True, f"run {self.run_id} started"
        return response

    def stop_run(self, state: str, detail: str, **extra) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        if self.thread is not None and self.thread is not threading.current_thread():
            self.halt.set()
            self.thread.join()
        self.thread = None
        if self.stats is not None and self.mode == "realtime":
            self.summary = self.stats.summary()
            self.apply_process_priority(False)
        self.set_state(state, detail, run=self.run_id, **extra)

    def publish_status(self, **extra) -> None:
        """The last realtime run's statistics stay in the status until the next run."""
        if self.summary is not None and self.state != "running":
            extra = {"realtime": self.summary, **extra}
        super().publish_status(**extra)

    # -- diagnostics

    def headline(self) -> str:
        realtime = self.mode == "realtime" and self.stats is not None
        if self.state == "running":
            if realtime:
                return f"running run {self.run_id} in real time: step {self.stats.samples}"
            return f"running run {self.run_id}: step {self.k} of {self.total}"
        if self.state == "done":
            steps = self.stats.samples if realtime else self.total
            return f"done: run {self.run_id}, {steps} steps"
        return super().headline()

    def problems(self) -> list[str]:
        problems = super().problems()
        if self.clamped:
            problems.append(f"{self.clamped} currents clamped to "
                            f"[{self.limits.low:g}, {self.limits.high:g}] A")
        if self.replaced:
            problems.append(f"{self.replaced} non-finite currents replaced by 0 A")
        stats = self.stats if self.mode == "realtime" else None
        if stats is not None and stats.missed:
            problems.append(f"{stats.missed} deadlines missed")
        if stats is not None and stats.samples > stats.answered:
            problems.append(f"{stats.samples - stats.answered} samples not answered before "
                            "the next step")
        return problems

    def figures(self) -> dict:
        """Mode, run, clamped and replaced currents; lockstep: the step it is at (waits on)
        and the run's steps; realtime: the period statistics (while running the counts, the
        percentiles once the run is over: they are not computed while it goes)."""
        figures = {**super().figures(), "mode": self.mode, "run": self.run_id,
                   "clamped currents": self.clamped,
                   "non-finite currents (0 A used)": self.replaced}
        if self.mode == "lockstep":
            if self.run_id:
                figures.update({"step": self.k, "steps": self.total})
            return figures
        stats, summary = self.stats, self.summary
        if self.state == "running" and stats is not None:
            figures.update({"steps": stats.samples, "missed deadlines": stats.missed,
                            "late steps": stats.late, "answered": stats.answered,
                            "sim time (s)": stats.sim_ns * 1e-9})
        elif summary is not None:
            figures.update({"steps": summary["steps"], "missed deadlines": summary["missed"],
                            "late steps": summary["late"], "answered": summary["answered"],
                            "sim time (s)": summary["sim_s"], "wall time (s)": summary["wall_s"],
                            "drift": summary["drift"],
                            "period nominal (ms)": summary["period_nominal_ms"]})
            for name, key in (("period error", "period_error"), ("lateness", "lateness"),
                              ("answer latency", "answer_latency")):
                for part in ("p50", "p99", "max"):
                    figures[f"{name} {part} (ms)"] = summary[key][f"{part}_ms"]
        return figures

    # -- lockstep

    def publish_sample(self) -> None:
        t = int(self.t_ns[self.k])
        self.waiting_since = time.monotonic()
        self.publish_data(self.clock_pub, topics.clock_payload(t))
        self.publish_bench_sample()

    def publish_outputs(self) -> None:
        """Realtime (a perfect bench): the wire's state on the sensors' topics and its own."""
        contraction = topics.float64_payload(self.plant.contraction)
        temperature = topics.float64_payload(self.plant.temperature)
        self.publish_data(self.contraction_pub, contraction)
        self.publish_data(self.temperature_pub, temperature)
        self.publish_data(self.wire_pubs[topics.WIRE_CONTRACTION], contraction)
        self.publish_data(self.wire_pubs[topics.WIRE_TEMPERATURE], temperature)

    def publish_bench_sample(self) -> None:
        """Lockstep, sample k: what the sensors give, then the wire's true state
        (``core.bench``: the same calls as ``simulate`` makes)."""
        bench = self.bench
        bench.sense(int(self.t_ns[self.k]), self.plant)
        self.publish_data(self.contraction_pub, topics.float64_payload(bench.contraction))
        self.publish_data(self.temperature_pub, topics.float64_payload(bench.temperature))
        self.publish_data(self.wire_pubs[topics.WIRE_CONTRACTION],
                          topics.float64_payload(bench.true_contraction))
        self.publish_data(self.wire_pubs[topics.WIRE_TEMPERATURE],
                          topics.float64_payload(bench.true_temperature))

    def on_current(self, raw: bytes) -> None:
        current = self.clean_current(float64_of(raw))
        if self.state != "running":
            return
        if self.mode == "realtime":
            self.on_realtime_current(current)
            return
        last = self.k == self.total  # the controller's answer to the last sample
        after = self.k + 1 if not last else self.k
        dt = (int(self.t_ns[after]) - int(self.t_ns[after - 1])) * 1e-9
        flowing = self.bench.actuate(current, dt)
        self.publish_data(self.wire_pubs[topics.WIRE_CURRENT], topics.float64_payload(flowing))
        if last:  # the run is done
            self.stop_run("done", f"run {self.run_id} done", steps=self.total)
            return
        self.bench.advance(self.plant, flowing, dt, bool(self.rk4[self.k]))
        self.k += 1
        self.publish_sample()

    def on_tick(self) -> None:
        if self.state == "running" and self.mode == "realtime":
            stats = self.stats  # counts only while running: percentiles wait for the end
            self.publish_status(run=self.run_id, realtime={
                "steps": stats.samples, "missed": stats.missed, "late": stats.late,
                "answered": stats.answered, "sim_s": stats.sim_ns * 1e-9})
        if self.state == "running" and self.mode == "lockstep":
            self.publish_status(step=self.k)  # the step it waits on: read by a stalled rig
        if (self.state == "running" and self.mode == "lockstep"
                and time.monotonic() - self.waiting_since > self.param("timeout")):
            message = (f"no current for step {self.k} (t = {self.t_ns[self.k] * 1e-9:.3f} s) "
                       f"within {self.param('timeout')} s: is the controller running?")
            self.get_logger().error(message)
            self.stop_run("failed", message)

    # -- realtime

    def start_realtime(self) -> None:
        """Sample 0 goes out now; step k is due k periods later (absolute deadlines) and
        integrates over the time that actually passed since the step before, holding the
        last current: sim time follows the wall clock, and every deadline missed is counted
        (``core.timing.PeriodStats``)."""
        self.period_ns = round(self.param("dt") * 1e9)
        self.end_ns = self.reference.duration_ns
        self.stats, self.summary = PeriodStats(self.period_ns), None
        self.apply_process_priority(True)  # before the timing thread: it inherits it
        self.k = 0
        self.answer_due = False
        self.set_state("running", f"run {self.run_id}", run=self.run_id,
                       timing=self.param("timing"))
        self.stats.begin(time.monotonic_ns())
        self.publish_realtime_sample()
        if self.param("timing") == "timer":
            self.timer = self.create_timer(self.period_ns * 1e-9, self.guarded_step,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self.halt.clear()
            self.thread = threading.Thread(target=self.timing_thread, name="plant-timing",
                                           daemon=True)
            self.thread.start()

    def timing_thread(self) -> None:
        priority = self.param("priority")
        refused = set_thread_priority(priority) if priority else None
        if refused:
            self.warn_later("priority", f"SCHED_FIFO priority {priority} refused ({refused}): "
                            "normal scheduling")
        try:
            while not self.halt.is_set() and self.state == "running":
                sleep_until(self.stats.deadline(self.k + 1))
                if self.halt.is_set():
                    return
                self.guarded_step()
        except JobStopped:  # a signal while publishing was held back: the node is stopping
            return

    def guarded_step(self) -> None:
        """``realtime_step`` (timing thread or timer); whatever it raises but a stop
        (``JobStopped``) ends the run as failed, named: a dead timing thread left the run
        "running", and the process at its realtime priority, until the rig's timeout."""
        try:
            self.realtime_step()
        except JobStopped:
            raise
        except Exception as error:
            message = (f"realtime step {self.k + 1} failed: "
                       f"{type(error).__name__}: {error}")
            self.get_logger().error(message)
            self.stop_run("failed", message)

    def publish_realtime_sample(self) -> None:
        self.sample_ns = time.monotonic_ns()
        self.answer_due = True
        self.publish_outputs()

    def on_realtime_current(self, current: float) -> None:
        """The controller's answer: held from now on; its latency is timed against the last
        sample sent (one answer per sample: the controller answers each contraction)."""
        self.current = current
        if self.answer_due:
            self.answer_due = False
            self.stats.answer(time.monotonic_ns() - self.sample_ns)

    def realtime_step(self) -> None:
        if self.state != "running":
            return
        now = time.monotonic_ns()
        elapsed = now - self.stats.last_ns
        skipped = self.stats.step(now, self.stats.deadline(self.k + 1), not self.answer_due)
        if skipped:
            self.warn_later("overrun", f"step {self.k + 1} ran {skipped} period(s) late: "
                            "deadlines missed (counted in the status)")
        self.publish_data(self.wire_pubs[topics.WIRE_CURRENT],
                          topics.float64_payload(self.current))
        self.plant.step(self.current, elapsed * 1e-9)
        self.k += 1 + skipped
        self.publish_realtime_sample()
        if self.stats.sim_ns >= self.end_ns:
            self.stop_run("done", f"run {self.run_id} done", steps=self.stats.samples,
                          overruns=self.stats.missed)
            self.get_logger().info(f"realtime run {self.run_id}: {json.dumps(self.summary)}")


def main(args=None) -> int:
    return run(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
