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

"""The live view: the rig's signals served over the Foxglove WebSocket protocol (foxglove-sdk's
server) while a run goes on, decimated for a viewer - written to like a bag (``write(key, t_ns,
payload)``, the very CDR payloads at the bag's log times).

Channels: ``/reference``, ``/contraction``, ``/current``, ``/temperature``
(``std_msgs/msg/Float64``, CDR, ros2msg schema: as the bags' channels), the names the shipped
layout (``share/foxglove/sma_rig.json``) plots, whatever the rig's namespace; and
``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``) if something publishes it.

Decimation: per topic, the first sample of every ``1/rate`` s of the run's time (default 50 Hz);
the forwarded samples are thus a defined subset of the bag's. ``/diagnostics`` goes at most
``rate`` times a wall-clock second. The server runs in foxglove-sdk's own (Rust) threads: a
slow viewer loses the oldest messages of its own backlog, it never holds the caller back.
"""

from __future__ import annotations

import time

from sma_nodes import topics
from sma_nodes.errors import ParameterError

DEFAULT_PORT = 8765
DEFAULT_RATE_HZ = 50.0
HOST = "127.0.0.1"


def _schema(foxglove, name: str):
    text = (topics.DIAGNOSTICS_DEFINITION if name == topics.DIAGNOSTIC_ARRAY
            else topics.MSG_DEFINITIONS[name])
    return foxglove.Schema(name=name, encoding="ros2msg", data=text.encode())


class LiveView:
    """A Foxglove WebSocket server on ``host:port`` (0: any free port; ``port`` is the one
    bound) forwarding at most ``rate`` samples per topic and second of run time."""

    def __init__(self, port: int = DEFAULT_PORT, rate: float = DEFAULT_RATE_HZ,
                 host: str = HOST) -> None:
        import foxglove  # deferred (~30 ms): only a rig or node that serves a view loads it

        self.rate = float(rate)
        self.context = foxglove.Context()  # its own: channels and server of this view only
        # the channels before the server: a viewer that connects at once gets them all in its
        # first advertisement (a channel made later is advertised to it too; this only closes
        # a possible race)
        self.channels = {key: foxglove.Channel("/" + key, schema=_schema(foxglove, kind),
                                               message_encoding="cdr", context=self.context)
                         for key, kind in topics.SIGNALS.items()}
        self.diagnostics = foxglove.Channel(topics.DIAGNOSTICS, message_encoding="cdr",
                                            schema=_schema(foxglove, topics.DIAGNOSTIC_ARRAY),
                                            context=self.context)
        try:
            self.server = foxglove.start_server(name="sma_nodes live", host=host, port=port,
                                                context=self.context)
        except Exception as error:  # foxglove-sdk raises its own (RuntimeError) kinds
            raise ParameterError("live_port", port,
                                 f"cannot serve on {host}:{port} ({error})") from None
        self.host, self.port = host, self.server.port
        self.forwarded = dict.fromkeys(topics.SIGNALS, 0)
        self.slots: dict[str, int | None] = dict.fromkeys(topics.SIGNALS)
        self.run_ns = 0  # the run's time as last written (stamps /diagnostics)
        self.diagnosed: list[float] = []  # wall times of the /diagnostics forwarded lately

    @property
    def url(self) -> str:
        return f"ws://{'localhost' if self.host == HOST else self.host}:{self.port}"

    def reset(self) -> None:
        """A new run: its time starts again at 0, so viewers are told to drop what they drew
        (a new session)."""
        self.slots = dict.fromkeys(topics.SIGNALS)
        self.forwarded = dict.fromkeys(topics.SIGNALS, 0)
        self.run_ns = 0
        self.server.clear_session()

    def write(self, key: str, t_ns: int, payload: bytes) -> bool:
        """Forward a sample of signal ``key`` logged at ``t_ns`` if it is the first of its
        ``1/rate`` s interval (samples of a topic come in time order); whether it went."""
        self.run_ns = t_ns
        slot = int(t_ns * self.rate // 1_000_000_000)
        if slot == self.slots[key]:
            return False
        self.slots[key] = slot
        self.channels[key].log(payload, log_time=t_ns)
        self.forwarded[key] += 1
        return True

    def write_diagnostics(self, payload: bytes) -> bool:
        """Forward a raw DiagnosticArray at the run's time, at most ``rate`` a wall second."""
        now = time.monotonic()
        self.diagnosed = [t for t in self.diagnosed if now - t < 1.0]
        if len(self.diagnosed) >= self.rate:
            return False
        self.diagnosed.append(now)
        self.diagnostics.log(payload, log_time=self.run_ns)
        return True

    def close(self) -> None:
        self.server.stop()
