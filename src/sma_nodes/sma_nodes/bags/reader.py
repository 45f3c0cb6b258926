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

"""Reading a bag: our own MCAP files walked record by record (runs of fixed-size Float64 and
Clock messages decoded in bulk with numpy; the complete chunks of a file whose writer was killed
before its summary), and any other rosbag2 bag (SQLite3, split, other writers) through rosbags."""

from __future__ import annotations

import json
import mmap
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from sma_nodes import topics
from sma_nodes.bags.metadata import (
    MAGIC,
    MESSAGE12,
    MESSAGE12_BODY,
    OP_CHANNEL,
    OP_CHUNK,
    OP_FOOTER,
    OP_MESSAGE,
    OP_METADATA,
    OP_SCHEMA,
    RUN_METADATA,
    SAFE_LOADER,
)
from sma_nodes.errors import BagError
from sma_nodes.topics import CDR_LE


@dataclass
class Channel:
    topic: str
    schema: str
    metadata: dict[str, str] = field(default_factory=dict)
    log_time: list[np.ndarray] = field(default_factory=list)
    payload: list[np.ndarray] = field(default_factory=list)  # V8 values of 12-byte messages
    other: list[tuple[int, bytes]] = field(default_factory=list)  # messages of other kinds

    def times(self) -> np.ndarray:
        return np.concatenate(self.log_time) if self.log_time else np.empty(0, np.int64)

    def values(self) -> np.ndarray:
        """The Float64 values (in file order)."""
        if self.other:
            raise BagError(f"topic {self.topic}: {len(self.other)} message(s) are not "
                           "CDR std_msgs/Float64 payloads")
        raw = np.concatenate(self.payload) if self.payload else np.empty(0, "V8")
        return raw.view("<f8")

    def count(self) -> int:
        return sum(len(t) for t in self.log_time) + len(self.other)

    def settle(self) -> None:
        """Decode the messages the bulk path left aside (big-endian CDR, or another rosbag2
        writer's framing) where they are Float64 or Clock, and restore time order."""
        if not self.other or self.schema not in (topics.FLOAT64, topics.CLOCK_TYPE):
            return
        decoded = [(t, _cdr_value(p, self.schema)) for t, p in self.other]
        if any(v is None for _, v in decoded):
            return
        times = self.times().tolist() + [t for t, _ in decoded]
        raw = [np.concatenate(self.payload)] if self.payload else []
        raw.append(np.frombuffer(b"".join(v for _, v in decoded), "V8"))
        order = np.argsort(np.array(times, dtype=np.int64), kind="stable")
        self.log_time = [np.array(times, dtype=np.int64)[order]]
        self.payload = [np.concatenate(raw)[order]]
        self.other = []


def _cdr_value(payload: bytes, schema: str) -> bytes | None:
    """The 8 value bytes (little endian) of a CDR Float64 or Clock payload of either byte
    order (plain or XCDR2 encapsulation; the value sits right after the 4-byte header)."""
    if len(payload) < 12 or payload[0] != 0:
        return None
    order = "<" if payload[1] & 1 else ">"
    if schema == topics.FLOAT64:
        return struct.pack("<d", *struct.unpack_from(order + "d", payload, 4))
    return struct.pack("<iI", *struct.unpack_from(order + "iI", payload, 4))


@dataclass
class Bag:
    """What was read: channels by topic, MCAP metadata records, and how the files ended."""

    path: Path
    channels: dict[str, Channel]
    metadata: dict[str, dict[str, str]]
    chunks: int
    truncated: bool
    unread_bytes: int
    storage: str = "mcap"
    files: list[Path] = field(default_factory=list)

    def find(self, key: str, namespace: str | None = None, topic: str | None = None) -> Channel:
        """The channel of rig topic ``key``: the exact ``topic`` if given, else ``key`` under
        ``namespace`` if given, else the one topic whose last name component is ``key``."""
        if topic or namespace is not None:
            name = "/" + topic.strip("/") if topic else topics.resolve(namespace, key.strip("/"))
            channel = self.channels.get(name)
            if channel is None or not channel.count():
                present = sorted(t for t, c in self.channels.items() if c.count())
                where = f" under namespace '{namespace}'" if not topic else ""
                raise BagError(f"{self.path}: no {key.strip('/')} topic '{name}'{where} with "
                               f"messages in the bag (it has {present or 'none'})")
        else:
            channel = self.topic(key)
        expected = topics.RECORDED.get(key, topics.SIGNALS.get(key.strip("/")))
        if expected and channel.schema != expected:
            raise BagError(f"{self.path}: the {key.strip('/')} topic {channel.topic} is "
                           f"{channel.schema or 'of no known type'}, not {expected}")
        return channel

    def topic(self, key: str) -> Channel:
        """The channel of rig topic ``key`` (matched on the last name component)."""
        name = key.strip("/")
        found = [c for t, c in self.channels.items()
                 if topics.matches(t, name) and c.count()]
        if not found:
            present = sorted(t for t, c in self.channels.items() if c.count())
            raise BagError(f"{self.path}: no topic '{name}' with messages in the bag "
                           f"(it has {present or 'none'})")
        if len(found) > 1:
            raise BagError(f"{self.path}: several '{name}' topics "
                           f"({sorted(c.topic for c in found)}); pick one rig with "
                           "--namespace")
        return found[0]

    def run_config(self) -> dict:
        config = self.run_record()
        if config is None:
            raise BagError(f"{self.path}: no '{RUN_METADATA}' metadata with the run's "
                           "configuration")
        return config

    def run_record(self) -> dict | None:
        """The run's configuration stored by the recorder (``RunConfig.describe()``), if any."""
        info = self.metadata.get(RUN_METADATA)
        if not info or "config" not in info:
            return None
        try:
            config = json.loads(info["config"])
        except ValueError as error:
            raise BagError(f"{self.path}: the '{RUN_METADATA}' record is not JSON "
                           f"({error})") from None
        if not isinstance(config, dict):
            raise BagError(f"{self.path}: the '{RUN_METADATA}' record is not a JSON object")
        return config


class _Cursor:
    """Little-endian field reader over a bytes-like buffer."""

    def __init__(self, data, pos: int = 0) -> None:
        self.data = data
        self.pos = pos

    def take(self, fmt: str):
        value = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += struct.calcsize(fmt)
        return value[0] if len(value) == 1 else value

    def string(self) -> str:
        size = self.take("<I")
        self.pos += size
        return bytes(self.data[self.pos - size:self.pos]).decode()

    def blob(self, size_fmt: str = "<I") -> bytes:
        size = self.take(size_fmt)
        self.pos += size
        return bytes(self.data[self.pos - size:self.pos])

    def string_map(self) -> dict[str, str]:
        end = self.take("<I") + self.pos
        result = {}
        while self.pos < end:
            key = self.string()
            result[key] = self.string()
        return result


class _Scanner:
    """Walks MCAP records and sorts messages into channels."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}

    def records(self, data, start: int, end: int) -> None:
        """Records in data[start:end] (the data section of a file, or a chunk's records)."""
        pos = start
        while pos + 9 <= end:
            op = data[pos]
            (length,) = struct.unpack_from("<Q", data, pos + 1)
            if op == OP_MESSAGE and length == MESSAGE12_BODY:
                pos = self._message_run(data, pos, end)
                continue
            if pos + 9 + length > end:
                raise BagError(f"{self.path}: record at byte {pos} overruns its container")
            self.record(op, data, pos + 9, pos + 9 + length)
            pos += 9 + length

    def _message_run(self, data, pos: int, end: int) -> int:
        """Decode the longest run of 43-byte message records at ``pos`` in bulk."""
        count = (end - pos) // MESSAGE12.itemsize
        run = np.frombuffer(data, dtype=MESSAGE12, count=count, offset=pos)
        bad = np.flatnonzero((run["op"] != OP_MESSAGE) | (run["length"] != MESSAGE12_BODY))
        run = run[: bad[0]] if len(bad) else run
        if not len(run):
            raise BagError(f"{self.path}: message record at byte {pos} overruns its container")
        little = run["cdr"] == np.frombuffer(CDR_LE, "V4")[0]
        for channel_id in np.unique(run["channel"]).tolist():
            channel = self._channel(channel_id)
            mine = run["channel"] == channel_id
            plain = run[mine & little]
            channel.log_time.append(plain["log_time"].astype(np.int64))
            channel.payload.append(plain["value"].copy())
            for odd in run[mine & ~little]:  # another CDR framing: decoded by settle()
                channel.other.append((int(odd["log_time"]),
                                      odd["cdr"].tobytes() + odd["value"].tobytes()))
        return pos + len(run) * MESSAGE12.itemsize

    def _channel(self, channel_id: int) -> Channel:
        try:
            return self.channels[channel_id]
        except KeyError:
            raise BagError(f"{self.path}: message on unknown channel {channel_id}") from None

    def record(self, op: int, data, start: int, end: int) -> None:
        body = _Cursor(data, start)
        if op == OP_SCHEMA:
            schema_id = body.take("<H")
            self.schemas[schema_id] = body.string()
        elif op == OP_CHANNEL:
            channel_id, schema_id = body.take("<HH")
            topic = body.string()
            body.string()  # the message encoding, not used here
            metadata = body.string_map()
            if channel_id not in self.channels:
                self.channels[channel_id] = Channel(topic, self.schemas.get(schema_id, ""),
                                                    metadata)
        elif op == OP_MESSAGE:
            channel_id, _sequence, log_time, _publish = body.take("<HIQQ")
            payload = bytes(data[body.pos:end])
            channel = self._channel(channel_id)
            if len(payload) == 12 and payload[:4] == CDR_LE:
                channel.log_time.append(np.array([log_time], dtype=np.int64))
                channel.payload.append(np.frombuffer(payload[4:], dtype="V8").copy())
            else:
                channel.other.append((log_time, payload))
        elif op == OP_CHUNK:
            self.chunk(body, end)
        elif op == OP_METADATA:
            name = body.string()
            self.metadata[name] = body.string_map()

    def chunk(self, body: _Cursor, end: int) -> None:
        _start_time, _end_time, size, crc = body.take("<QQQI")
        compression = body.string()
        compressed = body.blob("<Q")
        try:
            if compression == "zstd":
                import zstandard  # deferred: optional, for compressed chunks only

                records = zstandard.ZstdDecompressor().decompress(compressed,
                                                                  max_output_size=size)
            elif compression == "lz4":
                import lz4.frame  # deferred: optional, for compressed chunks only

                records = lz4.frame.decompress(compressed)
            elif compression == "":
                records = compressed
            else:
                raise BagError(f"{self.path}: unsupported chunk compression {compression!r}")
        except BagError:
            raise
        except Exception as error:  # the decompressors raise their own error types
            raise BagError(f"{self.path}: a chunk is corrupt ({error})") from None
        if len(records) != size or (crc and zlib.crc32(records) != crc):
            raise BagError(f"{self.path}: a chunk is corrupt (size or CRC mismatch)")
        self.records(records, 0, len(records))


@dataclass
class _FileScan:
    channels: list[Channel]
    metadata: dict[str, dict[str, str]]
    chunks: int
    truncated: bool
    unread: int


def scan_mcap(file_path: Path) -> _FileScan:
    """Every complete record of one MCAP file (and whether it ends without a footer)."""
    scanner = _Scanner(file_path)
    with open(file_path, "rb") as handle:
        size = file_path.stat().st_size
        if size < len(MAGIC) or handle.read(len(MAGIC)) != MAGIC:
            raise BagError(f"{file_path}: not an MCAP file (bad magic)")
        data = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            pos, chunks, footer = len(MAGIC), 0, False
            while pos + 9 <= size:
                op = data[pos]
                (length,) = struct.unpack_from("<Q", data, pos + 1)
                if pos + 9 + length > size:
                    break
                if op == OP_FOOTER:
                    footer = True
                    pos += 9 + length
                    break
                try:
                    scanner.record(op, data, pos + 9, pos + 9 + length)
                except (struct.error, ValueError, UnicodeDecodeError) as error:
                    raise BagError(f"{file_path}: corrupt record at byte {pos}: {error}") from None
                chunks += op == OP_CHUNK
                pos += 9 + length
            truncated = not footer
            unread = size - pos if truncated else 0
            if truncated and data[size - len(MAGIC):] == MAGIC:
                raise BagError(f"{file_path}: corrupt record at byte {pos} (the file ends "
                               "properly, so it is damaged, not cut short)")
        finally:
            data.close()
    return _FileScan(list(scanner.channels.values()), scanner.metadata, chunks, truncated,
                     unread)


def _load_metadata(folder: Path) -> dict | None:
    """The bag information of ``folder/metadata.yaml``, or None when there is none."""
    path = folder / "metadata.yaml"
    if not path.is_file():
        return None
    try:
        info = yaml.load(path.read_text(encoding="utf-8"),
                         Loader=SAFE_LOADER)["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("not a mapping")
    except (yaml.YAMLError, TypeError, KeyError, UnicodeDecodeError) as error:
        raise BagError(f"{path}: not a rosbag2 metadata file ({error})") from None
    return info


def bag_files(path: str | Path) -> tuple[Path, list[Path], dict | None]:
    """(folder, storage files in order, bag information) of a bag folder or one of its files.

    A folder's files are those its ``metadata.yaml`` lists (``relative_file_paths``: every file
    of a split bag); a folder without one (a recorder that never finished) holds its
    ``.mcap`` files in name order."""
    path = Path(path)
    if path.is_file():
        return path.parent, [path], None
    if not path.is_dir():
        raise BagError(f"{path}: no such bag (expected a folder with an .mcap or .db3 file, "
                       "or a file)")
    info = _load_metadata(path)
    if info is not None:
        names = info.get("relative_file_paths") or [f.get("path") for f in info.get("files", [])]
        files = [path / str(name) for name in names]
        missing = [f.name for f in files if not f.is_file()]
        if missing or not files:
            raise BagError(f"{path}: metadata.yaml lists files that are missing "
                           f"({missing or 'none listed'})")
        return path, files, info
    files = sorted(path.glob("*.mcap"), key=lambda f: (len(f.name), f.name))
    if not files:
        raise BagError(f"{path}: no such bag (expected a folder with an .mcap or .db3 file "
                       "and metadata.yaml, or a file)")
    return path, files, None


def _recover_hint(folder: Path) -> str:
    return f"run `sma-rig bag recover {folder}` to rebuild it from its complete chunks"


def read_bag(path: str | Path, allow_truncated: bool = False, via_rosbags: bool = False) -> Bag:
    """Read a bag (folder or file): MCAP with the fast bulk decoder (every file of a split
    bag), other storage (SQLite3, compressed files or messages) through ``rosbags``.

    A file cut short (a killed recorder) raises BagError naming ``sma-rig bag recover`` unless
    ``allow_truncated``: then every complete record before the cut is returned.
    ``via_rosbags`` reads MCAP through rosbags too (the benchmark's yardstick)."""
    folder, files, info = bag_files(path)
    storage = (info or {}).get("storage_identifier") or (
        "sqlite3" if files[0].suffix == ".db3" else "mcap")
    compressed = (info or {}).get("compression_mode") in ("file", "message", "FILE", "MESSAGE")
    label = Path(path) if Path(path).is_file() else folder
    if via_rosbags or storage != "mcap" or compressed or any(f.suffix != ".mcap" for f in files):
        return _read_rosbags(label, folder, files, storage)
    channels: dict[str, Channel] = {}
    metadata: dict[str, dict[str, str]] = {}
    chunks = unread = 0
    truncated = False
    for file_path in files:
        scan = scan_mcap(file_path)
        chunks += scan.chunks
        unread += scan.unread
        if scan.truncated:
            truncated = True
            if not allow_truncated:
                raise BagError(f"{file_path}: truncated (no footer: its writer did not finish "
                               f"it; {scan.chunks} complete chunk(s) readable); "
                               f"{_recover_hint(folder)}")
        for name, record in scan.metadata.items():
            metadata.setdefault(name, record)
        for channel in scan.channels:
            known = channels.setdefault(channel.topic, Channel(channel.topic, channel.schema,
                                                               channel.metadata))
            known.log_time += channel.log_time
            known.payload += channel.payload
            known.other += channel.other
    for channel in channels.values():
        channel.settle()
    return Bag(label, channels, metadata, chunks, truncated, unread, storage, files)


def _read_rosbags(label: Path, folder: Path, files: list[Path], storage: str) -> Bag:
    """Other writers' storage through ``rosbags`` (a well-kept rosbag2 reader): SQLite3
    (Humble/Iron's default), file- or message-compressed bags."""
    from rosbags.rosbag2 import Reader  # deferred: only other writers' bags need rosbags
    from rosbags.rosbag2.errors import ReaderError

    if not (folder / "metadata.yaml").is_file():
        raise BagError(f"{label}: a {storage} bag needs its folder's metadata.yaml")
    channels: dict[str, Channel] = {}
    rows: dict[str, tuple[list[int], list[bytes]]] = {}
    try:
        with Reader(folder) as reader:
            for connection in reader.connections:
                channels.setdefault(connection.topic, Channel(connection.topic,
                                                              connection.msgtype))
                rows.setdefault(connection.topic, ([], []))
            for connection, timestamp, raw in reader.messages():
                channel = channels[connection.topic]
                value = (_cdr_value(bytes(raw), channel.schema)
                         if channel.schema in (topics.FLOAT64, topics.CLOCK_TYPE) else None)
                if value is None:
                    channel.other.append((timestamp, bytes(raw)))
                else:
                    rows[connection.topic][0].append(timestamp)
                    rows[connection.topic][1].append(value)
    except (ReaderError, OSError, ValueError, KeyError) as error:
        raise BagError(f"{label}: cannot read the {storage} bag ({error})") from None
    except Exception as error:  # sqlite3 and decompressors raise their own error types
        raise BagError(f"{label}: cannot read the {storage} bag "
                       f"({type(error).__name__}: {error})") from None
    for topic, (times, values) in rows.items():
        if times:
            channel = channels[topic]
            order = np.argsort(np.array(times, dtype=np.int64), kind="stable")
            channel.log_time = [np.array(times, dtype=np.int64)[order]]
            channel.payload = [np.frombuffer(b"".join(values), "V8")[order]]
    return Bag(label, channels, {}, 0, False, 0, storage, files)


REPLAY_ORDER = (topics.CLOCK, topics.CONTRACTION, topics.TEMPERATURE, topics.REFERENCE,
                topics.CURRENT)  # within one step: the order a lockstep run publishes in


def timeline(bag: Bag, keys: list[str]) -> tuple[np.ndarray, np.ndarray, list[bytes]]:
    """The selected rig topics merged in time order (ties in ``REPLAY_ORDER``): log times,
    index into ``keys`` of each message, and its CDR payload."""
    times, which, payloads = [], [], []
    for index, key in enumerate(keys):
        channel = bag.topic(key)
        if channel.other:
            raise BagError(f"{bag.path}: topic {channel.topic} has messages that are not "
                           "12-byte CDR payloads; replay handles the rig's topics only")
        raw = np.concatenate(channel.payload)
        framed = np.empty(len(raw), dtype=[("cdr", "V4"), ("value", "V8")])
        framed["cdr"] = np.frombuffer(CDR_LE, dtype="V4")[0]
        framed["value"] = raw
        blob = framed.tobytes()
        payloads.extend(blob[k:k + 12] for k in range(0, len(blob), 12))
        times.append(channel.times())
        which.append(np.full(len(raw), index))
    t = np.concatenate(times) if times else np.empty(0, np.int64)
    w = np.concatenate(which) if which else np.empty(0, np.int64)
    rank = np.array([REPLAY_ORDER.index(k) if k in REPLAY_ORDER else len(REPLAY_ORDER)
                     for k in keys])
    order = np.lexsort((rank[w], t)) if len(t) else np.empty(0, np.int64)
    return t[order], w[order], [payloads[i] for i in order.tolist()]
