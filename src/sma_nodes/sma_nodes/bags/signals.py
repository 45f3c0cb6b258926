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

"""Signals of any rosbag2 bag, for identification: the ``current``, ``contraction`` and
``temperature`` streams (log times and values) from a bag of any writer - MCAP or SQLite3
storage, split into several files, compressed, under any namespace, grid- or receipt-stamped.

Read with ``rosbags.highlevel.AnyReader`` (a well-kept reader of every rosbag2 storage and
message type) rather than ``bags.reader``'s bulk MCAP decoder, which reads this project's own
MCAP runs fast but not other writers' storage. 12-byte little-endian CDR payloads (a
``std_msgs/Float64``) are decoded in bulk with numpy, any other message through rosbags with
its ``data`` field. ROS-free.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sma_nodes import topics
from sma_nodes.core.identify import pair_streams
from sma_nodes.errors import BagError

SIGNAL_TOPICS = (topics.CURRENT, topics.CONTRACTION, topics.TEMPERATURE)
REQUIRED = (topics.CURRENT, topics.CONTRACTION)


def _bag_folder(path: Path) -> Path:
    if path.is_file() and path.parent.joinpath("metadata.yaml").is_file():
        return path.parent  # a bag's storage file: read the whole bag
    return path


def _matches(topic: str, key: str, namespace: str | None) -> bool:
    if namespace is not None:
        return topic == topics.resolve(namespace, key)
    return topics.matches(topic, key)


def read_signals(path: str | Path, namespace: str | None = None,
                 keys: tuple[str, ...] = SIGNAL_TOPICS) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{key: (log times in ns, values)}`` of the rig topics ``keys`` found in the bag (matched
    on the topic's last name component, or exactly ``<namespace>/<key>`` when a namespace is
    given). A missing ``current`` or ``contraction``, several candidates for one key, or an
    unreadable bag raise BagError with one line."""
    # deferred: rosbags' readers and type store take ~0.1-0.4 s to import; our own bags are
    # read without them
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    folder = _bag_folder(Path(path))
    if not folder.exists():
        raise BagError(f"{path}: no such bag")
    try:
        with AnyReader([folder], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            chosen: dict[str, str] = {}
            for key in keys:
                candidates = sorted({c.topic for c in reader.connections if c.msgcount
                                     and _matches(c.topic, key, namespace)})
                if len(candidates) > 1:
                    raise BagError(f"{path}: several '{key}' topics ({', '.join(candidates)}): "
                                   "choose one rig with --namespace")
                if candidates:
                    chosen[key] = candidates[0]
                elif key in REQUIRED:
                    where = f" under namespace {namespace!r}" if namespace is not None else ""
                    present = sorted({c.topic for c in reader.connections if c.msgcount})
                    raise BagError(f"{path}: no topic '{key}' with messages{where} (the bag "
                                   f"has {', '.join(present) or 'none'})")
            by_topic = {topic: key for key, topic in chosen.items()}
            connections = [c for c in reader.connections if c.topic in by_topic]
            times: dict[str, list[int]] = {key: [] for key in chosen}
            raw: dict[str, list[bytes]] = {key: [] for key in chosen}
            types: dict[str, str] = {}
            for connection, timestamp, data in reader.messages(connections=connections):
                key = by_topic[connection.topic]
                times[key].append(timestamp)
                raw[key].append(bytes(data))
                types[key] = connection.msgtype
            return {key: (np.array(times[key], dtype=np.int64),
                          _values(reader, raw[key], types[key], chosen[key]))
                    for key in chosen}
    except BagError:
        raise
    except (AnyReaderError, OSError, ValueError, KeyError) as error:
        raise BagError(f"{path}: not a readable rosbag2 bag ({error})") from None
    except Exception as error:  # rosbags' storage plugins raise their own error types
        raise BagError(f"{path}: not a readable rosbag2 bag ({type(error).__name__}: "
                       f"{error})") from None


def _values(reader, payloads: list[bytes], msgtype: str, topic: str) -> np.ndarray:
    """Float values of the messages: bulk for plain little-endian CDR Float64 payloads."""
    if payloads and all(len(p) == 12 and p[:4] == topics.CDR_LE for p in payloads) \
            and msgtype == topics.FLOAT64:
        return np.frombuffer(b"".join(payloads), dtype=[("cdr", "V4"), ("value", "<f8")])[
            "value"].copy()
    values = np.empty(len(payloads))
    for k, payload in enumerate(payloads):
        try:
            message = reader.deserialize(payload, msgtype)
            values[k] = float(message.data)
        except (AttributeError, TypeError, ValueError) as error:
            raise BagError(f"topic {topic}: message {k} of type {msgtype} has no numeric "
                           f"'data' field ({type(error).__name__})") from None
        except Exception as error:  # rosbags' deserialisers raise their own error types
            raise BagError(f"topic {topic}: message {k} of type {msgtype} cannot be decoded "
                           f"({error})") from None
    return values


def read_record(path: str | Path, namespace: str | None = None, grid: str = "auto"):
    """The bag's signals on one grid, ready to identify from (``core.identify.Record``)."""
    streams = read_signals(path, namespace)
    return pair_streams(str(path), streams[topics.CURRENT], streams[topics.CONTRACTION],
                        streams.get(topics.TEMPERATURE), grid=grid)
