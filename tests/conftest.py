"""Shared fixtures. ROS fixtures live in ros_harness.py and are only imported by ROS tests.

A fatal signal in any test process prints every thread's stack (``crash_stacks.py``: pytest's
own stderr, whatever rclpy does to faulthandler; ``PYTHONFAULTHANDLER=1`` for every process a
test starts). Temporary files (a failed run's node logs, scratch bags) go under the test's own
``tmp_path``, in process and in the processes it starts."""

import sys
import tempfile
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
sys.path.insert(0, str(TESTS))

pytest_plugins = ["crash_stacks", "ros_harness"]

# Tests that kill processes with SIGKILL: their participants talk over UDP only, so a killed
# one leaves no Fast DDS shared-memory segment in /dev/shm (a SIGKILLed participant cannot
# remove its own; with the default transports each leaves ~5 files); the processes they start
# load fastdds/udp.xml (UDP only, 4 MiB socket buffers). The other tests keep Fast DDS's
# defaults (shared memory on one machine), as a user's rig has them: a profile that listed the
# default transports itself (shared memory and UDP) made test_replay slower and flaky.
KILLING = {"test_faults", "test_reliability", "test_recorder_by_hand", "test_bag_foreign",
           "test_rig", "test_external", "test_hold_back", "test_optimiser_backends"}


@pytest.fixture(autouse=True)
def own_temp_and_transport(request, tmp_path, monkeypatch):
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setenv("TMPDIR", str(temp))
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    if request.module.__name__ in KILLING:
        monkeypatch.setenv("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")  # this process's, per participant
        monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", str(TESTS / "fastdds" / "udp.xml"))
