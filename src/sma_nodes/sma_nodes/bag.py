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
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from sma_nodes import __version__, topics
from sma_nodes.core import Costs, RunConfig, compute_costs, reference_from_dict
from sma_nodes.errors import BagError
from sma_nodes.topics import CDR_LE

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_METADATA = 0x0C
RUN_METADATA = "sma_nodes.run"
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
    """(bag folder, .mcap file) for a bag folder or a path to its .mcap file."""
    path = Path(path)
    if path.suffix == ".mcap":
        return path.parent, path
    return path, path / f"{path.name}_0.mcap"


class BagWriter:
    """Writes one run as a rosbag2 bag; messages must come in time order."""

    def __init__(self, path: str | Path, config: RunConfig | None = None, namespace: str = "",
                 clock_topic: str = topics.CLOCK, extra: dict | None = None,
                 chunk_size: int = CHUNK_BYTES) -> None:
        from mcap.writer import CompressionType, Writer

        self.folder, self.file_path = bag_paths(path)
        if self.folder.exists() and any(self.folder.iterdir()):
            raise BagError(f"{self.folder}: exists and is not empty; choose a new bag path")
        self.folder.mkdir(parents=True, exist_ok=True)
        self._file = open(self.file_path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library=f"sma_nodes {__version__}")
        schema_ids = {name: self._writer.register_schema(name=name, encoding="ros2msg",
                                                         data=text.encode())
                      for name, text in topics.MSG_DEFINITIONS.items()}
        qos = topics.qos_yaml(topics.DATA_QOS)
        self.topic_names = {key: (clock_topic if key == topics.CLOCK
                                  else topics.resolve(namespace, key))
                            for key in topics.RECORDED}
        self._channels = {key: self._writer.register_channel(
            topic=self.topic_names[key], message_encoding="cdr",
            schema_id=schema_ids[kind], metadata={"offered_qos_profiles": qos})
            for key, kind in topics.RECORDED.items()}
        self.counts = dict.fromkeys(topics.RECORDED, 0)
        self.first_ns: int | None = None
        self.last_ns = 0
        info = {"package_version": __version__, **(extra or {})}
        if config is not None:
            info["config"] = json.dumps(config.describe())
        self._writer.add_metadata(RUN_METADATA, {k: str(v) for k, v in info.items()})
        self._file.flush()  # a writer killed before its first chunk leaves a readable file
        self.closed = False

    def add_record(self, name: str, values: dict) -> None:
        """Another metadata record ``sma_nodes.<name>`` of the run (values as JSON), e.g.
        the period statistics of a realtime run, known only at its end."""
        self._writer.add_metadata(f"sma_nodes.{name}",
                                  {k: json.dumps(v) for k, v in values.items()})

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
        """Finish the MCAP file (summary, indexes) and write ``metadata.yaml``."""
        if self.closed:
            return
        self.closed = True
        self._writer.finish()
        self._file.close()
        write_metadata_yaml(self.folder, self.file_path.name, self.topic_names, self.counts,
                            self.first_ns or 0, self.last_ns - (self.first_ns or 0))

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_metadata_yaml(folder: Path, file_name: str, topic_names: dict, counts: dict,
                        start_ns: int, duration_ns: int) -> None:
    """rosbag2's ``metadata.yaml`` (version 9, as Jazzy writes it)."""
    total = sum(counts.values())
    qos = topics.qos_yaml(topics.DATA_QOS)
    info = {"rosbag2_bagfile_information": {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration_ns)},
        "starting_time": {"nanoseconds_since_epoch": int(start_ns)},
        "message_count": total,
        "topics_with_message_count": [
            {"topic_metadata": {"name": topic_names[key], "type": kind,
                                "serialization_format": "cdr", "offered_qos_profiles": qos,
                                "type_description_hash": ""},
             "message_count": counts[key]}
            for key, kind in topics.RECORDED.items()],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name,
                   "starting_time": {"nanoseconds_since_epoch": int(start_ns)},
                   "duration": {"nanoseconds": int(duration_ns)},
                   "message_count": total}],
        "custom_data": None,
        "ros_distro": "jazzy",
    }}
    (folder / "metadata.yaml").write_text(yaml.safe_dump(info, sort_keys=False))


# ---------------------------------------------------------------- reading

@dataclass
class Channel:
    topic: str
    schema: str
    log_time: list[np.ndarray] = field(default_factory=list)
    payload: list[np.ndarray] = field(default_factory=list)  # V8 values of 12-byte messages
    other: list[tuple[int, bytes]] = field(default_factory=list)  # messages of other sizes

    def times(self) -> np.ndarray:
        return np.concatenate(self.log_time) if self.log_time else np.empty(0, np.uint64)

    def values(self) -> np.ndarray:
        """The Float64 values (in file order)."""
        if self.other:
            raise BagError(f"topic {self.topic}: {len(self.other)} message(s) are not "
                           "12-byte CDR Float64 payloads")
        raw = np.concatenate(self.payload) if self.payload else np.empty(0, "V8")
        return raw.view("<f8")

    def count(self) -> int:
        return sum(len(t) for t in self.log_time) + len(self.other)


@dataclass
class Bag:
    """What was read: channels by topic, MCAP metadata records, and how the file ended."""

    path: Path
    channels: dict[str, Channel]
    metadata: dict[str, dict[str, str]]
    chunks: int
    truncated: bool
    unread_bytes: int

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
                           f"({sorted(c.topic for c in found)}); keep one rig per bag")
        return found[0]

    def run_config(self) -> dict:
        info = self.metadata.get(RUN_METADATA)
        if not info or "config" not in info:
            raise BagError(f"{self.path}: no '{RUN_METADATA}' metadata with the run's "
                           "configuration")
        return json.loads(info["config"])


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
        for channel_id in np.unique(run["channel"]).tolist():
            channel = self._channel(channel_id)
            mine = run[run["channel"] == channel_id]
            if (mine["cdr"] != np.frombuffer(CDR_LE, "V4")[0]).any():
                raise BagError(f"{self.path}: topic {channel.topic} has a payload that is not "
                               "little-endian CDR")
            channel.log_time.append(mine["log_time"].astype(np.int64))
            channel.payload.append(mine["value"].copy())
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
            if channel_id not in self.channels:
                self.channels[channel_id] = Channel(topic, self.schemas.get(schema_id, ""))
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


def read_bag(path: str | Path, allow_truncated: bool = False) -> Bag:
    """Read a bag (folder or .mcap). A file cut short (a killed recorder) raises BagError unless
    ``allow_truncated``: then every complete record before the cut is returned."""
    folder, file_path = bag_paths(path)
    if not file_path.exists() and folder.is_dir():
        candidates = sorted(folder.glob("*.mcap"))
        if candidates:
            file_path = candidates[0]
    if not file_path.is_file():
        raise BagError(f"{path}: no such bag (expected a folder with an .mcap file, or a file)")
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
    if truncated and not allow_truncated:
        raise BagError(f"{file_path}: truncated (no footer); {chunks} complete chunk(s) "
                       f"readable, {unread} byte(s) after them lost")
    return Bag(file_path, {c.topic: c for c in scanner.channels.values()}, scanner.metadata,
               chunks, truncated, unread)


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


@dataclass(frozen=True)
class Evaluation:
    """Costs of a recorded run and what they were computed from."""

    costs: Costs
    samples: int
    sim_time_s: float
    config: dict


def evaluate_bag(path: str | Path) -> Evaluation:
    """J1, J2, J3 of a recorded lockstep run, from the bag alone."""
    bag = read_bag(path)
    config = bag.run_config()
    reference = reference_from_dict(config["reference"])
    contraction, target = bag.topic(topics.CONTRACTION), bag.topic(topics.REFERENCE)
    t_ns, y = contraction.times(), contraction.values()
    t_ref, r = target.times(), target.values()
    if not len(t_ns):
        raise BagError(f"{bag.path}: topic {contraction.topic} has no messages")
    if len(t_ref) != len(t_ns) or (t_ref != t_ns).any():
        raise BagError(f"{bag.path}: {target.topic} and {contraction.topic} are not sampled at "
                       f"the same times ({len(t_ref)} vs {len(t_ns)} messages)")
    if (np.diff(t_ns) <= 0).any():
        raise BagError(f"{bag.path}: {contraction.topic} log times are not increasing")
    if int(t_ns[-1]) != reference.duration_ns:
        raise BagError(f"{bag.path}: the run ends at {t_ns[-1] * 1e-9:.6f} s, not at "
                       f"{reference.duration_ns * 1e-9:.6f} s: it is incomplete")
    costs = compute_costs(reference, t_ns, r, y)
    return Evaluation(costs, len(t_ns), float(t_ns[-1]) * 1e-9, config)
