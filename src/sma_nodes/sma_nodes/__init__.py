"""sma_nodes: a ROS 2 virtual actuator rig for a shape-memory-alloy wire (Chau, 2007)."""

__version__ = "0.1.0"
