"""Bags: runs as rosbag2 bag folders (``metadata.yaml`` plus ``.mcap`` files), ROS-free.

``metadata`` the format's constants and metadata records; ``writer`` writes a run; ``reader`` reads
ours fast (bulk numpy decoding) and any rosbag2 bag through rosbags; ``recover`` finishes a killed
recorder's file; ``evaluate`` scores a bag offline; ``signals`` reads the identification
signals of any bag; ``foxglove`` writes the Foxglove layout of the rig's topics."""

