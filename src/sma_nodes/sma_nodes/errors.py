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

"""The package's exceptions: one base class, and messages that quote the bad value."""


class SmaError(Exception):
    """Base class of every error this package raises on purpose."""


class ParameterError(SmaError, ValueError):
    """A parameter (model field, gain, CLI option, ROS parameter) has an invalid value."""

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field} = {value!r}: {reason}")


class UsageError(SmaError, ValueError):
    """A command's arguments do not fit together, or name something that is not there (exit
    status 2 on the command line)."""


class BagError(SmaError):
    """A bag is missing, truncated, corrupt, not MCAP, or lacks a topic that is needed."""


class PeerTimeout(SmaError):
    """A peer node did not answer in time (missing, crashed or stuck)."""
