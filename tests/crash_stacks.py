"""pytest plugin: a fatal signal in the test process prints every thread's Python stack.

pytest enables faulthandler on the terminal's stderr, but rclpy's ``EventsExecutor()`` calls
``faulthandler.enable()`` again (rclpy/experimental/events_executor.py, for its own crashes),
which re-points it at ``sys.stderr``: inside a test that is pytest's capture file, which is lost
with the crashed process. After the first in-process rig of a suite, a segfault printed nothing
but the shell's ``Segmentation fault``. Every later ``faulthandler.enable()`` is sent to the
stderr pytest started with instead, all threads included.

It also exports ``PYTHONFAULTHANDLER=1`` (when this plugin is loaded, before any test), so every
process a test starts (node processes, ``sma-rig``, helpers) prints its stacks too: into its log
or its captured output."""

from __future__ import annotations

import faulthandler
import os

os.environ["PYTHONFAULTHANDLER"] = "1"

_enable = faulthandler.enable
_stderr: int | None = None


def _enable_on_stderr(file=None, all_threads=True):  # a caller's file is ignored
    _enable(file=_stderr, all_threads=True)


def pytest_configure(config):
    """Runs with pytest's capture suspended: fd 2 is the stderr pytest was started with."""
    global _stderr
    _stderr = os.dup(2)
    faulthandler.enable = _enable_on_stderr
    _enable_on_stderr()


def pytest_unconfigure(config):
    faulthandler.enable = _enable
