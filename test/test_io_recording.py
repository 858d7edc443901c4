"""BagWriter and repair_bag (io.recording), without ROS: what a killed recorder leaves is
repaired up to its last complete chunk."""
import struct

import pytest
from rosbags.highlevel import AnyReader

T0_NS = 1_000_000_000_000
DT_NS = 10_000_000


def _read_bag(path):
    with AnyReader([path]) as reader:
        return [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


def test_repair_truncated_mid_chunk_keeps_complete_chunks(tmp_path):
    """A file cut inside its last chunk keeps every earlier chunk (counted while writing)."""
    from kinetosis_ros.io.recording import BagWriter, repair_bag

    bag = tmp_path / "bag"
    writer = BagWriter(bag, chunk_bytes=2048)
    writer.add_topic("/fmss", "std_msgs/msg/Float64")
    payload = bytes([0, 1, 0, 0]) + struct.pack("<d", 1.5)  # CDR little-endian Float64
    flushes = []  # (messages written, file size) after each chunk closed by the writer
    for k in range(300):
        writer.write("/fmss", T0_NS + k * DT_NS, payload)
        if writer._writer.storage.chunk.bio.tell() == 0:
            flushes.append((k + 1, writer._writer.storage.bio.tell()))
    writer._writer.storage.bio.flush()
    assert len(flushes) >= 3
    # Simulate a kill while the last chunk was being written: cut the file inside it.
    with open(writer.mcap_path, "r+b") as f:
        f.truncate(flushes[-2][1] + 50)
    result = repair_bag(bag)
    assert result["repaired"] and result["truncated"]
    assert result["messages"] == flushes[-2][0]
    assert len(_read_bag(bag)) == flushes[-2][0]


def test_repair_of_empty_directory_is_input_error(tmp_path):
    from kinetosis_ros.errors import InputError
    from kinetosis_ros.io.recording import repair_bag

    with pytest.raises(InputError, match="no .mcap"):
        repair_bag(tmp_path)


def test_repair_main_exit_codes_and_output(tmp_path, capsys):
    """``recorder --repair`` without ROS: 2 and one line for bad input, 0 and the JSON result
    for a bag that needs nothing."""
    import json

    from kinetosis_ros.io.recording import BagWriter, repair_main

    assert repair_main(["--repair", str(tmp_path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == f"recorder: error: {tmp_path}: no .mcap file to repair\n"
    bag = tmp_path / "bag"
    writer = BagWriter(bag)
    writer.add_topic("/fmss", "std_msgs/msg/Float64")
    writer.write("/fmss", T0_NS, bytes([0, 1, 0, 0]) + struct.pack("<d", 1.5))
    writer.close()
    assert repair_main(["--repair", str(bag)]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["repaired"] is False and err == ""
