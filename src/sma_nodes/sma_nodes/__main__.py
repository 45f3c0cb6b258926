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

"""Every executable of the package starts here: ``python -m sma_nodes NAME [ARGS]`` and each
console script (``sma-rig``, ``ros2 run sma_nodes plant`` ...; the script's own name is NAME).

Process lifetime is set up first, before the executable's module and its heavy imports (numpy,
numba, rclpy) load: a signal during those imports ends the process quietly with 128 + signal,
and a process started with a lifeline follows its parent. Importing ``sma_nodes`` (or any part
of it) as a library sets up nothing. The executables are listed once, in setup.py, as the
entry-point group ``sma_nodes.executables``; this module finds NAME there."""

from __future__ import annotations

import sys
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

from sma_nodes import lifetime

GROUP = "sma_nodes.executables"


def executables() -> dict:
    """NAME -> entry point, from the installed package's metadata."""
    try:
        points = distribution("sma_nodes").entry_points
    except PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
        return {}
    return {point.name: point for point in points if point.group == GROUP}


def main() -> int:
    lifetime.on_start()
    name = Path(sys.argv[0]).name
    if name == "__main__.py":  # python -m sma_nodes NAME ARGS
        if len(sys.argv) < 2:
            print("usage: python -m sma_nodes NAME [ARGS]", file=sys.stderr)
            return 2
        name = sys.argv.pop(1)
        sys.argv[0] = name
    found = executables().get(name)
    if found is None:
        known = ", ".join(sorted(executables()))
        print(f"sma_nodes: no executable {name!r} (one of: {known})", file=sys.stderr)
        return 2
    return found.load()()


if __name__ == "__main__":
    sys.exit(main())
