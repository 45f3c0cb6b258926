"""MCAP bags: rosbag2 conventions, offline evaluation equal to the in-process cost, fast bulk
reading checked against the mcap library's own reader, and every fault a clear error."""

import json
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from commands import one_line_error, sma_rig
from same import assert_same_metrics

from sma_nodes import topics
from sma_nodes.bags.evaluate import evaluate_bag
from sma_nodes.bags.reader import read_bag
from sma_nodes.bags.writer import BagWriter
from sma_nodes.core import Gains, RunConfig, SquareWave, simulate

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "bags" / "sample_run"
CONFIG = RunConfig(SquareWave(0.125, 2), Gains(5.3877, 4.577, 5.1752))


def record(path, config=CONFIG, chunk_size=64 * 1024):
    with BagWriter(path, config, chunk_size=chunk_size) as writer:
        result = simulate(config, sink=writer.write_chunk, response=True)
    return result


@pytest.mark.quick
def test_evaluate_equals_the_in_process_cost(tmp_path):
    result = record(tmp_path / "run")
    evaluation = evaluate_bag(tmp_path / "run")
    for key, value in result.costs.as_dict().items():
        assert getattr(evaluation.costs, key) == pytest.approx(value, rel=1e-12)
    assert evaluation.samples == result.steps + 1
    # the step-response metrics of the bag are those of the run (streamed in chunks)
    assert_same_metrics(evaluation.response, simulate(CONFIG, response=True).response)


def test_sample_bag_evaluates_to_its_recomputed_run():
    """The committed sample bag equals a fresh in-process run of the configuration stored in
    it."""
    evaluation = evaluate_bag(SAMPLE)
    config = RunConfig.from_dict(evaluation.config)
    local = simulate(config, response=True)
    for key, value in local.costs.as_dict().items():
        assert getattr(evaluation.costs, key) == pytest.approx(value, rel=1e-12)


@pytest.mark.quick
def test_rosbag2_conventions(tmp_path):
    from mcap.reader import make_reader

    record(tmp_path / "run")
    info = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    bag = info["rosbag2_bagfile_information"]
    assert bag["storage_identifier"] == "mcap" and bag["relative_file_paths"] == ["run_0.mcap"]
    names = {t["topic_metadata"]["name"]: t for t in bag["topics_with_message_count"]}
    assert set(names) == {"/clock", "/reference", "/current", "/contraction", "/temperature",
                          "/wire/contraction", "/wire/temperature", "/wire/current"}
    assert all(t["message_count"] == 2 * 2 * 1300 + 1 for t in names.values())
    with open(tmp_path / "run" / "run_0.mcap", "rb") as handle:
        reader = make_reader(handle)
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2"
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            "std_msgs/msg/Float64": "ros2msg", "rosgraph_msgs/msg/Clock": "ros2msg"}
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert "reliability: reliable" in channel.metadata["offered_qos_profiles"]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        config = json.loads(metadata["sma_nodes.run"]["config"])
        assert config["controller"] == {"name": "pid", "kp": 5.3877, "ki": 4.577, "kd": 5.1752}
        assert config["scheme"]["name"] == "v-fd" and "package_version" in metadata["sma_nodes.run"]


def test_bulk_reader_agrees_with_the_mcap_library(tmp_path):
    from mcap.reader import make_reader

    record(tmp_path / "run")
    fast = read_bag(tmp_path / "run")
    expected: dict[str, list] = {}
    with open(tmp_path / "run" / "run_0.mcap", "rb") as handle:
        for _schema, channel, message in make_reader(handle).iter_messages():
            if channel.topic == "/clock":
                sec, nsec = struct.unpack_from("<iI", message.data, 4)
                value = sec * 1_000_000_000 + nsec
            else:
                value = struct.unpack_from("<d", message.data, 4)[0]
            expected.setdefault(channel.topic, []).append((message.log_time, value))
    for topic, rows in expected.items():
        channel = fast.channels[topic]
        np.testing.assert_array_equal(channel.times(), [t for t, _ in rows])
        if topic != "/clock":
            np.testing.assert_array_equal(channel.values(), [v for _, v in rows])


def test_identical_runs_give_identical_message_data(tmp_path):
    record(tmp_path / "a")
    record(tmp_path / "b")
    a, b = read_bag(tmp_path / "a"), read_bag(tmp_path / "b")
    for topic in a.channels:
        np.testing.assert_array_equal(a.channels[topic].times(), b.channels[topic].times())
        np.testing.assert_array_equal(np.concatenate(a.channels[topic].payload),
                                      np.concatenate(b.channels[topic].payload))


def test_killed_writer_leaves_its_complete_chunks_readable(tmp_path):
    """A writer that dies mid-run (no summary, no footer): every complete chunk is read; the
    loss is at most the chunk being filled plus the cut one."""
    code = ("import os, sys\n"
            "from sma_nodes.bags.writer import BagWriter\n"
            "from sma_nodes.core import Gains, RunConfig, SquareWave, simulate\n"
            "config = RunConfig(SquareWave(0.125, 2), Gains(5.3877, 4.577, 5.1752))\n"
            "writer = BagWriter(sys.argv[1], config, chunk_size=16 * 1024)\n"
            "seen = [0]\n"
            "def sink(part):\n"
            "    writer.write_chunk(part)\n"
            "    seen[0] += len(part)\n"
            "simulate(config, sink=sink, chunk_steps=1000)\n"
            "writer._file.flush()\n"
            "os._exit(0)\n")  # dies without finishing the file
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "cut")], check=True, timeout=120)
    with pytest.raises(Exception, match="truncated"):
        read_bag(tmp_path / "cut")
    partial = read_bag(tmp_path / "cut", allow_truncated=True)
    assert partial.truncated and partial.chunks > 5
    count = partial.topic("contraction").count()
    messages_per_chunk = 16 * 1024 // 43 + 1
    assert 5201 - count <= 2 * messages_per_chunk, count
    times = partial.topic("contraction").times()
    assert (np.diff(times) > 0).all() and times[0] == 0


def test_evaluate_cli_on_the_sample_bag():
    result = sma_rig("evaluate", str(SAMPLE), "--json")
    data = json.loads(result.stdout)
    assert data["steps"] == 4400 and data["j2_normalized"] is not None
    mcap = sma_rig("evaluate", str(SAMPLE / "sample_run_0.mcap"), "--json")
    assert json.loads(mcap.stdout)["j1"] == data["j1"]


@pytest.mark.quick
@pytest.mark.parametrize("damage, fragment", [
    ("truncate", "truncated"),
    ("garbage", "not an MCAP file"),
    ("flip", "corrupt"),
    ("missing", "no such bag"),
])
def test_damaged_bags_give_one_line_errors(tmp_path, damage, fragment):
    bag = tmp_path / "bag"
    shutil.copytree(SAMPLE, bag)
    path = bag / "sample_run_0.mcap"
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"this is not a bag" * 100)
    elif damage == "flip":  # zero 64 bytes inside a chunk's messages (not an unread index)
        from mcap.reader import make_reader

        with open(path, "rb") as handle:
            chunk = make_reader(handle).get_summary().chunk_indexes[1]
        middle = chunk.chunk_start_offset + chunk.chunk_length // 2
        data[middle:middle + 64] = bytes(64)
        path.write_bytes(data)
    else:
        shutil.rmtree(bag)
    one_line_error(sma_rig("evaluate", str(bag), ok=False), fragment)


def test_bag_missing_a_topic_is_an_error(tmp_path):
    writer = BagWriter(tmp_path / "bag", CONFIG)
    result = simulate(CONFIG, keep_trajectory=True)
    trj = result.trajectory
    payloads = dict(zip(trj.t_ns.tolist(), trj.contraction.tolist(), strict=True))
    from sma_nodes.bags.writer import encode_clock, encode_float64

    for (t, _), clock, y in zip(payloads.items(), encode_clock(trj.t_ns),
                                encode_float64(trj.contraction), strict=True):
        writer.write(topics.CLOCK, t, clock)
        writer.write(topics.CONTRACTION, t, y)
    writer.close()
    one_line_error(sma_rig("evaluate", str(tmp_path / "bag"), ok=False), "no topic 'reference'")


def test_writer_refuses_to_overwrite_a_bag(tmp_path):
    record(tmp_path / "run")
    with pytest.raises(Exception, match="not empty"):
        BagWriter(tmp_path / "run", CONFIG)
