"""The rigs that start and drive the nodes: the process rig, the composed rig (one process) and
the foreign-controller rig, and the run entry points built on them."""

