"""``live``: serves the rig's topics over the Foxglove WebSocket protocol (foxglove-sdk) while a
run goes on, so Foxglove (Open connection -> Foxglove WebSocket -> ws://localhost:8765) plots
it live with the shipped layout (``share/foxglove/sma_rig.json``).

Forwarded: ``reference``, ``contraction``, ``current``, ``temperature`` (``std_msgs/Float64``,
the very CDR payloads, as the bags hold them) under the names the layout reads (``/reference``,
...: the topic relative to the node's namespace, so one layout serves a rig under any
namespace), and ``/diagnostics`` if anything publishes it.

Decimated for a viewer: per topic, the first sample of every ``1/max_rate`` s of the run's time
(default 50 Hz), each at its step's sim time (lockstep, ``stamp:=step``: the k-th message of a
topic belongs to the k-th ``/clock`` tick, as the recorder logs it) or at its time of receipt
(``stamp:=receipt``, realtime runs). The forwarded samples are thus a defined subset of the
bag's: the same payloads at the same log times. ``/diagnostics`` is forwarded at most
``max_rate`` times a wall-clock second, stamped with the run's time.

The node's subscriptions are one more reliable, keep-all reader on each rig topic (the rig's
data QoS): the rig counts them as any reader before its first sample (``RigNode.
matched_readers``), and the node only counts and forwards, so it keeps up with a lockstep run.
The WebSocket server is foxglove-sdk's (a Rust thread of its own): a slow viewer loses the
oldest messages of its own backlog, it never holds a publisher back.
"""

from __future__ import annotations

import time

import foxglove
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.errors import SmaError
from sma_nodes.nodes.base import DATA_QOS, RigNode, clock_ns_of, run

DEFAULT_PORT = 8765
DEFAULT_RATE_HZ = 50.0
PENDING_MAX = 10_000  # samples held for a /clock tick that does not come


def float64_channel(topic: str, context: foxglove.Context) -> foxglove.Channel:
    """A channel of ``std_msgs/msg/Float64`` in CDR (ros2msg schema), as the bags' channels."""
    schema = foxglove.Schema(name=topics.FLOAT64, encoding="ros2msg",
                             data=topics.MSG_DEFINITIONS[topics.FLOAT64].encode())
    return foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=context)


class LiveNode(RigNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("live", **kwargs)
        host = self.declare("live_host", "127.0.0.1", "address the WebSocket server listens on "
                            "(0.0.0.0: every interface)")
        port = self.declare("live_port", DEFAULT_PORT, "TCP port of the Foxglove WebSocket "
                            "server (0: any free port; the bound one is in ~/status as 'port')",
                            0, 65535, read_only=True)
        self.rate = self.declare("max_rate", DEFAULT_RATE_HZ, "samples forwarded per topic and "
                                 "second of the run's time, at most (the first of every "
                                 "1/max_rate s), Hz", 0.01, 100000.0)
        self.stamp = self.declare("stamp", "step", "step: each sample at the sim time of its "
                                  "step (lockstep); receipt: at its time of arrival (realtime)",
                                  choices=("step", "receipt"))
        self.context_fg = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="sma_nodes live", host=host, port=port,
                                                context=self.context_fg)
        except Exception as error:  # foxglove-sdk raises its own (RuntimeError) kinds
            raise SmaError(f"live_port = {port}: cannot serve on {host}:{port} ({error})") \
                from None
        self.port = self.server.port
        self.channels = {key: float64_channel("/" + key, self.context_fg)
                         for key in topics.SIGNALS}
        self.diagnostics = foxglove.Channel(
            topics.DIAGNOSTICS, message_encoding="cdr", context=self.context_fg,
            schema=foxglove.Schema(name=topics.DIAGNOSTIC_ARRAY, encoding="ros2msg",
                                   data=topics.DIAGNOSTICS_DEFINITION.encode()))
        self.reset()
        for key in topics.SIGNALS:
            self.create_subscription(Float64, key, lambda raw, key=key: self.on_signal(key, raw),
                                     DATA_QOS, raw=True)
        if self.stamp == "step":
            self.create_subscription(Clock, topics.CLOCK, self.on_clock, DATA_QOS, raw=True)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.on_diagnostics,
                                 10, raw=True)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.get_logger().info(f"live view on ws://{host}:{self.port} (Foxglove WebSocket), "
                               f"at most {self.rate:g} samples per topic and second of the run")
        self.set_state("idle", f"ws://{host}:{self.port}")

    def reset(self) -> None:
        """Forget the run before: a new one starts at step 0 (and sim time 0)."""
        self.ticks = 0  # /clock ticks so far
        self.counts = dict.fromkeys(topics.SIGNALS, 0)  # messages so far, per topic
        self.pending: dict[str, dict[int, bytes]] = {key: {} for key in topics.SIGNALS}
        self.kept: dict[int, int] = {}  # step -> its sim time, for the steps forwarded
        self.slot: int | None = None  # the 1/max_rate interval of the last step kept
        self.slots = dict.fromkeys(topics.SIGNALS)  # receipt: per topic
        self.forwarded = dict.fromkeys(topics.SIGNALS, 0)
        self.run_ns = 0  # the run's time as last seen (stamps /diagnostics)
        self.diagnosed: list[float] = []  # wall times of the /diagnostics forwarded lately

    def slot_of(self, t_ns: int) -> int:
        return int(t_ns * self.rate // 1_000_000_000)

    def on_reset(self, _request, response):
        self.reset()
        self.server.clear_session()  # viewers drop what they drew: time starts again at 0
        self.set_state("idle", f"ws://localhost:{self.port}")
        response.success, response.message = True, "live view reset"
        return response

    def on_clock(self, raw: bytes) -> None:
        t_ns = clock_ns_of(raw)
        k = self.ticks
        self.ticks = k + 1
        self.run_ns = t_ns
        slot = self.slot_of(t_ns)
        keep = slot != self.slot
        if keep:
            self.slot = slot
            self.kept[k] = t_ns
            if len(self.kept) > 64:  # the steps every topic has passed are not needed
                low = min(self.counts.values())
                self.kept = {i: t for i, t in self.kept.items() if i >= low}
        for key, waiting in self.pending.items():
            payload = waiting.pop(k, None)
            if payload is not None and keep:
                self.forward(key, t_ns, payload)

    def on_signal(self, key: str, raw: bytes) -> None:
        k = self.counts[key]
        self.counts[key] = k + 1
        if self.stamp == "receipt":
            t_ns = self.get_clock().now().nanoseconds
            self.run_ns = t_ns
            slot = self.slot_of(t_ns)
            if slot != self.slots[key]:
                self.slots[key] = slot
                self.forward(key, t_ns, raw)
        elif k < self.ticks:  # its step's tick is here: forwarded if that step is kept
            t_ns = self.kept.get(k)
            if t_ns is not None:
                self.forward(key, t_ns, raw)
        else:  # ahead of /clock (the reference is one sample ahead): until its tick comes
            waiting = self.pending[key]
            waiting[k] = raw
            if len(waiting) > PENDING_MAX:  # no /clock (a realtime rig, with stamp:=step)
                self.warn_once("no clock", f"{len(waiting)} {key} samples and no /clock tick "
                               "for them: not forwarded (stamp:=receipt for a realtime run)")
                waiting.clear()

    def forward(self, key: str, t_ns: int, raw: bytes) -> None:
        self.channels[key].log(raw, log_time=t_ns)
        self.forwarded[key] += 1

    def on_diagnostics(self, raw: bytes) -> None:
        now = time.monotonic()
        self.diagnosed = [t for t in self.diagnosed if now - t < 1.0]
        if len(self.diagnosed) < self.rate:
            self.diagnosed.append(now)
            self.diagnostics.log(raw, log_time=self.run_ns)

    def publish_status(self, **extra) -> None:
        super().publish_status(port=getattr(self, "port", None),
                               forwarded=getattr(self, "forwarded", {}), **extra)

    def destroy_node(self) -> None:
        if getattr(self, "server", None) is not None:
            self.server.stop()
        super().destroy_node()


def main(args=None) -> int:
    return run(LiveNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
