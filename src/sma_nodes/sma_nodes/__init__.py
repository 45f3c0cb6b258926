"""sma_nodes: a ROS 2 virtual actuator rig for a shape-memory-alloy wire (Chau, 2007).

Importing the package (or any module of it) sets up nothing: the executables set up process
lifetime themselves (``sma_nodes.__main__``)."""

__version__ = "0.1.0"
