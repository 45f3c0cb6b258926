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

"""The thesis's Tables 6.1-6.3: (frequency or "step", Kp, Ki, Kd, normalized error as printed).
The error is kept as its printed text: "0.0000" and "0.0002" say how precise they are.
Data to compare with (the optimiser's bar, the study's report), never used by the model."""

TABLE_6_1_J1 = [
    ("step", 4.5228, 0.094519, 0.0013198, "0.0384"),
    (0.02, 11.1, 4.7152, 0.0, "0.07496"),
    (0.05, 6.8696, 4.1866, 5.0807, "0.1896"),
    (0.0625, 3.8741, 5.7286, 0.00028438, "0.2035"),
    (0.08, 0.116, 0.2216, 0.0, "0.2248"),
    (0.125, 18.684, 7.8235, 0.0, "0.5262"),
    (0.25, 1.1477, 0.4265, 1.3460, "0.7228"),
]
TABLE_6_2_J2 = [
    (0.02, 5.9967, 3.1898, 0.00051125, "0.0000"),
    (0.05, 7.9383, 4.4434, 2.0528, "0.0002"),
    (0.0625, 5.9807, 4.175, 5.0342, "0.0010"),
    (0.08, 10.6033, 9.2409, 10.5912, "0.0035252"),
    (0.125, 13.8728, 5.8458, 0.0, "0.0442"),
    (0.25, 1.1475, 0.0, 1.928, "0.2443"),
]
TABLE_6_3_J3 = [
    (0.08, 10.7056, 9.0962, 10.4593, "0.00002321"),
    (0.125, 5.3877, 4.577, 5.1752, "0.0022"),
    (0.25, 0.9731, 0.0933, 2.0231, "0.3514"),
    (0.333, 1.0686, 0.0905, 1.9207, "0.4792"),
    (0.5, 6.2908, 0.0, 0.0, "0.5471"),
    (1.0, 9.4945, 10.5247, 10.2634, "0.8004"),
]
TABLES = {"j1": TABLE_6_1_J1, "j2": TABLE_6_2_J2, "j3": TABLE_6_3_J3}


def thesis_row(cost: str, frequency: float | str) -> tuple | None:
    """(Kp, Ki, Kd, printed e_n as a float) of the row for ``frequency`` ("step" for the
    step), if any (none for a cost the thesis did not use)."""
    for row in TABLES.get(cost, ()):
        if row[0] == frequency:
            return (*row[1:4], float(row[4]))
    return None


def at_most_printed(value: float, printed: str) -> bool:
    """``value`` <= the printed number, at the precision it was printed with (so 1e-8 counts
    as "0.0000" and 0.00023 as "0.0002")."""
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return round(value, decimals) <= float(printed)
