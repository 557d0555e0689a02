"""``etoc recover`` and the crash-safe writer, on bags written by the real ``BagWriter``.

A bag is cut at every kind of offset a killed writer can leave (inside the header, at
and inside each chunk, inside the summary, one byte short of the end), recovered, and
read back by the independent readers: rosbags ``AnyReader``, ``mcap``'s indexed reader
with ``mcap-ros2-support`` decoding, and our own.
"""

from __future__ import annotations

import shutil
import signal
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from etoc_agent.records import writer as writer_module
from etoc_agent.records.model import RESULT_METADATA, RUN_METADATA
from etoc_agent.records.reader import read_bag
from etoc_agent.records.recover import recover
from etoc_agent.records.writer import BagWriter
from etoc_agent.ros.qos import CLOCK_QOS, qos_dict

CLOCK = "rosgraph_msgs/msg/Clock"
QOS = [qos_dict(CLOCK_QOS)]  # the QoS the supervisor records /clock with, as a dict
H = 0.01


def clock_cdr(tick: int) -> bytes:
    ns = round(tick * H * 1e9)
    return b"\x00\x01\x00\x00" + struct.pack("<iI", ns // 10**9, ns % 10**9)


def write_bag(directory: Path, n: int, result: bool = True) -> Path:
    bag = BagWriter(directory, sync_s=1e9)  # chunks close on size only: many of them
    bag.add_channel("/clock", CLOCK, QOS)
    run = {"scenario": "synthetic", "h": H, "agent_ids": [], "y_star": 0.0, "n_ticks": n}
    bag.add_metadata(RUN_METADATA, {**run, "clock_mode": "lockstep", "duration": n * H})
    for k in range(n):
        bag.write("/clock", clock_cdr(k), log_time_ns=10**9 + k)
    if result:
        bag.add_metadata(RESULT_METADATA, {"ended": "normal", "detail": "run completed"})
    bag.finish()
    return directory


def metadata_count(directory: Path) -> int:
    info = yaml.safe_load((directory / "metadata.yaml").read_text())
    return info["rosbag2_bagfile_information"]["message_count"]


def read_everything(directory: Path) -> list[bytes]:
    """All three readers; each must see the same messages, as many as metadata.yaml says."""
    from rosbags.highlevel import AnyReader

    with AnyReader([directory]) as reader:
        via_rosbags = []
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            via_rosbags.append(bytes(raw))
    with open(next(directory.glob("*.mcap")), "rb") as f:
        via_mcap = [bytes(m.data) for _, _, m in make_reader(f).iter_messages()]
    with open(next(directory.glob("*.mcap")), "rb") as f:
        decoded = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert via_rosbags == via_mcap and len(decoded) == len(via_mcap)
    if via_mcap:  # (a file cut inside its header holds no etoc.run record either)
        ours = read_bag(directory)
        assert ours.complete and len(ours.messages["/clock"]) == len(via_mcap)
    assert len(via_mcap) == metadata_count(directory)
    return via_mcap


def chunk_layout(mcap: Path) -> list[tuple[int, int]]:
    """(end offset, messages) of each chunk of a finished file, from its own index (every
    message has its own log time, so a chunk's time range counts its messages)."""
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        indexes = reader.get_summary().chunk_indexes
        times = [m.log_time for _, _, m in reader.iter_messages()]
    return [
        (
            i.chunk_start_offset + i.chunk_length,
            sum(1 for t in times if i.message_start_time <= t <= i.message_end_time),
        )
        for i in indexes
    ]


# Four chunks of 64 KiB (checked below): every kind of cut, at and inside each of them.
# (12 000 messages made 8 chunks, 19 cuts and 23 s of the suite, for the same kinds.)
MESSAGES = 6000


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    return write_bag(tmp_path_factory.mktemp("src") / "bag", MESSAGES)


def cut_offsets(mcap: Path) -> dict[str, int]:
    size = mcap.stat().st_size
    layout = chunk_layout(mcap)
    offsets = {"header": 20, "end-1": size - 1, "summary": (layout[-1][0] + size) // 2}
    for n, (end, _) in enumerate(layout):
        offsets[f"chunk{n}-end"] = end
        offsets[f"chunk{n}-middle"] = end - 900
    return offsets


def test_the_source_bag_has_several_chunks_and_reads_everywhere(finished):
    assert len(chunk_layout(next(finished.glob("*.mcap")))) >= 4
    assert len(read_everything(finished)) == MESSAGES


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_recovery_keeps_every_complete_chunk_at_every_cut(finished, tmp_path):
    mcap = next(finished.glob("*.mcap"))
    original = mcap.read_bytes()
    with open(mcap, "rb") as f:
        all_messages = [bytes(m.data) for _, _, m in make_reader(f).iter_messages()]
    layout = chunk_layout(mcap)
    with open(mcap, "rb") as f:
        indexes = make_reader(f).get_summary().metadata_indexes
    result_end = next(i.offset + i.length for i in indexes if i.name == RESULT_METADATA)
    for name, offset in cut_offsets(mcap).items():
        bag = tmp_path / name / "bag"
        shutil.copytree(finished, bag)
        (bag / mcap.name).write_bytes(original[:offset])
        done = recover(bag)
        messages = read_everything(bag)
        complete = sum(count for end, count in layout if end <= offset)
        assert len(messages) >= complete, name
        assert messages == all_messages[: len(messages)], name  # a prefix, in order
        assert done.messages == len(messages) and not done.reindexed_only
        if not messages:
            continue
        rec = read_bag(bag)
        assert rec.result is not None
        if offset < result_end:
            assert rec.result["ended"] == "cut short", name
            last = len(messages) - 1
            assert f"cut short at tick {last}, t = {last * H:g} s" in rec.result["detail"]


def test_a_torn_chunk_loses_at_most_itself(finished, tmp_path):
    """What of a torn chunk decodes depends on its zstd blocks (128 KiB): a 64 KiB chunk
    is one block, so in practice nothing of it; the chunks before it are all kept."""
    mcap = next(finished.glob("*.mcap"))
    layout = chunk_layout(mcap)
    end, count = layout[1]
    bag = tmp_path / "torn" / "bag"
    shutil.copytree(finished, bag)
    (bag / mcap.name).write_bytes(mcap.read_bytes()[: end - 200])
    done = recover(bag)
    assert done.complete_chunks == 1 and 0 <= done.torn_chunk_messages < count
    assert len(read_everything(bag)) == layout[0][1] + done.torn_chunk_messages


def test_an_intact_bag_is_only_reindexed_and_keeps_its_bytes(finished, tmp_path):
    bag = tmp_path / "intact"
    shutil.copytree(finished, bag)
    before = next(bag.glob("*.mcap")).read_bytes()
    (bag / "metadata.yaml").write_text("stale: true\n")
    done = recover(bag)
    assert done.reindexed_only and done.messages == MESSAGES
    assert next(bag.glob("*.mcap")).read_bytes() == before
    assert len(read_everything(bag)) == MESSAGES
    assert read_bag(bag).result["ended"] == "normal"


def test_recovering_twice_gives_the_same_bag(finished, tmp_path):
    bag = tmp_path / "twice"
    shutil.copytree(finished, bag)
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: chunk_layout(mcap)[2][0] + 5])
    first = recover(bag)
    second = recover(bag)
    assert second.reindexed_only and second.messages == first.messages


def test_the_final_metadata_is_in_place_before_the_footer(tmp_path, monkeypatch):
    """Never a finished MCAP beside a stale metadata.yaml: at every rewrite of
    metadata.yaml, the MCAP on disk has no end magic yet."""
    seen = []
    real = writer_module.write_bag_info

    def watched(directory, info):
        mcap = next(directory.glob("*.mcap"))
        data = mcap.read_bytes()
        finished = len(data) > 16 and data.endswith(b"\x89MCAP0\r\n")
        seen.append((info["rosbag2_bagfile_information"]["message_count"], finished))
        real(directory, info)

    monkeypatch.setattr(writer_module, "write_bag_info", watched)
    bag = write_bag(tmp_path / "bag", 3000)
    assert seen and not any(finished for _, finished in seen)
    assert seen[-1][0] == 3000 == metadata_count(bag)
    assert len(read_everything(bag)) == 3000


def test_metadata_says_what_is_on_disk_while_recording(tmp_path):
    bag = BagWriter(tmp_path / "live", sync_s=0.0)  # a sync at every message
    bag.add_channel("/clock", CLOCK, QOS)
    for k in range(5):
        bag.write("/clock", clock_cdr(k))
        assert metadata_count(tmp_path / "live") == k + 1
    bag.finish()


def test_inspect_into_a_closed_pipe_ends_quietly(finished):
    proc = subprocess.Popen(
        [sys.executable, "-m", "etoc_agent.cli.main", "inspect", str(finished), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # the reader is gone before the first line (`| head -0`)
    stderr = proc.stderr.read().decode()
    proc.wait(timeout=60)
    assert stderr == "" and proc.returncode == -signal.SIGPIPE


def test_version():
    done = subprocess.run(["etoc", "--version"], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.startswith("etoc 0.")


def test_of_a_torn_uncompressed_chunk_every_whole_record_is_kept(tmp_path):
    """The partial path itself: a chunk stored without compression, torn in its middle,
    gives back each of its records that is whole."""
    from mcap.writer import CompressionType, Writer

    from etoc_msgs_schema import definition

    bag = tmp_path / "bag"
    bag.mkdir()
    mcap = bag / "bag_0.mcap"
    with open(mcap, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=CompressionType.NONE)
        w.start(profile="ros2", library="test")
        schema = w.register_schema(CLOCK, "ros2msg", definition(CLOCK).encode())
        channel = w.register_channel("/clock", "cdr", schema, {})
        for k in range(400):
            w.add_message(channel, 10**9 + k, clock_cdr(k), 10**9 + k, k)
        w.finish()
    with open(mcap, "rb") as f:
        first, second = make_reader(f).get_summary().chunk_indexes[:2]
    cut = second.chunk_start_offset + second.chunk_length // 2
    mcap.write_bytes(mcap.read_bytes()[:cut])
    done = recover(bag)
    assert done.complete_chunks == 1 and done.torn_chunk_messages > 10
    with open(mcap, "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages()]
    assert times == [10**9 + k for k in range(len(times))]
    assert len(times) == done.messages > first.message_end_time - first.message_start_time + 1
