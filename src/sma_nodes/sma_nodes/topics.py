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

"""The rig's topics, message types and QoS, defined once (ROS-free, so that the bag module and
the nodes share them).

Every rig topic is relative (``reference``, ``current``, ...) so a whole rig runs under a
namespace. QoS is reliable, volatile, keep-all: a lockstep run must lose no sample, and a slow
subscriber (a recorder, a controller fed by a fast replay) must hold the publisher back rather
than lose samples (keep-last would overwrite unacknowledged ones).
"""

from __future__ import annotations

import re
import struct

import yaml

from sma_nodes.errors import ParameterError

FLOAT64 = "std_msgs/msg/Float64"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"

REFERENCE = "reference"  # mm, reference generator -> controller
CURRENT = "current"  # A, controller -> plant
CONTRACTION = "contraction"  # mm, plant -> controller
TEMPERATURE = "temperature"  # °C, plant
# the wire's true state, published by the plant beside what its sensors give on contraction and
# temperature (core.bench): a controller subscribes to the sensors only
WIRE_CONTRACTION = "wire/contraction"  # mm, the true contraction
WIRE_TEMPERATURE = "wire/temperature"  # °C, the true temperature
WIRE_CURRENT = "wire/current"  # A, the current that flows (after the driver's imperfections)
CLOCK = "/clock"  # sim time, published by the plant in lockstep mode
FOREIGN_NAMESPACE = "/rig"  # where --controller external looks for a foreign controller node
DIAGNOSTICS = "/diagnostics"  # every node's health (diagnostic_msgs): absolute, as tools expect

SIGNALS = {REFERENCE: FLOAT64, CURRENT: FLOAT64, CONTRACTION: FLOAT64, TEMPERATURE: FLOAT64}
WIRE_SIGNALS = {WIRE_CONTRACTION: FLOAT64, WIRE_TEMPERATURE: FLOAT64, WIRE_CURRENT: FLOAT64}
RECORDED = {CLOCK: CLOCK_TYPE, **SIGNALS, **WIRE_SIGNALS}


def rig_key(topic: str) -> str:
    """The rig topic a topic name under any namespace is: ``wire/contraction`` for
    ``/rig/wire/contraction``, else its last name component (``contraction``, ``clock``)."""
    parts = topic.strip("/").split("/")
    wire = "/".join(parts[-2:])
    return wire if wire in WIRE_SIGNALS else parts[-1]


def matches(topic: str, key: str) -> bool:
    """Whether ``topic`` (any namespace) is rig topic ``key``: its last name components are
    ``key``'s, and ``contraction`` is not ``wire/contraction`` (the wire's true one)."""
    parts = topic.strip("/").split("/")
    want = key.strip("/").split("/")
    if parts[-len(want):] != want:
        return False
    return not (len(want) == 1 and len(parts) > 1 and parts[-2] == "wire"
                and f"wire/{want[0]}" in WIRE_SIGNALS)


# QoS of the rig's data topics (and of /clock): the single definition, used by every node and
# written into bags as the offered QoS profile.
DATA_QOS = {"history": "keep_all", "depth": 1000, "reliability": "reliable",
            "durability": "volatile"}
STATUS_QOS = {"history": "keep_last", "depth": 1, "reliability": "reliable",
              "durability": "transient_local"}
# /diagnostics: what diagnostic_updater publishes with (rclcpp/rclpy ``create_publisher(...,
# "/diagnostics", 1)``: keep-last 1, reliable, volatile), so every aggregator and monitor built
# for it matches (diagnostic_aggregator subscribes keep-last 1000, system defaults)
DIAGNOSTICS_QOS = {"history": "keep_last", "depth": 1, "reliability": "reliable",
                   "durability": "volatile"}

MSG_DEFINITIONS = {
    FLOAT64: "float64 data\n",
    CLOCK_TYPE: ("builtin_interfaces/Time clock\n" + "=" * 80 + "\n"
                 "MSG: builtin_interfaces/Time\n"
                 "int32 sec\n"
                 "uint32 nanosec\n"),
}


# RIHS01 type description hashes (REP-2011), as rclpy reports them for every endpoint
# (``topic_type_hash``) and Jazzy's rosbag2 writes them (``type_description_hash``); the tests
# check them against rclpy and against rosbags' own computation.
TYPE_HASHES = {
    FLOAT64: "RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a",
    CLOCK_TYPE: "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
}


# The rig's messages travel as raw CDR payloads (rclpy's ``raw=True`` subscriptions and
# ``publish(bytes)``): a Float64 or a Clock is 12 bytes, and skipping rclpy's message objects
# takes about a fifth off the cost of every message in the lockstep loop.
CDR_LE = b"\x00\x01\x00\x00"  # CDR encapsulation header, little endian
_FLOAT64 = struct.Struct("<4sd")
_CLOCK = struct.Struct("<4siI")


def float64_payload(value: float) -> bytes:
    """CDR payload of a std_msgs/Float64."""
    return _FLOAT64.pack(CDR_LE, value)


def _check_payload(payload: bytes, kind: str) -> None:
    if len(payload) != 12 or payload[:4] != CDR_LE:
        raise ValueError(f"not a little-endian CDR {kind}: {payload[:16]!r}")


def float64_value(payload: bytes) -> float:
    """The value of a std_msgs/Float64 CDR payload (ValueError if it is not one)."""
    _check_payload(payload, "Float64")
    return _FLOAT64.unpack(payload)[1]


def clock_payload(t_ns: int) -> bytes:
    """CDR payload of a rosgraph_msgs/Clock at ``t_ns``."""
    return _CLOCK.pack(CDR_LE, t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def clock_ns(payload: bytes) -> int:
    """The time in ns of a rosgraph_msgs/Clock CDR payload (ValueError if it is not one)."""
    _check_payload(payload, "Clock")
    _, sec, nanosec = _CLOCK.unpack(payload)
    return sec * 1_000_000_000 + nanosec


# What rmw reports for a duration that is not set (RMW_DURATION_INFINITE), and Jazzy writes
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}


def qos_profiles(profile: dict) -> list[dict]:
    """rosbag2's ``offered_qos_profiles`` (version 9: a list of mappings) for one profile."""
    return [{"history": profile["history"], "depth": profile["depth"],
             "reliability": profile["reliability"], "durability": profile["durability"],
             "deadline": dict(INFINITE_DURATION), "lifespan": dict(INFINITE_DURATION),
             "liveliness": "automatic",
             "liveliness_lease_duration": dict(INFINITE_DURATION),
             "avoid_ros_namespace_conventions": False}]


def qos_yaml(profile: dict) -> str:
    """The same as the YAML string that MCAP channel metadata ``offered_qos_profiles`` holds."""
    return yaml.safe_dump(qos_profiles(profile), sort_keys=False)


def resolve(namespace: str, topic: str) -> str:
    """Fully qualified name of a rig topic under ``namespace`` (absolute names unchanged)."""
    if topic.startswith("/"):
        return topic
    namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{namespace}/{topic}"


_TOKEN = r"[A-Za-z_][A-Za-z0-9_]*"
_NAME = re.compile(rf"/?{_TOKEN}(/{_TOKEN})*")


def check_namespace(namespace: str, what: str = "namespace") -> str:
    """A ROS namespace (``/rig1``, ``rig1/a``; ``/`` the root): tokens of letters, digits and
    ``_`` not starting with a digit, separated by single ``/`` (rcl's rules), else a
    ParameterError naming ``what`` and the value. Returns it unchanged."""
    if namespace != "/" and not _NAME.fullmatch(str(namespace).rstrip("/") or "x/"):
        raise ParameterError(what, namespace, "not a ROS namespace (e.g. /rig1: letters, "
                             "digits and _ between single /, no token starting with a digit)")
    return namespace


def check_topic(topic: str, what: str = "topic") -> str:
    """A ROS topic name (``/rig1/contraction``, ``contraction``), by the same rules."""
    if not _NAME.fullmatch(str(topic)):
        raise ParameterError(what, topic, "not a ROS topic name (e.g. /rig1/contraction: "
                             "letters, digits and _ between single /)")
    return topic


# /diagnostics (absolute: one for the whole system), forwarded by the live view if a node
# publishes it; the full ros2msg definition as Foxglove reads a schema (dependencies inlined)
DIAGNOSTICS = "/diagnostics"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
_SEPARATOR = "=" * 80 + "\n"
DIAGNOSTICS_DEFINITION = (  # not a rig topic: not in MSG_DEFINITIONS (the bags' schemas)
    "std_msgs/Header header\n"
    "DiagnosticStatus[] status\n"
    f"{_SEPARATOR}MSG: std_msgs/Header\n"
    "builtin_interfaces/Time stamp\n"
    "string frame_id\n"
    f"{_SEPARATOR}MSG: builtin_interfaces/Time\n"
    "int32 sec\n"
    "uint32 nanosec\n"
    f"{_SEPARATOR}MSG: diagnostic_msgs/DiagnosticStatus\n"
    "byte OK=0\n"
    "byte WARN=1\n"
    "byte ERROR=2\n"
    "byte STALE=3\n"
    "byte level\n"
    "string name\n"
    "string message\n"
    "string hardware_id\n"
    "KeyValue[] values\n"
    f"{_SEPARATOR}MSG: diagnostic_msgs/KeyValue\n"
    "string key\n"
    "string value\n")
