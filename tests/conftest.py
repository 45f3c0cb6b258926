"""Shared fixtures. ROS fixtures live in ros_harness.py and are only imported by ROS tests."""

import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
sys.path.insert(0, str(TESTS))

pytest_plugins = ["ros_harness"]
