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

"""Controllers as plug-ins: one module per controller, looked up by name.

A controller module declares

* a frozen dataclass of its parameters (subclass of :class:`ControllerParams`), each field a
  run parameter of the schema (``schema.param``, with its range, unit and ``search`` settings):
  the fields, in order, are the optimiser's search space and the vector ``x`` it passes;
* a step function compiled with ``kernel.controller`` (signature
  ``kernel.CONTROLLER_SIGNATURE``: ``(params, state, reference, contraction, t_ns, limits)
  -> current``) and its state size;
* one :func:`register` call.

That is all: the kernel's run loop, the controller node, the CLI (``--controller NAME``), the
optimiser, the journal and the study take any registered controller by name. A controller that
needs the plant model (``inverse-pid``) gets the wire and surface through ``pack`` into its
parameter array - it never imports the plant.

The registry is filled by importing the modules listed in ``BUILT_IN``, then every module that
an installed package names in the entry-point group ``sma_nodes.controllers`` (as ros2_control
finds controllers by plugin name: ``[options.entry_points] sma_nodes.controllers = my_pid =
my_package.my_pid`` in the other package's setup.cfg); a module can also be named at run time
(``sma-rig --plugin MODULE``, the node's ``plugins`` parameter). A plug-in that fails to import,
exits while imported or registers a name that another module registered is refused with one
line naming it.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from importlib.metadata import entry_points
from typing import ClassVar

import numpy as np

from sma_nodes import lifetime
from sma_nodes.core.params import FodSurface, Wire, _Validated
from sma_nodes.core.schema import Spec, specs
from sma_nodes.core.space import Dimension, SearchSpace
from sma_nodes.errors import ParameterError, SmaError

BUILT_IN = ("pid", "sliding_mode", "inverse_pid", "pid_2dof")
ENTRY_POINTS = "sma_nodes.controllers"  # other packages' controller modules


@dataclass(frozen=True)
class ControllerParams(_Validated):
    """Base of every controller's parameter dataclass; ``controller`` names its plug-in."""

    controller: ClassVar[str] = ""

    @classmethod
    def specs(cls) -> tuple[Spec, ...]:
        return specs(cls)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def space(cls) -> SearchSpace:
        """The optimiser's search space: one Dimension per parameter, bounds = its range."""
        dimensions = []
        for item, spec in zip(fields(cls), specs(cls)):
            search = item.metadata.get("search") or {}
            dimensions.append(Dimension(spec.name, float(spec.low), float(spec.high), **search))
        return SearchSpace(tuple(dimensions))

    def vector(self) -> np.ndarray:
        """The parameters as the optimiser's vector ``x`` (field order)."""
        return np.array([float(getattr(self, name)) for name in self.names()])

    @classmethod
    def from_vector(cls, x) -> ControllerParams:
        values = np.asarray(x, dtype=float).ravel()
        names = cls.names()
        if values.shape != (len(names),):
            raise ParameterError(f"{cls.controller} parameters", list(values),
                                 f"needs {len(names)} values ({', '.join(names)})")
        return cls(**{n: float(v) for n, v in zip(names, values)})

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.names()}

    def with_values(self, **values) -> ControllerParams:
        unknown = set(values) - set(self.names())
        if unknown:
            raise ParameterError(f"{self.controller} parameter", sorted(unknown)[0],
                                 f"unknown (known: {', '.join(self.names())})")
        return replace(self, **values)


def _default_pack(params: ControllerParams, wire: Wire, surface: FodSurface) -> np.ndarray:
    return np.ascontiguousarray(params.vector())


def _zero_init(packed: np.ndarray, state: np.ndarray) -> None:
    state[:] = 0.0


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller.

    ``pack(params, wire, surface)`` builds the step's parameter array (default: the parameter
    values in field order); ``init(packed, state)`` resets the state (default: zeros).
    """

    name: str
    params: type[ControllerParams]
    step: Callable
    state_size: int
    description: str
    pack: Callable[[ControllerParams, Wire, FodSurface], np.ndarray] = _default_pack
    init: Callable[[np.ndarray, np.ndarray], None] = _zero_init
    module: str = ""
    uses_model: bool = False  # pack() reads the wire and surface: the node declares them

    def space(self) -> SearchSpace:
        return self.params.space()

    def describe(self) -> dict:
        """JSON of ``sma-rig controllers --json``."""
        space = {d.name: d for d in self.space().dimensions}
        return {"name": self.name, "description": self.description,
                "state_size": self.state_size, "module": self.module,
                "uses_model": self.uses_model,
                "parameters": [{"name": s.name, "type": s.kind.__name__, "default": s.default,
                                "low": s.low, "high": s.high, "unit": s.unit,
                                "description": s.description,
                                "scale": space[s.name].scale,
                                "start_high": space[s.name].starts_high}
                               for s in self.params.specs()]}


REGISTRY: dict[str, ControllerSpec] = {}
_LOAD_LOCK = threading.RLock()  # re-entered by the loading thread (load_plugin calls back)
_started = False  # the loading thread has begun (its own calls back return at once)
_done = False  # the built-in and entry-point controllers are registered


def register(spec: ControllerSpec) -> ControllerSpec:
    """Add a controller to the registry (its module calls this once, at import). A name that
    another module registered is refused: a plug-in never replaces a controller silently."""
    if spec.params.controller != spec.name:
        raise ParameterError(f"{spec.params.__name__}.controller", spec.params.controller,
                             f"must name its controller {spec.name!r}")
    known = REGISTRY.get(spec.name)
    if known is not None and _origin(known) != _origin(spec):
        raise ParameterError("controller", spec.name, f"is registered by {_origin(known)} "
                             f"already: {_origin(spec)} must choose another name")
    REGISTRY[spec.name] = spec
    return spec


def _origin(spec: ControllerSpec) -> str:
    """The module that registered ``spec``: the one it names, else its parameters' module."""
    return spec.module or spec.params.__module__


def _load_built_in() -> None:
    """Register the built-in controllers and those of other packages' entry points, once;
    a thread that asks while another loads waits for it (never sees a half-filled registry)."""
    global _started, _done
    if _done:
        return
    with _LOAD_LOCK:
        if _done or _started:
            return
        _started = True
        try:
            for module in BUILT_IN:
                importlib.import_module(f"{__name__}.{module}")
            for point in entry_points(group=ENTRY_POINTS):
                load_plugin(point.module, f"entry point {point.name} = ")
        finally:
            _done = True


def load_plugin(module: str, named: str = "") -> None:
    """Import a module that registers controllers (``--plugin``, an entry point): whatever
    goes wrong while it is imported becomes one ParameterError naming it."""
    _load_built_in()
    what = f"{named}{module}"
    try:
        importlib.import_module(module)
    except SmaError:
        raise
    except ImportError as error:
        raise ParameterError("plugin", what, f"cannot be imported ({error})") from None
    except KeyboardInterrupt:
        if lifetime.signalled() is not None:  # a real Ctrl-C / SIGTERM while it imported
            raise
        raise ParameterError("plugin", what, "raised KeyboardInterrupt while it was "
                             "imported") from None
    except SystemExit as error:
        raise ParameterError("plugin", what, f"exited (status {error.code}) while it was "
                             "imported") from None
    except Exception as error:
        raise ParameterError("plugin", what, "failed while it was imported "
                             f"({type(error).__name__}: {error})") from None


def names() -> tuple[str, ...]:
    _load_built_in()
    return tuple(REGISTRY)


def get(name: str) -> ControllerSpec:
    """The controller registered as ``name``, or ParameterError listing the known ones."""
    _load_built_in()
    if name not in REGISTRY:
        raise ParameterError("controller", name, f"must be one of {list(REGISTRY)}")
    return REGISTRY[name]


def spec_of(params: ControllerParams) -> ControllerSpec:
    return get(params.controller)


def default_params(name: str) -> ControllerParams:
    return get(name).params()
