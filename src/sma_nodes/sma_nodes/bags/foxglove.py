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

"""The Foxglove layout of the rig's topics: contraction against reference, current,
temperature, and the input-output map (contraction against temperature, thesis Fig. 6.14).

One declaration: ``share/foxglove/sma_rig.json`` (installed to ``share/sma_nodes/foxglove/``
by setup.py) is ``layout("")``, for a rig at the root namespace (``sma-rig simulate --bag``,
the sample bag); for a rig under ``/rig1``, ``sma-rig bag layout --namespace /rig1 --out
rig1.json`` writes the same layout for its topics. Foxglove: Layouts -> Import from file.
"""

from __future__ import annotations

import json

from sma_nodes import topics


def _plot(title: str, series: list[tuple[str, str]], y_label: str,
          x_path: str | None = None) -> dict:
    config = {"title": title,
              "paths": [{"value": f"{path}.data", "enabled": True, "label": label,
                         "timestampMethod": "receiveTime"} for path, label in series],
              "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
              "legendDisplay": "top", "isSynced": True, "xAxisVal": "timestamp",
              "yAxisLabel": y_label, "sidebarDimension": 240}
    if x_path:
        config.update(xAxisVal="custom", xAxisPath={"value": f"{x_path}.data",
                                                    "enabled": True})
    return config


def layout(namespace: str = "") -> str:
    """The layout (Foxglove's JSON) for the rig's topics under ``namespace``."""
    name = {key: topics.resolve(namespace, key) for key in topics.SIGNALS}
    panels = {
        "Plot!tracking": _plot("contraction against reference",
                               [(name[topics.REFERENCE], "reference r (mm)"),
                                (name[topics.CONTRACTION], "contraction y (mm)")], "mm"),
        "Plot!current": _plot("current", [(name[topics.CURRENT], "current i (A)")], "A"),
        "Plot!temperature": _plot("temperature", [(name[topics.TEMPERATURE],
                                                   "temperature T (°C)")], "°C"),
        "Plot!map": _plot("input-output map (Fig. 6.14)",
                          [(name[topics.CONTRACTION], "contraction y (mm) against T (°C)")],
                          "mm", x_path=name[topics.TEMPERATURE]),
    }
    document = {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": {"direction": "row", "splitPercentage": 60,
                   "first": {"direction": "column", "first": "Plot!tracking",
                             "second": {"direction": "row", "first": "Plot!current",
                                        "second": "Plot!temperature"},
                             "splitPercentage": 60},
                   "second": "Plot!map"},
    }
    return json.dumps(document, indent=2, ensure_ascii=False) + "\n"
