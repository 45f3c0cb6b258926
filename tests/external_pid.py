"""A PID controller for the sma_nodes rig written as a user would write one: plain rclpy, no
sma_nodes import - only the rig's lockstep contract (docs/foreign-controllers.md).

* subscribes ``reference`` and ``contraction`` (std_msgs/Float64) and ``/clock`` (the sample
  times; run it with ``-r /clock:=/NS/clock``), all reliable, keep-all, volatile;
* pairs the k-th message of each into sample k and publishes exactly one ``current`` for it;
* resets its state when a run's first sample (t = 0) arrives.

The law is eq. 4.1 as SPEC.md states it: e_k = r_k - y_k; trapezoid integral; backward
difference over the sample interval (e_{-1} = e_0); output clamped to [current_min,
current_max]; while the reference is 0 the current is 0 and the integral is reset.

Test-only misbehaviour (``fault``): ``silent`` stops answering at sample ``fault_sample``,
``twice`` answers it twice, ``nonfinite`` answers it with NaN; ``--no-parameter-services``
(before ``--ros-args``) starts it without the parameter services, as on a microcontroller.

    python3 external_pid.py --ros-args -r __ns:=/rig1 -r /clock:=/rig1/clock -p kp:=2.0
"""

import sys
from collections import deque

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)


class ExternalPid(Node):
    def __init__(self, parameter_services: bool = True) -> None:
        super().__init__("pid", start_parameter_services=parameter_services)
        for name, default, description in (
                ("kp", 1.0, "proportional gain, A/mm"), ("ki", 0.0, "integral gain, A/(mm s)"),
                ("kd", 0.0, "derivative gain, A s/mm"), ("current_min", 0.0, "A"),
                ("current_max", 1.0, "A")):
            self.declare_parameter(name, default, ParameterDescriptor(
                description=description,
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e6)]))
        self.declare_parameter("fault", "none", ParameterDescriptor(
            description="test only: none, silent, twice or nonfinite at sample fault_sample"))
        self.declare_parameter("fault_sample", 5)
        self.current = self.create_publisher(Float64, "current", QOS)
        self.references, self.contractions, self.times = deque(), deque(), deque()
        self.create_subscription(Float64, "reference",
                                 lambda m: self.take(self.references, m.data), QOS)
        self.create_subscription(Float64, "contraction",
                                 lambda m: self.take(self.contractions, m.data), QOS)
        self.create_subscription(Clock, "/clock", lambda m: self.take(
            self.times, m.clock.sec * 1_000_000_000 + m.clock.nanosec), QOS)
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.previous_error = 0.0
        self.previous_t = 0
        self.has_previous = False
        self.sample = 0

    def take(self, queue: deque, value) -> None:
        queue.append(value)
        while self.references and self.contractions and self.times:
            self.answer(self.references.popleft(), self.contractions.popleft(),
                        self.times.popleft())

    def value(self, name: str):
        return self.get_parameter(name).value

    def law(self, reference: float, contraction: float, t_ns: int) -> float:
        error = reference - contraction
        derivative = 0.0
        if self.has_previous:
            dt = (t_ns - self.previous_t) * 1e-9
            self.integral += 0.5 * (self.previous_error + error) * dt
            derivative = (error - self.previous_error) / dt
        self.previous_error, self.previous_t, self.has_previous = error, t_ns, True
        if reference == 0.0:
            self.integral = 0.0
            return 0.0
        current = (self.value("ki") * self.integral + self.value("kp") * error
                   + self.value("kd") * derivative)
        return min(max(current, self.value("current_min")), self.value("current_max"))

    def answer(self, reference: float, contraction: float, t_ns: int) -> None:
        if t_ns == 0:  # a new run's first sample: a fresh controller
            self.reset()
        current = self.law(reference, contraction, t_ns)
        fault = self.value("fault") if self.sample == self.value("fault_sample") else "none"
        self.sample += 1
        if fault == "silent" or (self.value("fault") == "silent"
                                 and self.sample > self.value("fault_sample")):
            return
        if fault == "nonfinite":
            current = float("nan")
        self.current.publish(Float64(data=current))
        if fault == "twice":
            self.current.publish(Float64(data=current))


def main() -> None:
    rclpy.init()
    node = ExternalPid(parameter_services="--no-parameter-services" not in sys.argv)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
