"""sma_nodes: a ROS 2 virtual actuator rig for a shape-memory-alloy wire (Chau, 2007)."""

from sma_nodes import lifetime as _lifetime

__version__ = "0.1.0"

# in the package's own executables only: quiet signals during start-up, follow the parent
_lifetime.on_start()
