"""Bags as Jazzy's rosbag2 writes them, checked against rosbags (an independent rosbag2
library) and the mcap library; bags the project did not write - built here with rosbags: MCAP
and SQLite3, split, compressed, under a foreign namespace, without our run record, stamped on
the step grid or at receipt with jitter and an epoch offset - scored by `evaluate`; unfinished
bags rebuilt by `sma-rig bag recover`."""

import hashlib
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import yaml
from commands import one_line_error, sma_rig
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_typestore

from sma_nodes import topics
from sma_nodes.bags.evaluate import evaluate_bag
from sma_nodes.bags.reader import read_bag
from sma_nodes.bags.writer import BagWriter
from sma_nodes.core import Gains, RunConfig, SquareWave, simulate

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
CONFIG = RunConfig(SquareWave(0.25, 2), Gains(1.1477, 0.4265, 1.346))
INFINITE = QosTime(9223372036, 854775807)
RIG_QOS = Qos(QosHistory.KEEP_ALL, 1000, QosReliability.RELIABLE, QosDurability.VOLATILE,
              INFINITE, INFINITE, QosLiveliness.AUTOMATIC, INFINITE, False)
SIGNALS = ("contraction", "temperature", "reference", "current")


@pytest.fixture(scope="module")
def run():
    return simulate(CONFIG, keep_trajectory=True, response=True)


def serialize(kind: str, value) -> bytes:
    """A message serialized by rosbags (not by our code)."""
    if kind == topics.CLOCK_TYPE:
        time = TYPESTORE.types["builtin_interfaces/msg/Time"](sec=int(value // 10**9),
                                                              nanosec=int(value % 10**9))
        message = TYPESTORE.types[kind](clock=time)
    else:
        message = TYPESTORE.types[kind](data=float(value))
    return bytes(TYPESTORE.serialize_cdr(message, kind))


def write_rosbags(path, trajectory, namespace="/lab/rig_a", storage=StoragePlugin.MCAP,
                  clock=True, stamps=None, compression=CompressionMode.NONE, steps=None,
                  wire=False):
    """The run as a bag written by rosbags: topics under ``namespace``, no run record;
    ``stamps`` maps a topic to its log times (default: the sim time of each step); ``wire``:
    the wire's true state too (``wire/*``, as our rig records it; another rig has none)."""
    chosen = slice(None) if steps is None else steps
    names = [*SIGNALS, *(topics.WIRE_SIGNALS if wire else ())]
    series = {name: (trajectory.wire(name.removeprefix("wire/")) if name.startswith("wire/")
                     else getattr(trajectory, name))[chosen] for name in names}
    grid = trajectory.t_ns[chosen]
    rows = []
    writer = Writer(path, version=9, storage_plugin=storage)
    if compression != CompressionMode.NONE:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        if clock:
            connection = writer.add_connection("/clock", topics.CLOCK_TYPE, typestore=TYPESTORE,
                                               offered_qos_profiles=[RIG_QOS])
            rows += [(t, 0, connection, serialize(topics.CLOCK_TYPE, t)) for t in grid.tolist()]
        for order, name in enumerate(names, start=1):
            connection = writer.add_connection(f"{namespace}/{name}", topics.FLOAT64,
                                               typestore=TYPESTORE,
                                               offered_qos_profiles=[RIG_QOS])
            times = (stamps or {}).get(name, grid)
            rows += [(int(t), order, connection, serialize(topics.FLOAT64, v))
                     for t, v in zip(times.tolist(), series[name].tolist(), strict=True)]
        for t, _order, connection, data in sorted(rows, key=lambda row: row[:2]):
            writer.write(connection, t, data)
    return path


def assert_costs(result, expected, rel):
    for key, value in expected.as_dict().items():
        if value is None:
            assert result[key] is None
        else:
            assert result[key] == pytest.approx(value, rel=rel, abs=1e-12), key


# ---------------------------------------------------------------- writing, as Jazzy does

def test_metadata_equals_what_rosbags_writes_for_the_same_topics_and_qos(tmp_path, run):
    ours = tmp_path / "ours"
    with BagWriter(ours, CONFIG, namespace="/lab/rig_a") as writer:
        writer.write_chunk(run.trajectory)
    theirs = write_rosbags(tmp_path / "theirs", run.trajectory, wire=True)
    mine = yaml.safe_load((ours / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    other = yaml.safe_load((theirs / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert set(mine) == set(other)
    assert mine["version"] == other["version"] == 9
    for key in ("storage_identifier", "duration", "starting_time", "message_count",
                "compression_format", "compression_mode", "custom_data"):
        assert mine[key] == other[key], key
    assert mine["ros_distro"] == "jazzy"
    assert len(mine["files"]) == 1 and set(mine["files"][0]) == set(other["files"][0])
    assert mine["relative_file_paths"] == ["ours_0.mcap"]
    by_name = {t["topic_metadata"]["name"]: t for t in other["topics_with_message_count"]}
    for topic in mine["topics_with_message_count"]:
        assert topic == by_name[topic["topic_metadata"]["name"]]
        assert isinstance(topic["topic_metadata"]["offered_qos_profiles"], list)
        kind = topic["topic_metadata"]["type"]
        assert topic["topic_metadata"]["type_description_hash"] == TYPESTORE.hash_rihs01(kind)
    assert set(by_name) == {t["topic_metadata"]["name"] for t in mine["topics_with_message_count"]}


def test_mcap_has_the_rosbag2_record_and_channel_hashes_and_two_readers_agree(tmp_path, run):
    from mcap.reader import make_reader

    bag = tmp_path / "ours"
    with BagWriter(bag, CONFIG) as writer:
        writer.write_chunk(run.trajectory)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["topics_with_message_count"]}
    with open(bag / "ours_0.mcap", "rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        for channel in summary.channels.values():
            kind = summary.schemas[channel.schema_id].name
            assert channel.metadata["topic_type_hash"] == TYPESTORE.hash_rihs01(kind)
            assert yaml.safe_load(channel.metadata["offered_qos_profiles"]) == [
                dict(t["topic_metadata"]["offered_qos_profiles"][0])
                for t in info["topics_with_message_count"]][:1]
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        assert yaml.safe_load(records["rosbag2"]["serialized_metadata"]) == info
        mcap_counts: dict[str, int] = {}
        for _schema, channel, _message in reader.iter_messages():
            mcap_counts[channel.topic] = mcap_counts.get(channel.topic, 0) + 1
    rosbags_counts: dict[str, int] = {}
    with Reader(bag) as reader:
        for connection in reader.connections:
            assert connection.digest == TYPESTORE.hash_rihs01(connection.msgtype)
            assert connection.ext.offered_qos_profiles == [RIG_QOS]
        for connection, _t, raw in reader.messages():
            rosbags_counts[connection.topic] = rosbags_counts.get(connection.topic, 0) + 1
            TYPESTORE.deserialize_cdr(raw, connection.msgtype)
    ours = {t: c.count() for t, c in read_bag(bag).channels.items()}
    assert mcap_counts == rosbags_counts == ours == counts
    assert sum(counts.values()) == len(topics.RECORDED) * len(run.trajectory)


def test_rclpy_reports_the_type_hashes_we_write(ros):
    """rclpy's endpoint ``topic_type_hash`` = what we write = what rosbags computes."""
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    from sma_nodes.nodes.base import DATA_QOS

    context, _executor = ros
    node = Node("hash_probe", context=context)
    node.create_publisher(Float64, "probe", DATA_QOS)
    node.create_publisher(Clock, "/clock", DATA_QOS)
    for topic, kind in (("/probe", topics.FLOAT64), ("/clock", topics.CLOCK_TYPE)):
        (info,) = node.get_publishers_info_by_topic(topic)
        assert str(info.topic_type_hash) == topics.TYPE_HASHES[kind] == TYPESTORE.hash_rihs01(
            kind)
    node.destroy_node()


# ---------------------------------------------------------------- evaluating other writers' bags

@pytest.mark.parametrize("storage, compression, clock", [
    (StoragePlugin.MCAP, CompressionMode.STORAGE, True),  # zstd chunks
    (StoragePlugin.MCAP, CompressionMode.NONE, False),
    (StoragePlugin.SQLITE3, CompressionMode.NONE, True),
    (StoragePlugin.SQLITE3, CompressionMode.MESSAGE, False),
])
def test_grid_stamped_foreign_bags_score_as_the_in_process_run(tmp_path, run, storage,
                                                              compression, clock):
    bag = write_rosbags(tmp_path / "foreign", run.trajectory, storage=storage, clock=clock,
                        compression=compression)
    result = json.loads(sma_rig("evaluate", str(bag), "--json").stdout)
    assert_costs(result, run.costs, 1e-9)
    inferred = result["inferred"]
    assert inferred["stamping"] == "grid" and inferred["run_record"] is False
    assert inferred["topics"]["reference"] == "/lab/rig_a/reference"
    assert inferred["topics"]["clock"] == ("/clock" if clock else None)
    assert inferred["samples"] == len(run.trajectory)
    assert inferred["recovered_reference"] == CONFIG.reference.describe()
    assert result["reference"] == CONFIG.reference.describe()


def test_a_fixed_step_rig_whose_grid_misses_the_switch_times(tmp_path):
    """A rig sampling at a uniform 1 kHz (0.3 Hz: the switch times, k x 1.6667 s, fall between
    samples): the wave is still recovered, the switch samples are re-timed and it says so;
    the costs are within 0.1 % of the in-process run's (y interpolated onto the 1 ms grid)."""
    from sma_nodes.core import Scheme
    from sma_nodes.core.simulate import Trajectory

    config = RunConfig(SquareWave(0.3, 2), CONFIG.gains, scheme=Scheme("fd", dt=0.001))
    local = simulate(config, keep_trajectory=True, response=True)
    fine = local.trajectory
    grid = np.append(np.arange(0, fine.t_ns[-1], 1_000_000), fine.t_ns[-1])
    sampled = Trajectory(grid, config.reference.values(grid),
                         *(np.interp(grid, fine.t_ns, getattr(fine, name))
                           for name in ("contraction", "temperature", "current")))
    result = json.loads(sma_rig("evaluate", str(write_rosbags(tmp_path / "khz", sampled)),
                                "--json").stdout)
    assert_costs(result, local.costs, 1e-3)
    assert result["inferred"]["switch_samples"] == "re-timed onto the switch times"
    assert result["reference"] == config.reference.describe()


def test_split_bag_reads_every_file(tmp_path, run):
    """A bag of two files (relative_file_paths), each written by rosbags."""
    half = len(run.trajectory) // 2
    first = write_rosbags(tmp_path / "a", run.trajectory, steps=slice(0, half))
    second = write_rosbags(tmp_path / "b", run.trajectory, steps=slice(half, None))
    bag = tmp_path / "split"
    bag.mkdir()
    shutil.copy(first / "a.mcap", bag / "split_0.mcap")
    shutil.copy(second / "b.mcap", bag / "split_1.mcap")
    info = yaml.safe_load((first / "metadata.yaml").read_text())
    later = yaml.safe_load((second / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    body = info["rosbag2_bagfile_information"]
    body["relative_file_paths"] = ["split_0.mcap", "split_1.mcap"]
    body["files"] = [dict(body["files"][0], path="split_0.mcap"),
                     dict(later["files"][0], path="split_1.mcap")]
    body["message_count"] += later["message_count"]
    body["duration"]["nanoseconds"] = int(run.trajectory.t_ns[-1])
    (bag / "metadata.yaml").write_text(yaml.safe_dump(info))
    assert read_bag(bag).topic("contraction").count() == len(run.trajectory)
    with Reader(bag) as reader:  # rosbags agrees that this is one bag
        assert sum(1 for _ in reader.messages()) == 5 * len(run.trajectory)  # no wire/*
    result = json.loads(sma_rig("evaluate", str(bag), "--json").stdout)
    assert_costs(result, run.costs, 1e-9)
    assert result["inferred"]["files"] == 2


def test_receipt_stamped_bag_scores_within_one_percent(tmp_path, run):
    """As `ros2 bag record` stamps a rig it does not share a clock with: wall-clock receipt
    times (an epoch offset, 0.3 ms latency with 0.1 ms jitter, per topic), no /clock."""
    rng = np.random.default_rng(7)
    epoch = 1_765_000_000_123_456_789
    stamps = {}
    for name in SIGNALS:
        latency = np.clip(rng.normal(300_000, 100_000, len(run.trajectory)), 50_000, None)
        stamps[name] = np.maximum.accumulate(run.trajectory.t_ns + epoch
                                             + latency.astype(np.int64))
    bag = write_rosbags(tmp_path / "receipt", run.trajectory, clock=False, stamps=stamps)
    result = json.loads(sma_rig("evaluate", str(bag), "--json").stdout)
    assert_costs(result, run.costs, 0.01)
    inferred = result["inferred"]
    assert inferred["stamping"] == "receipt" and "k-th" in inferred["pairing"]
    assert inferred["time_origin_ns"] == int(stamps["reference"][0])
    assert inferred["recovered_reference"] == CONFIG.reference.describe()
    assert inferred["topics"]["clock"] is None


def test_namespace_picks_one_of_two_rigs_and_options_are_checked(tmp_path, run):
    bag = tmp_path / "two"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for namespace, scale in (("/rig1", 1.0), ("/rig2", 0.5)):
            for name in SIGNALS:
                connection = writer.add_connection(f"{namespace}/{name}", topics.FLOAT64,
                                                   typestore=TYPESTORE)
                values = getattr(run.trajectory, name) * (scale if name != "reference" else 1)
                for t, v in zip(run.trajectory.t_ns.tolist(), values.tolist(), strict=True):
                    writer.write(connection, t, serialize(topics.FLOAT64, v))
    one_line_error(sma_rig("evaluate", str(bag), ok=False), "--namespace")
    result = json.loads(sma_rig("evaluate", str(bag), "--namespace", "/rig1", "--json").stdout)
    assert_costs(result, run.costs, 1e-9)
    explicit = json.loads(sma_rig("evaluate", str(bag), "--reference-topic", "/rig2/reference",
                                  "--contraction-topic", "/rig1/contraction", "--json").stdout)
    assert explicit["j1"] == result["j1"]
    one_line_error(sma_rig("evaluate", str(bag), "--namespace", "/rig1", "--frequency",
                           "0.5", ok=False), "does not match the recorded one")
    same = json.loads(sma_rig("evaluate", str(bag), "--namespace", "/rig1", "--frequency",
                              "0.25", "--cycles", "2", "--json").stdout)
    assert same["j1"] == result["j1"] and "options" in same["inferred"]["reference_source"]


def test_run_record_is_cross_checked_with_the_recorded_reference(tmp_path, run):
    bag = tmp_path / "lying"
    other = RunConfig(SquareWave(0.125, 1), CONFIG.gains)
    with BagWriter(bag, other) as writer:
        writer.write_chunk(run.trajectory)
    one_line_error(sma_rig("evaluate", str(bag), ok=False), "does not match the recorded one")


# ---------------------------------------------------------------- crash-safe bags

KILLED_WRITER = """
import os, signal, sys
from sma_nodes.bags.writer import BagWriter
from sma_nodes.core import Gains, RunConfig, SquareWave, simulate
config = RunConfig(SquareWave(0.25, 2), Gains(1.1477, 0.4265, 1.346))
writer = BagWriter(sys.argv[1], config, chunk_size=16 * 1024)
if int(sys.argv[2]) < 0:  # before the first chunk: a header and nothing else
    print(0, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
written = [0]
def sink(part):
    writer.write_chunk(part)
    written[0] += 8 * len(part)  # the 8 recorded topics
    if written[0] > int(sys.argv[2]):
        print(written[0], flush=True)
        os.kill(os.getpid(), signal.SIGKILL)  # no summary, no footer, no metadata.yaml
simulate(config, sink=sink, chunk_steps=97)
"""


@pytest.mark.parametrize("kill_after", [-1, 4800, 19200])  # 8 messages a step
def test_killed_recorder_bag_is_recovered_losing_at_most_the_chunk_being_written(tmp_path,
                                                                                 kill_after):
    from mcap.reader import make_reader

    bag = tmp_path / "cut"
    killed = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(bag), str(kill_after)],
                            capture_output=True, text=True, timeout=300)
    assert killed.returncode == -9, killed.stderr
    written = int(killed.stdout.split()[-1])
    assert not (bag / "metadata.yaml").exists()
    one_line_error(sma_rig("evaluate", str(bag), ok=False), f"sma-rig bag recover {bag}")
    before = hashlib.sha256((bag / "cut_0.mcap").read_bytes()).hexdigest()

    report = json.loads(sma_rig("bag", "recover", str(bag), "--json").stdout)
    fixed = tmp_path / "cut_recovered"
    assert report["bag"] == str(fixed)
    messages_per_chunk = 16 * 1024 // 43 + 1  # a 43-byte record per message
    assert 0 <= written - report["messages"] <= messages_per_chunk
    assert hashlib.sha256((bag / "cut_0.mcap").read_bytes()).hexdigest() == before
    assert sorted(p.name for p in bag.iterdir()) == ["cut_0.mcap"]
    with open(fixed / "cut_recovered_0.mcap", "rb") as handle:
        reader = make_reader(handle)
        assert reader.get_summary() is not None  # footer and summary
        count = sum(1 for _ in reader.iter_messages())
        records = {m.name: m.metadata for m in reader.iter_metadata()}
    assert count == report["messages"] and "rosbag2" in records and "sma_nodes.run" in records
    with Reader(fixed) as reader:  # rosbags opens it as a complete bag
        assert reader.message_count == count
    recovered = read_bag(fixed)
    assert not recovered.truncated
    if not written:  # killed before its first chunk: a complete bag of no message
        assert count == 0
        one_line_error(sma_rig("evaluate", str(fixed), ok=False), "nothing to score")
        return
    times = recovered.topic("contraction").times()
    assert times[0] == 0 and (np.diff(times) > 0).all()
    one_line_error(sma_rig("bag", "recover", str(bag), ok=False), "exists")
    one_line_error(sma_rig("bag", "recover", str(fixed), "--out", str(tmp_path / "x"),
                           ok=False), "nothing to recover")
    # evaluate scores its whole cycles: equal to a run of that many cycles in process (a run is
    # causal); a bag cut in its first cycle holds nothing to score
    steps_per_cycle = 2200  # 4 s at the thesis's 1.8 ms step (v-fd lands on every switch)
    if written // 5 < steps_per_cycle:
        one_line_error(sma_rig("evaluate", str(fixed), ok=False), "nothing to score")
        return
    scored = json.loads(sma_rig("evaluate", str(fixed), "--json").stdout)
    cycles = scored["reference"]["cycles"]
    assert cycles == (report["topics"]["/reference"] - 1) // steps_per_cycle
    assert scored["inferred"]["partial"].endswith("(the run record's run had 2)")
    alone = simulate(RunConfig(SquareWave(0.25, cycles), Gains(1.1477, 0.4265, 1.346))).costs
    assert scored["j1"] == pytest.approx(alone.j1, rel=1e-12)
    assert scored["j3"] == pytest.approx(alone.j3, rel=1e-12)


def test_a_finished_bag_and_a_foreign_one_both_evaluate_through_the_library(tmp_path, run):
    bag = write_rosbags(tmp_path / "lib", run.trajectory, namespace="/x/y/z")
    evaluation = evaluate_bag(bag)
    assert evaluation.config is None and evaluation.inferred["stamping"] == "grid"
    assert evaluation.costs.j1 == pytest.approx(run.costs.j1, rel=1e-9)


def test_the_sample_bag_and_the_foxglove_layout_are_current():
    """bags/sample_run is in today's format (QoS lists, no YAML aliases, RIHS01 hashes, the
    rosbag2 record); the installed layout file is the one `sma-rig bag layout` writes."""
    from pathlib import Path

    from sma_nodes.bags.foxglove import layout

    repo = Path(__file__).resolve().parents[1]
    text = (repo / "bags" / "sample_run" / "metadata.yaml").read_text()
    assert "&id" not in text
    info = yaml.safe_load(text)["rosbag2_bagfile_information"]
    for topic in info["topics_with_message_count"]:
        meta = topic["topic_metadata"]
        assert meta["offered_qos_profiles"][0]["deadline"] == {"sec": 9223372036,
                                                               "nsec": 854775807}
        assert meta["type_description_hash"] == TYPESTORE.hash_rihs01(meta["type"])
    assert "rosbag2" in read_bag(repo / "bags" / "sample_run").metadata
    installed = repo / "src" / "sma_nodes" / "share" / "foxglove" / "sma_rig.json"
    assert installed.read_text() == layout("")
    document = json.loads(layout("/rig1"))
    paths = {p["value"] for panel in document["configById"].values() for p in panel["paths"]}
    assert paths == {f"/rig1/{name}.data" for name in SIGNALS}
    assert document["configById"]["Plot!map"]["xAxisPath"]["value"] == "/rig1/temperature.data"
