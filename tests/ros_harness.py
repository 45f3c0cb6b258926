"""Launch-free test harness: each test gets its own ROS_DOMAIN_ID; nodes start in process (own
rclpy context) or as subprocesses; every wait has a timeout."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

# Under pytest-xdist (scripts/test.sh runs the suite on every core) each worker takes its own
# share of the ids, so tests running side by side never meet in a domain.
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
_OWN = [d for d in range(1, 102) if (d - 1) % _WORKERS == int(_WORKER.removeprefix("gw"))]
_domains = itertools.count((os.getpid() * 7) % len(_OWN))


@pytest.fixture
def domain(monkeypatch):
    """A ROS domain of the test's own (inherited by the node processes it starts), one of
    this worker's share of 1-101: the ids whose DDS ports all lie below Linux's ephemeral
    range (32768-60999). Above 101 a participant's discovery port can already be taken by some
    socket's ephemeral port, and that participant then discovers nobody (seen: 'waiting for
    ... to appear' for 120 s)."""
    domain_id = _OWN[next(_domains) % len(_OWN)]
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    return domain_id


@pytest.fixture
def ros(domain):
    """An initialised rclpy context of the test's own, and an executor on it."""
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor(context=context)
    yield context, executor
    executor.shutdown()
    rclpy.try_shutdown(context=context)


def spin_until(executor, condition, timeout: float = 60.0, what="condition") -> None:
    """Spin until ``condition()``; the default deadline is generous: node processes take
    seconds to start (imports, cached kernels) and many more on a loaded machine."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            said = what() if callable(what) else what  # a callable: the state at the end
            raise AssertionError(f"timed out after {timeout} s waiting for {said}")
        executor.spin_once(timeout_sec=0.05)


class NodeProcess:
    """A node started as its own process: ``python -m sma_nodes <name> --ros-args ...``."""

    def __init__(self, name: str, parameters: dict | None = None, namespace: str = "/",
                 command: list[str] | None = None, log: Path | None = None,
                 params_file: Path | None = None) -> None:
        args = ["--ros-args", "-r", f"__ns:={namespace}"]
        if params_file:
            args += ["--params-file", str(params_file)]
        for key, value in (parameters or {}).items():
            text = ("true" if value else "false") if isinstance(value, bool) else str(value)
            args += ["-p", f"{key}:={text}"]
        self.command = (command or [sys.executable, "-m", "sma_nodes", name]) + args
        self.log = log
        self.output = open(log, "wb") if log else subprocess.DEVNULL  # noqa: SIM115
        self.process = subprocess.Popen(self.command, stdout=self.output,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            return self.process.wait(timeout=timeout)
        finally:
            if self.process.poll() is None:
                self.process.kill()
                self.process.wait()
            if self.log:
                self.output.close()

    def text(self) -> str:
        return self.log.read_text(errors="replace") if self.log else ""


@pytest.fixture
def start_node(domain, tmp_path):
    started: list[NodeProcess] = []

    def start(name: str, parameters: dict | None = None, **kwargs) -> NodeProcess:
        node = NodeProcess(name, parameters, log=tmp_path / f"{name}_{len(started)}.log",
                           **kwargs)
        started.append(node)
        return node

    yield start
    for node in started:
        node.stop(signal.SIGKILL if node.process.poll() is None else signal.SIGINT, 5.0)
