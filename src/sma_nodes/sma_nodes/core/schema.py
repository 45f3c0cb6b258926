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

"""The run schema: every parameter of a run declared once, with its type, default, range, unit
and one-line description.

A parameter is a field of one of the core's frozen dataclasses (``Wire``, ``FodSurface``,
``CurrentLimits``, ``Scheme``, the references, each controller's parameters), declared with
:func:`param`. Everything else is derived from those declarations:

* validation, with one message format ``name = value: must be ...`` (``check``), which the
  dataclasses run on construction - so every entry point (CLI, nodes, optimiser, study, files)
  refuses the same values with the same words;
* the argparse options of the CLI and ``--set NAME=VALUE`` (``cli.py``);
* the ROS parameters and their ``ParameterDescriptor`` ranges (``nodes/config.py``);
* the ``sma-rig params`` YAML, ``RunConfig.describe()`` and its inverse ``RunConfig.from_dict``.

A parameter's *name* is its ROS parameter name, which is also its ``--set`` name: the group
prefix (``wire.``, ``surface.``) and the field name, e.g. ``wire.convection``, ``kp``,
``frequency``, ``current_max``.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

from sma_nodes.errors import ParameterError


@dataclass(frozen=True)
class Spec:
    """The declaration of one run parameter."""

    name: str
    kind: type  # float, int or str
    default: Any
    low: float | None = None
    high: float | None = None
    low_open: bool = False  # low < value (else low <= value)
    unit: str = ""
    description: str = ""
    choices: tuple[str, ...] | None = None
    read_only: bool = False  # fixed for a run: a live node refuses to change it

    @property
    def option(self) -> str:
        """The command-line option (``--wire-convection``, ``--current-max``)."""
        return "--" + self.name.replace(".", "-").replace("_", "-")

    @property
    def dest(self) -> str:
        return self.name.replace(".", "__")

    def range_text(self) -> str:
        if self.choices:
            return f"one of {', '.join(self.choices)}"
        if self.low is None and self.high is None:
            return ""
        left = "(" if self.low_open else "["
        low = "-inf" if self.low is None else f"{self.low:g}"
        high = "inf" if self.high is None else f"{self.high:g}"
        return f"{left}{low}, {high}]"

    def help(self) -> str:
        parts = [self.description]
        if self.unit:
            parts.append(self.unit)
        text = ", ".join(p for p in parts if p)
        extra = self.range_text()
        default = self.default
        return f"{text} ({extra}; default {default})" if extra else f"{text} (default {default})"

    def check(self, value: Any, name: str | None = None) -> Any:
        """``value`` converted to the parameter's type, or ParameterError
        ``name = value: must be ...``."""
        name = name or self.name
        if self.kind is str:
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise ParameterError(name, value, f"must be one of {list(self.choices or ())}")
            return value
        if isinstance(value, bool):
            raise ParameterError(name, value, f"must be {_kind_text(self.kind)}")
        if self.kind is int:
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise ParameterError(name, value, "must be a whole number") from None
            if not math.isfinite(number) or number != int(number):
                raise ParameterError(name, value, "must be a whole number")
            number = int(number)
        else:
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise ParameterError(name, value, "must be a real number") from None
            if not math.isfinite(number):
                raise ParameterError(name, value, "must be finite")
        low, high = self.low, self.high
        below = low is not None and (number <= low if self.low_open else number < low)
        if below or (high is not None and number > high):
            raise ParameterError(name, value, f"must be in {self.range_text()}")
        return number

    def parse(self, text: str) -> Any:
        """A value from its command-line text (``--set``), checked."""
        if self.kind is str:
            return self.check(text)
        try:
            number = float(text)
        except ValueError:
            raise ParameterError(self.name, text, f"must be {_kind_text(self.kind)}") from None
        return self.check(number)


def _kind_text(kind: type) -> str:
    return {int: "a whole number", float: "a real number", str: "a string"}[kind]


def param(default: Any = MISSING, *, low: float | None = None, high: float | None = None,
          low_open: bool = False, unit: str = "", doc: str = "",
          choices: tuple[str, ...] | None = None, read_only: bool = False,
          name: str | None = None, search: dict | None = None):
    """A dataclass field that declares a run parameter (see :class:`Spec`); ``name`` overrides
    the field's name as the parameter's name (``CurrentLimits.high`` is ``current_max``);
    ``search`` (controller parameters) holds the optimiser's ``Dimension`` settings
    (``scale``, ``start_high``, ``floor``) - its bounds are the parameter's range."""
    return field(default=default, metadata={"schema": {
        "low": low, "high": high, "low_open": low_open, "unit": unit, "description": doc,
        "choices": choices, "read_only": read_only}, "name": name, "search": search})


def specs(cls: type, prefix: str = "") -> tuple[Spec, ...]:
    """The declared parameters of a dataclass, named ``prefix + field``."""
    result = []
    for item in fields(cls):
        meta = item.metadata.get("schema")
        if meta is None:
            continue
        default = None if item.default is MISSING else item.default
        kind = item.type if isinstance(item.type, type) else {
            "float": float, "int": int, "str": str}[str(item.type)]
        name = item.metadata.get("name") or item.name
        result.append(Spec(prefix + name, kind, default, **meta))
    return tuple(result)


def field_specs(cls: type) -> dict[str, Spec]:
    """Field name -> its Spec (named by the field, for messages ``Owner.field``)."""
    return {item.name: Spec(item.name, s.kind, s.default, s.low, s.high, s.low_open, s.unit,
                            s.description, s.choices, s.read_only)
            for item, s in zip([f for f in fields(cls) if "schema" in f.metadata], specs(cls))}


def check_fields(instance: Any, owner: str | None = None) -> None:
    """Check and convert every declared field of a frozen dataclass instance in place; errors
    are named ``Owner.field``."""
    owner = owner or type(instance).__name__
    for name, spec in field_specs(type(instance)).items():
        value = getattr(instance, name)
        object.__setattr__(instance, name, spec.check(value, f"{owner}.{name}"))


def _keyed(cls: type, prefix: str) -> list[tuple[str, str]]:
    return [(item.name, prefix + (item.metadata.get("name") or item.name))
            for item in fields(cls) if "schema" in item.metadata]


def build(cls: type, values: dict, prefix: str = "") -> Any:
    """An instance of ``cls`` from flat parameter values (missing ones take their defaults)."""
    return cls(**{attr: values[key] for attr, key in _keyed(cls, prefix) if key in values})


def dump(instance: Any, prefix: str = "") -> dict:
    """Flat parameter values of an instance (inverse of ``build``)."""
    return {key: getattr(instance, attr) for attr, key in _keyed(type(instance), prefix)}
