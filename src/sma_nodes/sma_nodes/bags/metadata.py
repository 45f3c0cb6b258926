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

"""The rosbag2 bag format in one place: MCAP record opcodes and the fixed-size message
record the bulk reader decodes, the metadata records, and ``metadata.yaml`` (rosbag2's
BagMetadata, version 9)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from sma_nodes.errors import BagError

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_METADATA = 0x0C
RUN_METADATA = "sma_nodes.run"
RECOVERED_METADATA = "sma_nodes.recovered"  # written by recover_bag: the run may end early
CHUNK_BYTES = 64 * 1024  # a killed recorder loses at most one chunk: ~1,500 messages

# A Message record whose payload is 12 bytes (CDR header + float64, or + Time): 43 bytes.
MESSAGE12 = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                      ("log_time", "<u8"), ("publish_time", "<u8"), ("cdr", "V4"),
                      ("value", "V8")])
MESSAGE12_BODY = MESSAGE12.itemsize - 9


def bag_paths(path: str | Path) -> tuple[Path, Path]:
    """(bag folder, first .mcap file) for a bag folder or a path to one of its files."""
    path = Path(path)
    if path.suffix in (".mcap", ".db3"):
        return path.parent, path
    return path, path / f"{path.name}_0.mcap"


def bag_metadata(files: list[tuple[str, int, int, int]],
                 topic_rows: list[tuple[str, str, list, str, int]],
                 storage: str = "mcap") -> dict:
    """rosbag2's bag information, version 9, as Jazzy writes it: ``files`` as (name, start ns,
    duration ns, messages), ``topic_rows`` as (name, type, QoS list, RIHS01 hash, messages)."""
    start = min((f[1] for f in files if f[3]), default=0)
    end = max((f[1] + f[2] for f in files if f[3]), default=0)
    return {
        "version": 9,
        "storage_identifier": storage,
        "duration": {"nanoseconds": int(end - start)},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": int(sum(f[3] for f in files)),
        "topics_with_message_count": [
            {"topic_metadata": {"name": name, "type": kind, "serialization_format": "cdr",
                                "offered_qos_profiles": qos, "type_description_hash": digest},
             "message_count": int(count)}
            for name, kind, qos, digest, count in topic_rows],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f[0] for f in files],
        "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": int(t0)},
                   "duration": {"nanoseconds": int(duration)}, "message_count": int(count)}
                  for name, t0, duration, count in files],
        "custom_data": None,
        "ros_distro": "jazzy",
    }


SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's: 20x faster


class _PlainDumper(yaml.SafeDumper):
    """YAML without anchors and aliases (every topic spells its QoS out, as rosbag2 does)."""

    def ignore_aliases(self, data) -> bool:
        return True


def _yaml(data: dict) -> str:
    return yaml.dump(data, Dumper=_PlainDumper, sort_keys=False)


def rosbag2_record(info: dict) -> dict[str, str]:
    """The MCAP metadata record ``rosbag2`` of Jazzy's MCAP storage plugin."""
    return {"serialized_metadata": _yaml(info), "ROS_DISTRO": "jazzy"}


def write_metadata_yaml(folder: Path, info: dict) -> None:
    """``metadata.yaml`` (created, never overwritten)."""
    text = _yaml({"rosbag2_bagfile_information": info})
    try:
        with open(folder / "metadata.yaml", "x", encoding="utf-8") as handle:
            handle.write(text)
    except FileExistsError:
        raise BagError(f"{folder / 'metadata.yaml'}: exists; not overwritten") from None
