"""Running the package's commands from tests: a failure shows the command's own stderr."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

SMA_RIG = shutil.which("sma-rig") or f"{sys.executable} -m sma_nodes sma-rig"


def run(command: list[str], ok: bool = True, timeout: float = 300,
        env: dict | None = None) -> subprocess.CompletedProcess:
    """Run ``command``; with ``ok`` the test fails (quoting stderr) unless it exits 0."""
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                            env={**os.environ, **(env or {})})
    if ok and result.returncode != 0:
        pytest.fail(f"{' '.join(command)} exited with {result.returncode}:\n"
                    f"{result.stderr[-3000:]}", pytrace=False)
    return result


def sma_rig(*args: str, ok: bool = True, timeout: float = 300) -> subprocess.CompletedProcess:
    """The ``sma-rig`` console script as a user runs it."""
    return run(SMA_RIG.split() + list(args), ok=ok, timeout=timeout)


def python(code: str, *args: str, timeout: float = 300, **env: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter (with extra environment variables)."""
    return run([sys.executable, "-c", code, *args], timeout=timeout, env=env)


def one_line_error(result: subprocess.CompletedProcess, fragment: str) -> None:
    """Exit status 2 and a single stderr line that contains ``fragment``, no traceback."""
    assert result.returncode == 2, result.stdout + result.stderr
    assert fragment in result.stderr and "Traceback" not in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
