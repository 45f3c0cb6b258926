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

"""``sma-rig bag recover``: rewrite the complete chunks of a killed recorder's MCAP file as a
finished bag (summary, ``metadata.yaml``), marked recovered (the run may end early)."""

from __future__ import annotations

from pathlib import Path

import yaml
from mcap.records import Channel as ChannelRecord
from mcap.records import Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from sma_nodes import __version__, topics
from sma_nodes.bags.metadata import (
    CHUNK_BYTES,
    RECOVERED_METADATA,
    bag_metadata,
    rosbag2_record,
    write_metadata_yaml,
)
from sma_nodes.bags.reader import bag_files, scan_mcap
from sma_nodes.bags.writer import WriteThrough, create_folder
from sma_nodes.errors import BagError


def recover_bag(path: str | Path, out: str | Path | None = None) -> dict:
    """Rebuild an unfinished bag (its recorder died) as a complete one: every complete record
    of its MCAP file(s) - so every complete chunk - copied through the ``mcap`` library into a
    new bag folder with summary, footer, the ``rosbag2`` record and ``metadata.yaml``. What was
    lost is at most the chunk the writer was filling (``CHUNK_BYTES`` of messages, uncompressed)
    and the torn record after it. The source is left untouched; ``out`` (default
    ``<bag>_recovered``) must not exist."""
    folder, files, info = bag_files(path)
    given = Path(path) if Path(path).is_file() else folder  # what messages name
    if any(f.suffix != ".mcap" for f in files):
        raise BagError(f"{given}: not an MCAP file; only MCAP bags can be recovered")
    scans = [scan_mcap(f) for f in files]  # validates every file, reports damage
    if (info is not None or given != folder) and not any(s.truncated for s in scans):
        raise BagError(f"{given}: the bag is complete ("
                       f"{'its footer' if given != folder else 'metadata.yaml and footer'}); "
                       "nothing to recover")
    target = Path(out) if out else folder.with_name(folder.name + "_recovered")
    if target.exists():
        raise BagError(f"{target}: exists; choose another --out (nothing is overwritten)")
    create_folder(target)
    file_rows, counts, kinds, qos, hashes, lost = [], {}, {}, {}, {}, 0
    for index, (source, scan) in enumerate(zip(files, scans, strict=True)):
        name = f"{target.name}_{index}.mcap"
        handle = WriteThrough(target / name)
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
