"""The lean MCAP writer writes, byte for byte, what the ``mcap`` library's ``Writer`` writes for
the same calls: random sequences of schemas, channels, messages (times out of order too) and
metadata, with chunks small enough to close often; and a real bag through ``BagWriter``. After
a failed write it writes nothing more."""

import io

from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from sma_nodes.bags.mcap_writer import LeanWriter

call = st.one_of(
    st.tuples(st.just("message"), st.integers(0, 5), st.integers(0, 2**40),
              st.binary(max_size=40), st.integers(0, 2**32 - 1)),
    st.tuples(st.just("metadata"), st.text(max_size=8),
              st.dictionaries(st.text(max_size=5), st.text(max_size=5), max_size=3)),
    st.tuples(st.just("channel"), st.text(max_size=12)),
    st.tuples(st.just("schema"), st.text(max_size=12)),
)


def _write(writer, calls) -> None:
    writer.start(profile="ros2", library="test")
    schemas = [writer.register_schema("std_msgs/msg/Float64", "ros2msg", b"float64 data"),
               writer.register_schema("rosgraph_msgs/msg/Clock", "ros2msg", b"time clock")]
    channels = [writer.register_channel("/clock", "cdr", schemas[1],
                                        {"offered_qos_profiles": "- history: keep_all"})]
    for item in calls:
        if item[0] == "message":
            _, which, t, data, sequence = item
            writer.add_message(channels[which % len(channels)], t, data, t + 1, sequence)
        elif item[0] == "metadata":
            writer.add_metadata(item[1], item[2])
        elif item[0] == "schema":
            schemas.append(writer.register_schema(item[1], "ros2msg", item[1].encode()))
        else:
            channels.append(writer.register_channel(item[1], "cdr", schemas[-1]))
    writer.finish()


@settings(max_examples=60, deadline=None)
@given(calls=st.lists(call, max_size=400), chunk_size=st.sampled_from([64, 300, 4096]))
def test_the_lean_writer_writes_what_the_mcap_library_writes(calls, chunk_size):
    ours, theirs = io.BytesIO(), io.BytesIO()
    _write(LeanWriter(ours, chunk_size=chunk_size), calls)
    _write(Writer(theirs, chunk_size=chunk_size, compression=CompressionType.ZSTD), calls)
    assert ours.getvalue() == theirs.getvalue()


def test_a_bag_of_many_chunks_reads_back_with_the_mcap_reader():
    """Thousands of messages over many chunks, read back through the summary's chunk and
    message indexes by the library's reader: every message, in time order."""
    stream = io.BytesIO()
    writer = LeanWriter(stream, chunk_size=4096)
    writer.start(profile="ros2", library="test")
    schema = writer.register_schema("std_msgs/msg/Float64", "ros2msg", b"float64 data")
    channels = [writer.register_channel(f"/t{k}", "cdr", schema) for k in range(3)]
    for k in range(6000):
        writer.add_message(channels[k % 3], 1000 * k, k.to_bytes(8, "little"), 1000 * k, k)
    writer.finish()
    stream.seek(0)
    reader = make_reader(stream)
    summary = reader.get_summary()
    assert summary.statistics.message_count == 6000 and len(summary.chunk_indexes) > 50
    got = [(message.log_time, message.data) for _, _, message in reader.iter_messages()]
    assert got == [(1000 * k, k.to_bytes(8, "little")) for k in range(6000)]


def test_a_run_written_by_bag_writer_is_the_bag_the_mcap_library_writes(tmp_path,
                                                                       monkeypatch):
    """A whole run (run record, eight topics, rosbag2 metadata) through ``BagWriter``: the
    file equals the one ``BagWriter`` wrote with the ``mcap`` library's ``Writer``."""
    from sma_nodes.bags import writer as bag_writer
    from sma_nodes.core import Gains, RunConfig, SquareWave, simulate

    config = RunConfig(SquareWave(0.25, 1), Gains(1.1477, 0.4265, 1.346))
    run = simulate(config, keep_trajectory=True)

    def record(path):
        with bag_writer.BagWriter(path, config=config) as bag:
            bag.write_chunk(run.trajectory)
        return bag.file_path.read_bytes()

    ours = record(tmp_path / "lean" / "run")  # the same name: the metadata holds it
    monkeypatch.setattr(bag_writer, "LeanWriter", lambda stream, chunk_size: Writer(
        stream, chunk_size=chunk_size, compression=CompressionType.ZSTD))
    assert ours == record(tmp_path / "library" / "run")


class _FullDisk(io.BytesIO):
    """A stream that takes ``room`` bytes, then fails as a full disk does."""

    def __init__(self, room: int) -> None:
        super().__init__()
        self.room = room

    def write(self, data) -> int:
        if self.tell() + len(data) > self.room:
            raise OSError(28, "No space left on device")
        return super().write(data)


def test_after_a_failed_write_the_lean_writer_writes_nothing_more():
    """A full disk mid-run: the failing write raises, and so does every later call (a
    message, metadata, the finish), with the same error and no byte more in the file: the
    file ends where it tore, for ``sma-rig bag recover``."""
    import pytest

    stream = _FullDisk(5000)
    writer = LeanWriter(stream, chunk_size=1024)
    writer.start(profile="ros2", library="test")
    channel = writer.register_channel("/t", "cdr", writer.register_schema("s", "ros2msg", b""))
    with pytest.raises(OSError) as failed:
        for k in range(10_000):
            writer.add_message(channel, k, bytes(12), k, k)
    size = stream.tell()
    for call in (lambda: writer.add_message(channel, 1, bytes(12), 1),
                 lambda: writer.add_metadata("m", {}), writer.finish):
        with pytest.raises(OSError) as again:
            call()
        assert again.value is failed.value
    assert stream.tell() == size and size <= 5000
