"""Watching processes from tests without psutil: /proc scans, resource figures, commands started
in the background, and waits on conditions with deadlines (never fixed sleeps)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
import uuid
from pathlib import Path

from commands import SMA_RIG

PAGE = os.sysconf("SC_PAGE_SIZE")


def wait_for(condition, timeout: float, what: str, poll: float = 0.02):
    """Poll ``condition`` until it returns something truthy (returned); AssertionError naming
    ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)  # a poll interval, not a wait for something to happen


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(
            errors="replace")
    except OSError:
        return ""


def alive(pid: int) -> bool:
    """Running (a zombie waiting for its parent to reap it counts as gone)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in status


def processes_with(fragment: str) -> dict[int, str]:
    """pid -> command line of every live process whose command line contains ``fragment``."""
    found = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            text = cmdline(int(entry))
            if fragment in text and alive(int(entry)):
                found[int(entry)] = text
    return found


def environ(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/environ").read_bytes()
    except OSError:
        return b""


def rig_nodes(marker: str) -> dict[int, str]:
    """The node processes started under a command marked ``marker`` (an environment variable
    every process it starts inherits: a namespace or a pid could be another's, pids are
    reused and a shared machine has orphans of other people's runners)."""
    tag = f"{MARK}={marker}".encode()
    return {pid: text for pid, text in processes_with("-m sma_nodes ").items()
            if "--ros-args" in text and tag in environ(pid).split(b"\0")}


def stats(pid: int) -> dict[str, int]:
    """Resident memory (bytes), open file descriptors and threads of a process."""
    rss = int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * PAGE
    fds = len(os.listdir(f"/proc/{pid}/fd"))
    threads = next(int(line.split()[1]) for line in
                   Path(f"/proc/{pid}/status").read_text().splitlines()
                   if line.startswith("Threads:"))
    return {"rss": rss, "fds": fds, "threads": threads}


MARK = "SMA_TEST_COMMAND"


class Command:
    """``sma-rig ARGS`` started in the background with its own temp dir (so the folders it
    leaves there can be checked); output to files."""

    def __init__(self, tmp: Path, *args: str, python: list[str] | None = None) -> None:
        self.tmp = tmp / "tmp"
        self.tmp.mkdir(exist_ok=True)
        self.out, self.err = tmp / "stdout.txt", tmp / "stderr.txt"
        command = python or SMA_RIG.split()
        self.marker = uuid.uuid4().hex
        with open(self.out, "wb") as out, open(self.err, "wb") as err:
            self.process = subprocess.Popen(
                [*command, *args], stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                env={**os.environ, "TMPDIR": str(self.tmp), MARK: self.marker}, cwd=tmp)
        self.pid = self.process.pid

    def nodes(self) -> dict[int, str]:
        """pid -> command line of the node processes this command started, still running."""
        return rig_nodes(self.marker)

    def node_pid(self, name: str) -> int | None:
        for pid, text in self.nodes().items():
            if f"-m sma_nodes {name} " in text:
                return pid
        return None

    def reap(self) -> None:
        """Test clean-up: SIGKILL the command and whatever a failed test left of its nodes."""
        self.kill()
        for pid in self.nodes():
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)

    def signal(self, sig: int) -> None:
        self.process.send_signal(sig)

    def wait(self, timeout: float) -> int:
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"the command did not end within {timeout} s: "
                                 f"{self.stderr()[-2000:]}") from None

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()

    def stderr(self) -> str:
        return self.err.read_text(errors="replace")

    def stdout(self) -> str:
        return self.out.read_text(errors="replace")

    def error_lines(self) -> list[str]:
        """stderr without the DDS transport's shared-memory notices (not ours)."""
        return [line for line in self.stderr().splitlines()
                if line.strip() and "RTPS_TRANSPORT_SHM" not in line]

    def leftover_temp(self) -> list[str]:
        return sorted(p.name for p in self.tmp.iterdir())


