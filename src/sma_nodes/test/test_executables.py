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

"""Every executable the package installs, run as ``ros2 run`` finds it (``lib/sma_nodes/NAME``
under the package's prefix in the ament index): the list is the installed package's console
scripts, so a new executable is smoke-tested as soon as setup.py names it.

A node given bad input (a parameter override its schema refuses) ends with status 2 and one
line naming the value, before it joins any graph; every other executable answers ``--help``.
"""

import os
import subprocess
from importlib.metadata import distribution
from pathlib import Path

from ament_index_python.packages import get_package_prefix

PACKAGE = "sma_nodes"
# one refused override per node: the value each must name in its one-line error
BAD_PARAMETER = {
    "plant": ("mode", "bogus"),
    "controller": ("mode", "bogus"),
    "reference": ("mode", "bogus"),
    "exciter": ("mode", "bogus"),
    "recorder": ("learn_timeout", "-1.0"),
    "replay": ("rate", "-1.0"),
    "optimiser": ("backend", "bogus"),
    "live": ("stamp", "bogus"),
}
TIMEOUT_S = 120  # a loaded machine imports numpy, numba and rclpy slowly


def installed_executables() -> dict[str, Path]:
    """NAME -> path of the installed package's console scripts, where ``ros2 run`` looks."""
    lib = Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE
    names = {point.name for point in distribution(PACKAGE).entry_points
             if point.group == "console_scripts"}
    assert names, "the installed package has no console scripts"
    return {name: lib / name for name in sorted(names)}


def test_the_install_holds_every_console_script():
    lib = Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE
    executables = installed_executables()
    assert sorted(path.name for path in lib.iterdir()) == sorted(executables)
    for path in executables.values():
        assert os.access(path, os.X_OK), path


def test_every_executable_starts():
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    started = {}
    for name, path in installed_executables().items():  # all at once: the imports overlap
        if name in BAD_PARAMETER:
            parameter, value = BAD_PARAMETER[name]
            args = ["--ros-args", "-r", f"__ns:=/smoke_{os.getpid()}", "-p",
                    f"{parameter}:={value}"]
        else:
            args = ["--help"]
        started[name] = subprocess.Popen([str(path), *args], env=env, stdout=subprocess.PIPE,
                                         stderr=subprocess.PIPE, text=True)
    failures = []
    for name, process in started.items():
        try:
            out, err = process.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            out, err = process.communicate()
            failures.append(f"{name}: still running after {TIMEOUT_S} s (a node that"
                            " ignores --help? give it an entry in BAD_PARAMETER)")
            continue
        # Fast DDS may warn about shared memory on stderr: not the node's own output
        lines = [line for line in err.splitlines() if "RTPS_TRANSPORT_SHM" not in line]
        if name in BAD_PARAMETER:
            parameter, value = BAD_PARAMETER[name]
            ok = (process.returncode == 2 and len(lines) == 1
                  and lines[0].startswith(f"{name}: error: {parameter} = ")
                  and value in lines[0])
        else:
            ok = process.returncode == 0 and out.startswith("usage:")
        if not ok:
            failures.append(f"{name}: status {process.returncode}\n{out}{err}")
    assert not failures, "\n".join(failures)
