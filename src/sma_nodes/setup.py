"""ament_python package: `colcon build` installs the node executables into lib/sma_nodes so
that `ros2 run sma_nodes <exe>` finds them; `pip install -e` puts them on a virtualenv's PATH."""

from setuptools import find_packages, setup

PACKAGE = "sma_nodes"
# The package's executables, listed once: every console script starts in sma_nodes.__main__
# (process lifetime first, then the target below, found through the entry-point group
# "sma_nodes.executables"); the rig starts nodes as ``python -m sma_nodes NAME``.
NODES = {
    "plant": "sma_nodes.nodes.plant:main",
    "controller": "sma_nodes.nodes.controller:main",
    "reference": "sma_nodes.nodes.reference:main",
    "recorder": "sma_nodes.nodes.recorder:main",
    "replay": "sma_nodes.nodes.replay:main",
    "optimiser": "sma_nodes.app.optimiser_node:main",
    "exciter": "sma_nodes.nodes.exciter:main",
    "live": "sma_nodes.nodes.live:main",
}

EXECUTABLES = {**NODES, "sma-rig": "sma_nodes.cli:main"}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    package_data={PACKAGE: ["nodes/fastdds.xml"]},  # nodes.base.discovery_profile
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/foxglove", ["share/foxglove/sma_rig.json"]),
    ],
    python_requires=">=3.10",
    install_requires=["numpy", "scipy", "mcap", "pyyaml", "rosbags", "foxglove-sdk"],
    extras_require={"fast": ["numba"], "plots": ["matplotlib"]},
    zip_safe=True,
    maintainer="sma_nodes developers",
    maintainer_email="sma-nodes@example.invalid",
    description="ROS 2 virtual actuator rig for an SMA wire: plant, PID, reference, optimiser.",
    license="Apache-2.0",
    tests_require=["pytest"],  # as `ros2 pkg create` writes it: colcon test runs pytest on test/
    entry_points={
        "console_scripts": [f"{name} = sma_nodes.__main__:main" for name in EXECUTABLES],
        "sma_nodes.executables": [f"{name} = {target}" for name, target in EXECUTABLES.items()],
    },
)
