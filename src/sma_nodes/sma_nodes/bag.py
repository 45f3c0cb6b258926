"""MCAP I/O in the rosbag2 conventions: write a run as a bag folder (``metadata.yaml`` plus one
``.mcap`` file), read it back fast, and evaluate its costs offline. ROS-free.

Writing uses the ``mcap`` library (profile ``ros2``, ``ros2msg`` schemas, ``cdr`` messages, the
offered QoS in each channel's metadata, the run's configuration as an MCAP metadata record).
Reading walks the file's records itself so that it can (a) decode runs of fixed-size Float64 and
Clock message records in bulk with numpy instead of one message object at a time, and (b) read
the complete chunks of a file whose writer was killed before it wrote the summary.
"""

from __future__ import annotations

import json
import mmap
import os
import struct
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from sma_nodes import __version__, topics
from sma_nodes.core import Costs, RunConfig, SquareWave, Step, compute_costs, reference_from_dict
from sma_nodes.errors import BagError, SmaError
from sma_nodes.topics import CDR_LE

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


def bag_paths(path: str | Path) -> tuple[Path, Path]:
    """(bag folder, first .mcap file) for a bag folder or a path to one of its files."""
    path = Path(path)
    if path.suffix in (".mcap", ".db3"):
        return path.parent, path
    return path, path / f"{path.name}_0.mcap"


class _WriteThrough:
    """A file that hands every write to the OS at once (no user-space buffer): a recorder
    killed with SIGKILL then loses only the chunk it was filling, never a written one. Not a
    ``RawIOBase``, so that the mcap writer does not wrap it in a buffer again. Created with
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


def _create_folder(folder: Path) -> None:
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
        from mcap.writer import CompressionType, Writer

        self.folder, self.file_path = bag_paths(path)
        _create_folder(self.folder)
        self._file = _WriteThrough(self.file_path)
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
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
        reference, current, all at the step's sim time."""
        payloads = {topics.CLOCK: encode_clock(part.t_ns),
                    topics.CONTRACTION: encode_float64(part.contraction),
                    topics.TEMPERATURE: encode_float64(part.temperature),
                    topics.REFERENCE: encode_float64(part.reference),
                    topics.CURRENT: encode_float64(part.current)}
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


_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's: 20x faster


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


# ---------------------------------------------------------------- reading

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
                raise BagError(f"{self.path}: no topic '{name}' with messages in the bag "
                               f"(it has {present or 'none'})")
            return channel
        return self.topic(key)

    def topic(self, key: str) -> Channel:
        """The channel of rig topic ``key`` (matched on the last name component)."""
        name = key.strip("/")
        found = [c for t, c in self.channels.items()
                 if t.rstrip("/").split("/")[-1] == name and c.count()]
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
            _encoding = body.string()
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
                import zstandard

                records = zstandard.ZstdDecompressor().decompress(compressed,
                                                                  max_output_size=size)
            elif compression == "lz4":
                import lz4.frame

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


def _scan_mcap(file_path: Path) -> _FileScan:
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
                         Loader=_SAFE_LOADER)["rosbag2_bagfile_information"]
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
        scan = _scan_mcap(file_path)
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
    from rosbags.rosbag2 import Reader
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


# ---------------------------------------------------------------- recovery

def recover_bag(path: str | Path, out: str | Path | None = None) -> dict:
    """Rebuild an unfinished bag (its recorder died) as a complete one: every complete record
    of its MCAP file(s) - so every complete chunk - copied through the ``mcap`` library into a
    new bag folder with summary, footer, the ``rosbag2`` record and ``metadata.yaml``. What was
    lost is at most the chunk the writer was filling (``CHUNK_BYTES`` of messages, uncompressed)
    and the torn record after it. The source is left untouched; ``out`` (default
    ``<bag>_recovered``) must not exist."""
    from mcap.reader import make_reader  # noqa: F401 - fails early if mcap is missing
    from mcap.records import Channel as ChannelRecord
    from mcap.records import Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    folder, files, info = bag_files(path)
    if any(f.suffix != ".mcap" for f in files):
        raise BagError(f"{folder}: only MCAP bags can be recovered")
    scans = [_scan_mcap(f) for f in files]  # validates every file, reports damage
    if info is not None and not any(s.truncated for s in scans):
        raise BagError(f"{folder}: the bag is complete (metadata.yaml and footer); nothing "
                       "to recover")
    target = Path(out) if out else folder.with_name(folder.name + "_recovered")
    if target.exists():
        raise BagError(f"{target}: exists; choose another --out (nothing is overwritten)")
    _create_folder(target)
    file_rows, counts, kinds, qos, hashes, lost = [], {}, {}, {}, {}, 0
    for index, (source, scan) in enumerate(zip(files, scans, strict=True)):
        name = f"{target.name}_{index}.mcap"
        handle = _WriteThrough(target / name)
        writer = Writer(handle, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library=f"sma_nodes {__version__} (recovered)")
        schemas, channels, topic_of = {}, {}, {}
        first, last, total = None, 0, 0
        with open(source, "rb") as stream:
            records = StreamReader(stream, validate_crcs=True).records
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except Exception:  # the torn end: mcap raises its own error types
                    break
                if isinstance(record, Schema):
                    schemas[record.id] = (writer.register_schema(
                        name=record.name, encoding=record.encoding, data=record.data),
                        record.name)
                elif isinstance(record, ChannelRecord) and record.id not in channels:
                    schema_id, kind = schemas.get(record.schema_id, (0, ""))
                    channels[record.id] = writer.register_channel(
                        topic=record.topic, message_encoding=record.message_encoding,
                        schema_id=schema_id, metadata=record.metadata)
                    topic_of[record.id] = record.topic
                    kinds[record.topic] = kind
                    hashes[record.topic] = record.metadata.get(
                        "topic_type_hash", topics.TYPE_HASHES.get(kind, ""))
                    qos[record.topic] = _qos_list(record.metadata.get("offered_qos_profiles"))
                    counts.setdefault(record.topic, 0)
                elif isinstance(record, Message) and record.channel_id in channels:
                    writer.add_message(channel_id=channels[record.channel_id],
                                       log_time=record.log_time, data=record.data,
                                       publish_time=record.publish_time,
                                       sequence=record.sequence)
                    counts[topic_of[record.channel_id]] += 1
                    first = record.log_time if first is None else min(first, record.log_time)
                    last = max(last, record.log_time)
                    total += 1
                elif isinstance(record, Metadata) and record.name != "rosbag2":
                    writer.add_metadata(record.name, record.metadata)
        lost += scan.unread
        file_rows.append((name, first or 0, last - (first or 0), total))
        if index == len(files) - 1:
            writer.add_metadata(RECOVERED_METADATA, {"source": str(folder),
                                                     "lost_bytes": str(lost)})
            info_out = bag_metadata(file_rows, [(t, kinds[t], qos[t], hashes[t], counts[t])
                                                for t in counts])
            writer.add_metadata("rosbag2", rosbag2_record(info_out))
        writer.finish()
        handle.close()
    write_metadata_yaml(target, info_out)
    return {"bag": str(target), "source": str(folder), "files": len(files),
            "messages": sum(counts.values()), "chunks": sum(s.chunks for s in scans),
            "lost_bytes": lost, "topics": counts}


def _qos_list(text: str | None) -> list:
    try:
        value = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        return []
    return value if isinstance(value, list) else []


# ---------------------------------------------------------------- evaluation

@dataclass(frozen=True)
class Evaluation:
    """Costs of a recorded run, what they were computed from, and what was inferred."""

    costs: Costs
    samples: int
    sim_time_s: float
    config: dict | None
    reference: dict
    inferred: dict


def _switch_samples(r: np.ndarray) -> tuple[np.ndarray, float]:
    """Indices of the samples at which a square wave or step switches (the last sample
    before each change, and the first and last samples), and its amplitude."""
    levels = np.unique(r)
    high = levels[levels != 0.0]
    if len(high) != 1 or r[0] != 0.0:
        raise BagError("not a square wave or step from 0 to one amplitude (it takes "
                       f"{len(levels)} value(s), r[0] = {r[0]!r})")
    changes = np.flatnonzero(np.diff(r) != 0.0)
    if changes[0] != 0:
        raise BagError("it does not rise right after its first sample (t = 0): is the start "
                       "of the run missing?")
    return np.concatenate([changes, [len(r) - 1]]), float(high[0])


def _shortest(estimate: float, fits) -> float | None:
    """``estimate`` with the fewest significant digits for which ``fits(value)`` holds."""
    for digits in range(1, 18):
        value = float(f"{estimate:.{digits}g}")
        if fits(value):
            return value
    return None


def _fit_wave(t_rel: np.ndarray, switches: np.ndarray, q: float,
              tolerance: float | None) -> tuple:
    """The square wave (or step) whose switch times are those of the ``switches`` samples,
    its frequency (duration) given with the fewest digits that reproduce them to within
    ``tolerance`` ns (None: the scatter of the switch stamps about a straight line).
    Returns (reference, tolerance used)."""
    times = t_rel[switches].astype(float)
    changes = len(switches) - 1
    if changes == 1:  # a step: one rise, no fall; it lasts until the last sample
        if tolerance is None:
            tolerance = 0.5 * float(np.median(np.diff(t_rel)))
        duration = _shortest(times[-1] * 1e-9,
                             lambda d: abs(round(d * 1e9) - times[-1]) <= tolerance)
        return Step(duration=duration or times[-1] * 1e-9, amplitude=q), tolerance
    if changes % 2:
        raise BagError(f"{changes} level changes: not a whole number of square-wave cycles "
                       "(is the bag complete?)")
    index = np.arange(len(times))
    slope, intercept = np.polyfit(index, times, 1)
    if tolerance is None:
        tolerance = 2.0 * float(np.abs(times - (intercept + slope * index)).max()) + 1000.0
    cycles = changes // 2
    frequency = _shortest(0.5e9 / slope, lambda f: np.abs(SquareWave(
        frequency=f, cycles=cycles, amplitude=q).switch_times_ns() - times).max() <= tolerance)
    if frequency is None:
        raise BagError(f"its switch times are not those of a square wave (nearest: "
                       f"{0.5e9 / slope:.6g} Hz, {cycles} cycles)")
    return SquareWave(frequency=frequency, cycles=cycles, amplitude=q), tolerance


def _recover_wave(t_rel: np.ndarray, r: np.ndarray, grid: bool) -> tuple:
    """(switch samples, recovered reference, tolerance, whether the switch samples sit exactly
    on the switch times). On a grid they do when the rig's scheme lands on every switch time,
    as ours do; a fixed-step rig's grid may miss them by up to a step."""
    switches, q = _switch_samples(r)
    if not grid:
        return (switches, *_fit_wave(t_rel, switches, q, None), False)
    try:
        return (switches, *_fit_wave(t_rel, switches, q, 0.0), True)
    except BagError:
        step = float(np.median(np.diff(t_rel)))  # a fixed-step grid: within a step before
        return (switches, *_fit_wave(t_rel, switches, q, step), False)


def _whole_cycles(bag: Bag, topic: str, t_ref, r, t_y, y) -> tuple:
    """A recovered bag's run may have been cut short: its samples up to the end of the last
    whole square-wave cycle (the sample before the next rise, or the bag's last sample if its
    low half lasted as long as the high half), and what that is. A step cannot be cut."""
    changes = np.flatnonzero(np.diff(r) != 0.0)  # the last sample before each level change
    m = len(changes)  # rises at changes[0], [2], ...; cycle k (1-based) ends at changes[2k]
    if m < 2 or len(np.unique(r)) != 2:
        raise BagError(f"{bag.path}: the recovered {topic} holds no whole square-wave cycle "
                       f"({len(r)} samples): nothing to score")
    cycles, end = (m - 1) // 2, None
    if m % 2 == 0:  # cut (or ended) in a low half: whole if it lasted as long as the high one
        high = t_ref[changes[-1]] - t_ref[changes[-2]]
        if t_ref[-1] - t_ref[changes[-1]] >= high - 0.5 * float(np.median(np.diff(t_ref))):
            cycles, end = m // 2, len(r)
    if cycles == 0:
        raise BagError(f"{bag.path}: the recovered {topic} ends in its first cycle "
                       f"({len(r)} samples): nothing to score")
    if end is None:
        end = int(changes[2 * cycles]) + 1
    return (t_ref[:end], r[:end], t_y[:end], y[:end],
            f"a recovered bag: its {cycles} whole cycle(s), the first {end} of {len(r)} samples")


def evaluate_bag(path: str | Path, namespace: str | None = None,
                 reference_topic: str | None = None, contraction_topic: str | None = None,
                 frequency: float | None = None, cycles: int | None = None,
                 amplitude: float | None = None) -> Evaluation:
    """J1, J2, J3 of a recorded run, from the bag alone - any rig's bag.

    Topics are found under any namespace (or the given one). The reference is, in this order,
    the given frequency/cycles/amplitude (overriding or filling in), the run record
    ``sma_nodes.run``, or the square wave recovered from the recorded ``reference``; whichever it
    is, it is checked against the recorded reference. Bags stamped on the step grid (the
    ``reference`` and ``contraction`` log times equal: sim time) are scored exactly; bags
    stamped at receipt (jitter, an epoch offset, no /clock) pair the k-th message of each topic
    and are scored on the reference's stamps from its first one, re-timed piecewise linearly so
    that each switch sample falls on its switch time."""
    bag = read_bag(path)
    record = bag.run_record()
    if RECOVERED_METADATA in bag.metadata and not any(c.count() for c in bag.channels.values()):
        raise BagError(f"{bag.path}: the recovered bag holds no message (its recorder died "
                       "before it completed a chunk): nothing to score")
    target = bag.find(topics.REFERENCE, namespace, reference_topic)
    measured = bag.find(topics.CONTRACTION, namespace, contraction_topic)
    t_ref, r = target.times(), target.values()
    t_y, y = measured.times(), measured.values()
    if not len(t_ref) or not len(t_y):
        raise BagError(f"{bag.path}: {target.topic} or {measured.topic} has no messages")
    if RECOVERED_METADATA in bag.metadata:  # the torn chunk may have cut a step's messages
        t_ref, r, t_y, y = (a[:min(len(t_ref), len(t_y))] for a in (t_ref, r, t_y, y))
    if len(t_ref) != len(t_y):
        raise BagError(f"{bag.path}: {len(t_ref)} {target.topic} but {len(t_y)} "
                       f"{measured.topic} messages: the k-th messages cannot be paired")
    grid = bool((t_ref == t_y).all())
    partial = None
    if RECOVERED_METADATA in bag.metadata:
        t_ref, r, t_y, y, partial = _whole_cycles(bag, target.topic, t_ref, r, t_y, y)
    t_rel = t_ref - t_ref[0]
    if (np.diff(t_rel) <= 0).any():
        raise BagError(f"{bag.path}: {target.topic} log times are not increasing")
    try:
        switches, recovered, tolerance, exact = _recover_wave(t_rel, r, grid)
    except BagError as error:
        raise BagError(f"{bag.path}: the recorded {target.topic}: {error}") from None
    q = recovered.amplitude
    source = "recovered from the recorded reference"
    reference = recovered
    if record is not None and "reference" in record:
        try:
            reference, source = reference_from_dict(record["reference"]), "run record"
        except (KeyError, TypeError, SmaError) as error:
            raise BagError(f"{bag.path}: the run record's reference {record['reference']!r} "
                           f"is not one ({error})") from None
        if partial is not None and isinstance(reference, SquareWave):
            partial = f"{partial} (the run record's run had {reference.cycles})"
            reference = replace(reference, cycles=recovered.cycles)
    given = {k: v for k, v in (("frequency", frequency), ("cycles", cycles),
                               ("amplitude", amplitude)) if v is not None}
    if given:
        base = reference.describe()
        if base["kind"] != "square":
            base = recovered.describe() if isinstance(recovered, SquareWave) else {
                "kind": "square", "frequency": 1.0, "cycles": 1, "amplitude": q}
        reference = reference_from_dict({**base, **given})
        source = f"options ({', '.join(given)}) over the {source}"
    expected = reference.switch_times_ns()
    if (isinstance(reference, SquareWave) and len(expected) != len(switches)) or (
            np.abs(expected[-1] - t_rel[switches[-1]]) > tolerance):
        raise BagError(f"{bag.path}: the reference ({source}: {reference.describe()}) does "
                       f"not match the recorded one ({recovered.describe()}): is the bag "
                       "complete, and the record right?")
    if isinstance(reference, SquareWave) and (
            np.abs(expected - t_rel[switches]).max() > tolerance or reference.amplitude != q):
        raise BagError(f"{bag.path}: the reference ({source}: {reference.describe()}) "
                       f"does not match the recorded one ({recovered.describe()})")
    if exact:
        t_ns = t_rel
    else:
        anchors = switches if isinstance(reference, SquareWave) else switches[[0, -1]]
        marks = expected if isinstance(reference, SquareWave) else expected[[0, -1]]
        t_ns = np.rint(np.interp(t_rel, t_rel[anchors], marks)).astype(np.int64)
        if (np.diff(t_ns) <= 0).any():
            raise BagError(f"{bag.path}: the receipt stamps are too coarse to score")
    if grid and record is not None and "reference" in record:
        wanted = reference.values(t_ns)
        if not np.array_equal(wanted, r):
            first = int(np.flatnonzero(wanted != r)[0])
            raise BagError(f"{bag.path}: the recorded reference differs from the run record's "
                           f"at sample {first} (t = {t_ns[first] * 1e-9:.6f} s)")
    costs = compute_costs(reference, t_ns, r, y)
    clock = [c for t, c in bag.channels.items() if t.rstrip("/").split("/")[-1] == "clock"
             and c.count()]
    inferred = {
        "topics": {"reference": target.topic, "contraction": measured.topic,
                   "clock": clock[0].topic if len(clock) == 1 else None},
        "samples": len(t_ns), "storage": bag.storage, "files": len(bag.files),
        "stamping": "grid" if grid else "receipt",
        "pairing": "equal log times" if grid else "k-th message of each topic",
        "time_origin_ns": int(t_ref[0]),
        "reference_source": source,
        "recovered_reference": recovered.describe(),
        "run_record": record is not None,
        "switch_samples": "on the switch times" if exact else "re-timed onto the switch times",
    }
    if partial is not None:
        inferred["partial"] = partial
    if not exact:
        inferred["scored_on"] = (f"{target.topic} log times from the first, re-timed "
                                 "piecewise linearly onto the switch times")
        inferred["switch_time_tolerance_ns"] = float(tolerance)
    return Evaluation(costs, len(t_ns), float(t_ns[-1]) * 1e-9, record, reference.describe(),
                      inferred)
