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

"""``sma-rig``: the command line of the rig (simulate, evaluate, rig, params, replay, optimise,
study, controllers, bench, main, identify, excite, bag). It parses (``parser``, ``options``) and
prints (``format``); each command (``commands``) makes one call to the layers below. Bad
arguments give a one-line error and exit status 2, never a traceback."""

from __future__ import annotations

import signal
import sys
from collections.abc import Sequence

from sma_nodes import lifetime
from sma_nodes.cli.parser import EXIT_USAGE, build_parser, one_line
from sma_nodes.core.controllers import load_plugin
from sma_nodes.errors import SmaError


def load_plugins(argv: Sequence[str]) -> None:
    """Import the modules named by ``--plugin MODULE`` before the parser is built, so that the
    controllers they register have their options."""
    for k, item in enumerate(argv):
        if item == "--plugin" and k + 1 < len(argv):
            load_plugin(argv[k + 1])
        elif item.startswith("--plugin="):
            load_plugin(item.partition("=")[2])


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; SIGINT and SIGTERM stop a command cleanly (bag finished, nodes
    stopped) with status 130 / 143 and one line."""
    with lifetime.signals_as_exceptions():
        command = "sma-rig"
        try:
            argv = list(sys.argv[1:] if argv is None else argv)
            load_plugins(argv)
            args = build_parser().parse_args(argv)
            command = f"sma-rig {args.command}"
            from sma_nodes.cli import commands, options  # deferred: see cli.parser

            options.preflight(args)
            return getattr(commands, args.handler)(args)
        except (SmaError, ValueError, OSError) as error:
            print(f"{command}: error: {one_line(str(error))}", file=sys.stderr)
            return EXIT_USAGE
        except MemoryError:
            print(f"{command}: error: out of memory (a run this long does not fit)",
                  file=sys.stderr)
            return EXIT_USAGE
        except BaseException as error:
            # the signal itself, or what it became inside an extension (an ImportError out
            # of an interrupted import, say)
            if not isinstance(error, KeyboardInterrupt) and lifetime.signalled() is None:
                raise
            status = (lifetime.exit_status(error) if isinstance(error, KeyboardInterrupt)
                      else 128 + lifetime.signalled())
            print(f"{command}: stopped by {signal_name(status)}", file=sys.stderr)
            return status


def signal_name(status: int) -> str:
    return signal.Signals(status - 128).name
