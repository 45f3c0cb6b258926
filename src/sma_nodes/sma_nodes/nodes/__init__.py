"""The rclpy nodes: thin wrappers that put the core behind the rig's topics and services."""
