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

"""Writing a run as a rosbag2 bag folder (profile ``ros2``, ``ros2msg`` schemas, ``cdr``
messages, the offered QoS in each channel's metadata, the run's configuration as an MCAP
metadata record); every chunk written through to disk. The MCAP is the ``mcap`` library's to
the byte, written by ``bags.mcap_writer.LeanWriter`` (why: there)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from sma_nodes import __version__, topics
from sma_nodes.bags.mcap_writer import LeanWriter
from sma_nodes.bags.metadata import (
    CHUNK_BYTES,
    RUN_METADATA,
    bag_metadata,
    bag_paths,
    rosbag2_record,
    write_metadata_yaml,
)
from sma_nodes.core import RunConfig
from sma_nodes.errors import BagError
from sma_nodes.topics import CDR_LE


def encode_float64(values: np.ndarray) -> list[bytes]:
    """CDR payloads of std_msgs/Float64 for each value."""
    buffer = np.empty(len(values), dtype=[("cdr", "V4"), ("value", "<f8")])
    buffer["cdr"] = np.frombuffer(CDR_LE, dtype="V4")[0]
    buffer["value"] = values
    raw = buffer.tobytes()
    return [raw[k:k + 12] for k in range(0, len(raw), 12)]


def encode_clock(t_ns: np.ndarray) -> list[bytes]:
    """CDR payloads of rosgraph_msgs/Clock for each time."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    buffer = np.empty(len(t_ns), dtype=[("cdr", "V4"), ("sec", "<i4"), ("nanosec", "<u4")])
    buffer["cdr"] = np.frombuffer(CDR_LE, dtype="V4")[0]
    buffer["sec"] = t_ns // 1_000_000_000
    buffer["nanosec"] = t_ns % 1_000_000_000
    raw = buffer.tobytes()
    return [raw[k:k + 12] for k in range(0, len(raw), 12)]


class WriteThrough:
    """A file that hands every write to the OS at once (no user-space buffer): a recorder
    killed with SIGKILL then loses only the chunk it was filling, never a written one. Not a
    ``RawIOBase``, so that no writer wraps it in a buffer again. Created with
    O_EXCL: an existing file is never overwritten."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self.position = 0

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        while view:
            written = os.write(self.fd, view)
            view = view[written:]
            self.position += written
        return len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def create_folder(folder: Path) -> None:
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise BagError(f"{folder}: exists and is not empty; choose a new bag path")
    folder.mkdir(parents=True, exist_ok=True)


class BagWriter:
    """Writes one run as a rosbag2 bag (what Jazzy's rosbag2 writes with the MCAP storage, plus
    the run record ``sma_nodes.run``); messages must come in time order."""

    def __init__(self, path: str | Path, config: RunConfig | dict | None = None,
                 namespace: str = "", clock_topic: str = topics.CLOCK,
                 extra: dict | None = None, chunk_size: int = CHUNK_BYTES,
                 qos: dict = topics.DATA_QOS) -> None:

        self.folder, self.file_path = bag_paths(path)
        create_folder(self.folder)
        self._file = WriteThrough(self.file_path)
        self._writer = LeanWriter(self._file, chunk_size=chunk_size)
        self._writer.start(profile="ros2", library=f"sma_nodes {__version__}")
        schema_ids = {name: self._writer.register_schema(name=name, encoding="ros2msg",
                                                         data=text.encode())
                      for name, text in topics.MSG_DEFINITIONS.items()}
        self.qos = topics.qos_profiles(qos)
        qos_text = topics.qos_yaml(qos)
        self.topic_names = {key: (clock_topic if key == topics.CLOCK
                                  else topics.resolve(namespace, key))
                            for key in topics.RECORDED}
        self._channels = {key: self._writer.register_channel(
            topic=self.topic_names[key], message_encoding="cdr",
            schema_id=schema_ids[kind],
            metadata={"offered_qos_profiles": qos_text,
                      "topic_type_hash": topics.TYPE_HASHES[kind]})
            for key, kind in topics.RECORDED.items()}
        self.counts = dict.fromkeys(topics.RECORDED, 0)
        self.first_ns: int | None = None
        self.last_ns = 0
        self.has_record = False
        self.closed = False
        if config is not None or extra:
            self.add_run_record(config, extra)
        self._file.flush()  # a writer killed before its first chunk leaves a readable file

    def add_run_record(self, config: RunConfig | dict | None, extra: dict | None = None) -> None:
        """The run record (MCAP metadata ``sma_nodes.run``): the package version and the run's
        configuration as JSON (``RunConfig.describe()``). May come at any time before close."""
        info = {"package_version": __version__, **(extra or {})}
        if config is not None:
            info["config"] = json.dumps(config if isinstance(config, dict)
                                        else config.describe())
        self._writer.add_metadata(RUN_METADATA, {k: str(v) for k, v in info.items()})
        self.has_record = self.has_record or "config" in info
        self._file.flush()  # a writer killed before its first chunk leaves a readable file

    def write(self, key: str, t_ns: int, payload: bytes) -> None:
        """One serialized message on rig topic ``key`` with log time ``t_ns``."""
        self._writer.add_message(channel_id=self._channels[key], log_time=int(t_ns),
                                 data=payload, publish_time=int(t_ns),
                                 sequence=self.counts[key])
        self.counts[key] += 1
        if self.first_ns is None:
            self.first_ns = int(t_ns)
        self.last_ns = int(t_ns)

    def add_metadata(self, name: str, info: dict) -> None:
        """One more MCAP metadata record (e.g. what the rig measured during the run)."""
        self._writer.add_metadata(name, {k: str(v) for k, v in info.items()})

    def write_chunk(self, part) -> None:
        """Samples of a run (a ``Trajectory``): per step clock, contraction, temperature,
        reference, current and the wire's true contraction, temperature and current, all at
        the step's sim time."""
        payloads = {topics.CLOCK: encode_clock(part.t_ns),
                    topics.CONTRACTION: encode_float64(part.contraction),
                    topics.TEMPERATURE: encode_float64(part.temperature),
                    topics.REFERENCE: encode_float64(part.reference),
                    topics.CURRENT: encode_float64(part.current),
                    topics.WIRE_CONTRACTION: encode_float64(part.wire("contraction")),
                    topics.WIRE_TEMPERATURE: encode_float64(part.wire("temperature")),
                    topics.WIRE_CURRENT: encode_float64(part.wire("current"))}
        order = list(payloads)
        for k, t in enumerate(part.t_ns.tolist()):
            for key in order:
                self.write(key, t, payloads[key][k])

    def close(self) -> None:
        """Finish the bag: the ``rosbag2`` metadata record, summary and indexes, footer, and
        ``metadata.yaml`` (never over an existing one)."""
        if self.closed:
            return
        self.closed = True
        start = self.first_ns or 0
        info = bag_metadata(
            [(self.file_path.name, start, self.last_ns - start, sum(self.counts.values()))],
            [(self.topic_names[key], kind, self.qos, topics.TYPE_HASHES[kind],
              self.counts[key]) for key, kind in topics.RECORDED.items()])
        self._writer.add_metadata("rosbag2", rosbag2_record(info))
        self._writer.finish()
        self._file.close()
        write_metadata_yaml(self.folder, info)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
