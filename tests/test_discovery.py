# Copyright 2026 sma_nodes developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""The rig's Fast DDS discovery profile (``nodes.base.discovery_profile``): loaded by the rig's
processes unless the user has a profile of their own or another RMW; a valid Fast DDS profile
that changes discovery and nothing else. (What it buys, a node seen at its start rather than 3 s
later under load, is measured in docs/reliability.md, not timed here.)"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest

from sma_nodes.core import Gains, RunConfig, SquareWave
from sma_nodes.nodes.base import DISCOVERY_PROFILE, USER_PROFILES, discovery_profile

FASTDDS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"
PROFILE_VARIABLES = (*USER_PROFILES, "RMW_IMPLEMENTATION")


@pytest.fixture
def clean(monkeypatch):
    for name in PROFILE_VARIABLES:  # unset for the test, as they were after it
        monkeypatch.setenv(name, "")
        monkeypatch.delenv(name)
    return monkeypatch


def test_the_profile_is_set_unless_the_user_has_one_or_another_rmw(clean):
    for rmw in (None, "", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp"):
        if rmw is not None:
            clean.setenv("RMW_IMPLEMENTATION", rmw)
        with discovery_profile():
            assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(DISCOVERY_PROFILE), rmw
        assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ  # restored after the block
    clean.delenv("RMW_IMPLEMENTATION")
    for name in USER_PROFILES:  # the user's own profile is left alone, whichever variable
        clean.setenv(name, "/theirs.xml")
        with discovery_profile():
            assert os.environ[name] == "/theirs.xml"
            assert os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") in (None, "/theirs.xml")
        assert os.environ[name] == "/theirs.xml"
        clean.delenv(name)
    clean.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "")  # set but empty: not a profile
    with discovery_profile():
        assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(DISCOVERY_PROFILE)
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == ""
    clean.setenv("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")
    with discovery_profile():
        assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == ""


def test_a_node_process_holds_the_profile_while_it_inits_and_makes_its_node(clean):
    """``_main`` (every node's, ``ros2 run`` included) has the profile set when rclpy is
    initialised and when the node (the process's participant) is made."""
    from rclpy.task import Future

    from sma_nodes.errors import SmaError
    from sma_nodes.nodes import base

    seen = []

    def record(*_args, **_kwargs):
        seen.append(os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"))

    class Refused:
        interpreted_kernel = False
        __name__ = "RefusedNode"

        def __init__(self):
            record()
            raise SmaError("refused on purpose")

    clean.setattr(base.rclpy, "init", record)
    clean.setattr(base, "install_signal_handlers", Future)
    assert base._main(Refused, [], lambda node, stop: 0) == 2
    assert seen == [str(DISCOVERY_PROFILE)] * 2
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ


def test_the_profile_changes_discovery_only():
    """One default participant profile, whose only settings are SPDP's announcements: more
    initial ones and a shorter period than Fast DDS's defaults (5 x 100 ms, then 3 s)."""
    root = ElementTree.parse(DISCOVERY_PROFILE).getroot()
    participants = root.findall(f"{FASTDDS}participant")
    assert len(participants) == 1 and participants[0].get("is_default_profile") == "true"
    rtps = participants[0].find(f"{FASTDDS}rtps")
    assert [child.tag for child in rtps] == [f"{FASTDDS}builtin"]
    config = rtps.find(f"{FASTDDS}builtin/{FASTDDS}discovery_config")
    assert [child.tag for child in config] == [f"{FASTDDS}initialAnnouncements",
                                                f"{FASTDDS}leaseAnnouncement"]
    initial = config.find(f"{FASTDDS}initialAnnouncements")
    assert int(initial.findtext(f"{FASTDDS}count")) > 5
    assert int(initial.findtext(f"{FASTDDS}period/{FASTDDS}nanosec")) == 100_000_000
    assert int(config.findtext(f"{FASTDDS}leaseAnnouncement/{FASTDDS}sec")) < 3
    # the tests' UDP profile (killed processes) announces the same way
    tests = ElementTree.parse(Path(__file__).with_name("fastdds") / "udp.xml").getroot()
    ours = {e.tag: (e.text or "").strip() for e in config.iter()}
    theirs = {e.tag: (e.text or "").strip()
              for e in tests.find(f".//{FASTDDS}discovery_config").iter()}
    assert ours == theirs


def test_a_rigs_node_processes_run_with_the_profile(clean, domain):
    """The rig sets it before its own participant and its nodes inherit it (their
    ``/proc/PID/environ``), and the run is the same run."""
    from sma_nodes.core import simulate
    from sma_nodes.ros.rig import Rig

    config = RunConfig(SquareWave(1.0, 1), Gains(1.1477, 0.4265, 1.346))
    with Rig(config, timeout=30.0) as rig:
        result = rig.run()
        for name, process in rig.processes.items():
            environ = Path(f"/proc/{process.pid}/environ").read_bytes().split(b"\0")
            assert f"FASTRTPS_DEFAULT_PROFILES_FILE={DISCOVERY_PROFILE}".encode() in environ, name
    assert result.costs.j1 == pytest.approx(simulate(config).costs.j1, rel=1e-12)
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ  # not for what this process
    # starts after the rig's participant is made
