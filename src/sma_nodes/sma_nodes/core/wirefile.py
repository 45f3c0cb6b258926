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

"""Wire files: a wire and its FOD surface as YAML, the form that ``sma-rig identify`` writes and
``--wire FILE`` (every command that runs the model) and the plant's ``wire_file`` parameter read.

    wire:      # fields of params.Wire (SI units, °C), any subset; the rest keep their defaults
      convection: 82.1
    surface:   # fields of params.FodSurface, any subset
      x2: 0.051
    fit:       # optional, written by identify: how the values were obtained
      residual_rms: {contraction: 0.012, temperature: 0.11}
      standard_errors: {convection: 0.4, x2: 0.0007}
      bags: [run1]

Group and field names are those of ``sma-rig params`` (``wire.<field>`` there). Unknown
groups or fields, non-numbers and out-of-range values are refused with one line naming the
file, the field and the value.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import yaml

from sma_nodes.core.params import FodSurface, Wire
from sma_nodes.errors import ParameterError, SmaError

GROUPS = {"wire": Wire, "surface": FodSurface}


@dataclass(frozen=True)
class WireFile:
    wire: Wire = field(default_factory=Wire)
    surface: FodSurface = field(default_factory=FodSurface)
    fit: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        document = {"wire": asdict(self.wire), "surface": asdict(self.surface)}
        if self.fit:
            document["fit"] = self.fit
        return document


# identify writes ~1 KiB; PyYAML parses ~0.6 s a MiB on the 2-core machine (a 93 MB file took
# 52 s), so a file above this is refused before it is read
MAX_YAML_BYTES = 1 << 20


def read_yaml(path: Path, what: str) -> object:
    """The YAML document at ``path`` (at most ``MAX_YAML_BYTES``), or one line naming the
    file (``what``: its kind)."""
    try:
        if path.is_dir():
            raise SmaError(f"{path}: is a folder, not a {what}")
        if path.exists() and not path.is_file():
            raise SmaError(f"{path}: not a regular file, not a {what}")
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise SmaError(f"{path}: {size:,} bytes: too big for a {what} (at most "
                           f"{MAX_YAML_BYTES:,}; identify writes about 1 KiB)")
        with open(path, encoding="utf-8") as handle:  # bounded: a file that grew since
            text = handle.read(MAX_YAML_BYTES + 1)
        if len(text) > MAX_YAML_BYTES:
            raise SmaError(f"{path}: too big for a {what} (at most {MAX_YAML_BYTES:,} bytes)")
        return yaml.safe_load(text)
    except OSError as error:
        raise SmaError(f"{path}: cannot read the {what} ({error.strerror})") from None
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        raise SmaError(f"{path}: not a YAML {what} ({type(error).__name__})") from None


def load_wire(path: str | Path) -> WireFile:
    """Read and validate a wire file."""
    path = Path(path)
    document = read_yaml(path, "wire file")
    if not isinstance(document, dict):
        raise SmaError(f"{path}: a wire file is a mapping with 'wire' and/or 'surface' "
                       f"groups, got {type(document).__name__}")
    unknown = set(document) - {*GROUPS, "fit"}
    if unknown:
        raise SmaError(f"{path}: unknown group(s) {sorted(unknown)} (known: wire, surface, fit)")
    built = {}
    for group, cls in GROUPS.items():
        values = document.get(group) or {}
        if not isinstance(values, dict):
            raise SmaError(f"{path}: '{group}' must be a mapping, got {values!r}")
        names = {f.name for f in fields(cls)}
        for name, value in values.items():
            if name not in names:
                raise SmaError(f"{path}: unknown field {group}.{name} (known: "
                               f"{', '.join(sorted(names))})")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not \
                    math.isfinite(value):
                raise SmaError(f"{path}: {group}.{name} = {value!r}: must be a finite number")
        try:
            built[group] = cls(**{k: float(v) for k, v in values.items()})
        except ParameterError as error:
            raise SmaError(f"{path}: {error}") from None
    fit = document.get("fit") or {}
    if not isinstance(fit, dict):
        raise SmaError(f"{path}: 'fit' must be a mapping, got {fit!r}")
    return WireFile(built["wire"], built["surface"], fit)


def save_wire(path: str | Path, wire_file: WireFile, force: bool = False) -> Path:
    """Write a wire file; an existing file is refused unless ``force``."""
    path = Path(path)
    if path.exists() and not force:
        raise SmaError(f"{path} exists: not overwritten (choose another path)")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(wire_file.as_dict(), sort_keys=False), encoding="utf-8")
    return path
