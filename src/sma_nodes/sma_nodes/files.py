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

"""Never destroy data: every file or folder a command writes is new, or replaced only when the
user typed ``--force``; per-run folders get names of their own. Checked before anything starts,
so a refused command has started no node and created nothing. ROS-free, stdlib only."""

from __future__ import annotations

import contextlib
import itertools
import os
from pathlib import Path
from typing import IO

from sma_nodes.errors import SmaError


class TargetExists(SmaError):
    """An output file or folder exists and would be overwritten (exit status 2)."""


def check_new_file(path: str | Path, option: str, force: bool = False) -> Path:
    """``path`` may be written by the option ``option``: it does not exist (or ``force``, and
    it is a file), and its folder exists."""
    path = Path(path)
    if path.is_dir():
        raise TargetExists(f"{option} {path}: is a folder; give a file path")
    if path.exists() and not force:
        raise TargetExists(f"{option} {path}: exists; choose a new path (or add --force to "
                           "replace it)")
    if not path.parent.is_dir():
        raise TargetExists(f"{option} {path}: the folder {path.parent} does not exist")
    return path


def open_new_file(path: str | Path, option: str, force: bool = False) -> IO[str]:
    """Open a checked target for writing text; without ``force`` exclusively (a file that
    appeared since the check is refused, never truncated)."""
    path = check_new_file(path, option, force)
    try:
        return open(path, "w" if force else "x", encoding="utf-8")
    except FileExistsError:
        raise TargetExists(f"{option} {path}: exists; choose a new path (or add --force to "
                           "replace it)") from None


def check_new_folder(path: str | Path, option: str) -> Path:
    """A folder to write into (a bag, a report) must not exist or be empty; never replaced."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise TargetExists(f"{option} {path}: exists and is not a folder; choose a new path")
    if path.is_dir() and any(path.iterdir()):
        raise TargetExists(f"{option} {path}: exists and is not empty; choose a new path")
    return path


def new_folder(parent: str | Path, stem: str) -> Path:
    """Create and return ``parent/stem``, or ``parent/stem_2``, ``_3``, ... : the first name
    nobody has taken (mkdir is atomic, so two runs started in the same second never share)."""
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    for n in itertools.count(1):
        path = parent / (stem if n == 1 else f"{stem}_{n}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise AssertionError("unreachable")


def remove_if_empty(path: str | Path) -> None:
    """Remove a folder this run created if nothing was written into it."""
    with contextlib.suppress(OSError):  # not empty (or gone): left as it is
        os.rmdir(path)
