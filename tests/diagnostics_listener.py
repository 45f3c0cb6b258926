"""A /diagnostics subscriber from outside the package (plain rclpy, in a test's own context,
none of sma_nodes' node classes), as rqt_robot_monitor or Foxglove reads the topic."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

LEVELS = {DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR}


def listener(context, arrays: list | None = None) -> tuple[Node, list[DiagnosticStatus]]:
    """A plain node that keeps every DiagnosticStatus that arrives on /diagnostics (and every
    array in ``arrays``), reliable and volatile as rqt_robot_monitor subscribes."""
    node = Node("diagnostics_listener", context=context)
    statuses: list[DiagnosticStatus] = []

    def on_array(array: DiagnosticArray) -> None:
        statuses.extend(array.status)
        if arrays is not None:
            arrays.append(array)

    node.create_subscription(DiagnosticArray, "/diagnostics", on_array,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    return node, statuses


def values(status: DiagnosticStatus) -> dict[str, str]:
    """A status's key-values as a dict."""
    return {kv.key: kv.value for kv in status.values}


def of(statuses: list[DiagnosticStatus], name: str) -> list[DiagnosticStatus]:
    """The statuses named ``name``, in order of arrival."""
    return [s for s in statuses if s.name == name]
