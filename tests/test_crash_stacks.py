"""A crash speaks: a segfault of the test process after an in-process events executor (rclpy's
``EventsExecutor()`` re-points faulthandler at the test's capture file) prints the Python stack
of the crashing test, and the processes the tests start inherit ``PYTHONFAULTHANDLER=1``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

from conftest import TESTS

CRASHING = '''
import ctypes
import rclpy

def test_an_events_executor_comes_and_goes():
    from rclpy.experimental import EventsExecutor
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    EventsExecutor(context=context).shutdown()
    rclpy.try_shutdown(context=context)

def test_then_one_crashes():
    ctypes.string_at(0)  # SIGSEGV
'''


def test_a_segfault_after_an_events_executor_prints_the_crashing_test(tmp_path, domain):
    (tmp_path / "test_crashing.py").write_text(CRASHING)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get(
        "PYTHONPATH", "")])}
    env.pop("PYTHONFAULTHANDLER", None)  # the plugin alone must do it
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "crash_stacks", "-p",
                          "no:cacheprovider", "test_crashing.py"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == -signal.SIGSEGV, (run.returncode, run.stdout, run.stderr)
    assert "Fatal Python error: Segmentation fault" in run.stderr, run.stderr
    assert 'test_crashing.py", line 13 in test_then_one_crashes' in run.stderr, run.stderr


def test_the_processes_a_test_starts_print_their_stacks():
    assert os.environ["PYTHONFAULTHANDLER"] == "1"
    run = subprocess.run([sys.executable, "-c", "import ctypes\nctypes.string_at(0)"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == -signal.SIGSEGV
    assert 'File "<string>", line 2 in <module>' in run.stderr, run.stderr
