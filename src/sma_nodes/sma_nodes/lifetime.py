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

"""Process lifetime, stdlib only (set up first by every executable of the package).

* Start-up: ``on_start()``, called by ``sma_nodes.__main__`` (every executable of the package)
  before the executable's imports: until the executable installs its own handlers, SIGINT and
  SIGTERM end the process at once and quietly (no KeyboardInterrupt traceback out of numpy's or
  rclpy's imports). A library import of the package leaves the host program's handlers alone.
* Commands: ``signals_as_exceptions()`` turns SIGINT and SIGTERM alike into ``Interrupted``
  (a KeyboardInterrupt), raised in the main thread, so ``with``/``finally`` blocks finish the
  bag and stop the nodes; exit status 128 + signal number (130, 143). Code that spins an
  rclpy executor wraps the spin in ``deferred()``: a signal during rclpy callbacks is raised
  after the spin returns, never inside a callback (where the executor would log it FATAL).
* Children: a process started by ``lifeline_child()``'s caller inherits the read end of a pipe
  whose write end only the parent holds. However the parent ends (``kill -9`` included), the
  kernel closes that end; a thread in the child sees end-of-file and sends the child SIGTERM,
  then, if it is still there after a grace period, ends it. A parent that died before the child
  started watching is seen the same way (the pipe is already at EOF), so there is no window.
  (Linux's parent-death signal is not used: it follows the *thread* that forked, so a Rig made
  in a worker thread would lose its nodes when that thread ends.)
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)
LIFELINE_ENV = "SMA_NODES_LIFELINE"  # the fd number of the inherited read end
LIFELINE_GRACE_S = 10.0  # after the parent is gone: SIGTERM, then this long to exit cleanly


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM, raised in the main thread (exit status 128 + signal number)."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(signal.Signals(self.signum).name)

    @property
    def status(self) -> int:
        return 128 + self.signum


def exit_status(error: BaseException) -> int:
    """130 for a plain KeyboardInterrupt, 128 + signal for ``Interrupted``."""
    return getattr(error, "status", 128 + signal.SIGINT)


def _quiet_exit(status_of_signal: Callable[[int], int]) -> Callable:
    def handler(signum: int, _frame: object) -> None:
        # not SystemExit: raised inside an extension's import (numpy's) it comes out as an
        # ImportError with a traceback. Nothing is open for writing yet: just go.
        os._exit(status_of_signal(signum))

    return handler


def on_start() -> None:
    """Called by every executable before its imports: quiet start-up signals and the lifeline."""
    if threading.current_thread() is not threading.main_thread():
        return
    for signum in SIGNALS:  # 130 / 143, nodes and commands alike
        signal.signal(signum, _quiet_exit(lambda signum: 128 + signum))
    follow_parent()


# ---------------------------------------------------------------- commands

class _State:
    received: int | None = None
    deferring = 0
    raised = False


def _handler(signum: int, _frame: object) -> None:
    if _State.received is not None:
        return  # the first signal's clean-up is running: a second one does not cut it short
    _State.received = signum
    if not _State.deferring:
        _State.raised = True
        raise Interrupted(signum)


def signalled() -> int | None:
    """The signal received within ``signals_as_exceptions()``, if any."""
    return _State.received


def check() -> None:
    """Raise ``Interrupted`` if a signal arrived during ``deferred()`` and was not raised yet."""
    if _State.received is not None and not _State.raised and not _State.deferring:
        _State.raised = True
        raise Interrupted(_State.received)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A signal inside the block is raised when the block ends (around rclpy spins)."""
    _State.deferring += 1
    try:
        yield
    finally:
        _State.deferring -= 1
    check()


@contextlib.contextmanager
def signals_as_exceptions() -> Iterator[None]:
    """SIGINT and SIGTERM raise ``Interrupted`` in the main thread within the block; the
    previous handlers come back afterwards. Outside the main thread: a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.getsignal(signum) for signum in SIGNALS}
    _State.received, _State.raised, _State.deferring = None, False, 0
    for signum in SIGNALS:
        signal.signal(signum, _handler)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


# ---------------------------------------------------------------- children

class Lifeline:
    """The parent's side: ``child_options()`` for ``subprocess.Popen``; ``close()`` (or the
    parent's death, however it happens) tells every child holding it to stop."""

    def __init__(self) -> None:
        self.read_fd, self.write_fd = os.pipe()  # both non-inheritable (PEP 446)

    def child_options(self, env: dict | None = None) -> dict:
        env = dict(os.environ if env is None else env)
        env[LIFELINE_ENV] = str(self.read_fd)
        return {"pass_fds": (self.read_fd,), "env": env}

    def close(self) -> None:
        for name in ("read_fd", "write_fd"):
            fd = getattr(self, name)
            if fd is not None:
                os.close(fd)
                setattr(self, name, None)


def follow_parent() -> None:
    """The child's side: if started with a lifeline, stop when the parent is gone."""
    value = os.environ.pop(LIFELINE_ENV, None)  # not handed on to our own children
    if value is None:
        return
    try:
        fd = int(value)
        os.set_inheritable(fd, False)
    except (ValueError, OSError):
        return
    threading.Thread(target=_watch, args=(fd,), name="sma-lifeline", daemon=True).start()


def _watch(fd: int) -> None:
    with contextlib.suppress(OSError):
        while os.read(fd, 64):  # nobody writes: this returns b"" when the parent is gone
            pass
    os.kill(os.getpid(), signal.SIGTERM)
    threading.Event().wait(LIFELINE_GRACE_S)
    os._exit(128 + signal.SIGTERM)  # the clean shutdown did not finish in time
