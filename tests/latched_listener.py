"""A subscriber from outside the package (plain rclpy, no sma_nodes): listens on the String
topics named on its command line with the status QoS (reliable, transient local, keep last 1)
and prints ``matched TOPIC`` once a publisher is seen, then ``TOPIC DATA`` per message."""

import sys

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("latched_listener")
    subscriptions = [node.create_subscription(
        String, topic, lambda message, topic=topic: print(topic, message.data, flush=True), QOS)
        for topic in sys.argv[1:]]
    matched = set()
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)
        for subscription in subscriptions:
            if subscription.topic_name not in matched and subscription.get_publisher_count():
                matched.add(subscription.topic_name)
                print("matched", subscription.topic_name, flush=True)


if __name__ == "__main__":
    main()
