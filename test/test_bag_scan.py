"""scan_mcap / check_mcap_chunks on the `mcap` package's StreamReader (issue 12): what the hand-written
parser guaranteed before still holds, for chunks compressed with zstd, lz4 and none.

The files are written by the `mcap` package's own Writer (it can write lz4 chunks, which the twin's
recorder does not), so the expected messages are known independently of the reader: message i has
log time (i + 1) ms and payload ``msg i``; the chunk boundaries are found by a few lines of struct
code in this test (the MCAP spec's record layout), not by the reader under test.
"""

from __future__ import annotations

import struct

import pytest

from valvetrain_twin.errors import BagError
from valvetrain_twin.record.bag import BagReader, check_mcap_chunks, scan_mcap

N = 400
STRING_DEF = "string data\n"


def _cdr_string(text: str) -> bytes:
    """std_msgs/msg/String in CDR (little endian): encapsulation header, u32 length with NUL, bytes."""
    b = text.encode() + b"\0"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(b)) + b


def _write(path, compression: str, chunk_size: int = 2000) -> list[tuple[int, bytes]]:
    from mcap.writer import CompressionType, Writer

    msgs = [((i + 1) * 1_000_000, _cdr_string(f"msg {i}" + "x" * (i % 37))) for i in range(N)]
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=CompressionType[compression.upper()])
        w.start("ros2", "test_bag_scan")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", STRING_DEF.encode())
        cid = w.register_channel("/chatter", "cdr", sid, {"offered_qos_profiles": "- depth: 7\n"})
        for t, d in msgs:
            w.add_message(cid, log_time=t, data=d, publish_time=t)
        w.finish()
    return msgs


def _chunks(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, end offset, message_end_time) of each top-level chunk record (opcode 0x06)."""
    o, out = 8, []
    while o + 9 <= len(data):
        op = data[o]
        (ln,) = struct.unpack_from("<Q", data, o + 1)
        if op == 0x06:
            (_t0, t1) = struct.unpack_from("<QQ", data, o + 9)
            out.append((o, o + 9 + ln, t1))
        if op == 0x02:
            break
        o += 9 + ln
    return out


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_complete_file_every_message_schema_channel_qos(tmp_path, compression):
    f = tmp_path / "a.mcap"
    msgs = _write(f, compression)
    sc = scan_mcap(f)
    assert sc.complete and sc.truncated_at is None and not sc.bad_chunks
    assert [(t, d) for _cid, t, d in sc.messages] == msgs
    (ch,) = sc.channels.values()
    assert (ch.topic, ch.msgtype, ch.msgdef, ch.encoding, ch.qos) == ("/chatter", "std_msgs/msg/String", STRING_DEF,
                                                                      "cdr", "- depth: 7\n")
    assert len(_chunks(f.read_bytes())) >= 10
    assert check_mcap_chunks(f) == []
    with BagReader(f) as r:        # one .mcap file: read by the scan, decoded with the embedded definition
        got = [(t, m.data) for _tp, _ty, t, m in r.messages()]
        assert not r.warnings, r.warnings
    assert got == [(t, f"msg {i}" + "x" * (i % 37)) for i, (t, _d) in enumerate(msgs)]


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_cut_anywhere_keeps_every_message_of_the_complete_chunks(tmp_path, compression):
    """Cuts at, just after, inside and just before the end of chunks, and inside the summary: the
    messages returned are exactly those of the chunks that end before the cut, and the cut's
    position is the start of the first incomplete record."""
    f = tmp_path / "a.mcap"
    msgs = _write(f, compression)
    data = f.read_bytes()
    chunks = _chunks(data)
    cuts = set()
    for o, end, _t1 in chunks[::3]:
        cuts |= {o, o + 1, o + 9, o + 30, (o + end) // 2, end - 1, end}
    cuts |= {chunks[-1][1] + 5, len(data) - 30}      # in the message indexes / the summary
    for cut in sorted(cuts):
        (tmp_path / "cut.mcap").write_bytes(data[:cut])
        sc = scan_mcap(tmp_path / "cut.mcap")
        done = [c for c in chunks if c[1] <= cut]
        t_last = done[-1][2] if done else 0
        want = [m for m in msgs if m[0] <= t_last]
        assert [(t, d) for _cid, t, d in sc.messages] == want, cut
        assert not sc.complete and not sc.bad_chunks, cut
        # the scan stops at a record start at or before the cut, after every complete chunk
        assert (done[-1][1] if done else 8) <= sc.truncated_at <= cut, (cut, sc.truncated_at)
        if any(o <= cut < end for o, end, _ in chunks):
            assert sc.truncated_at == next(o for o, end, _ in chunks if o <= cut < end), cut


def test_cut_inside_the_header_or_the_magic(tmp_path):
    f = tmp_path / "a.mcap"
    _write(f, "zstd")
    data = f.read_bytes()
    (tmp_path / "h.mcap").write_bytes(data[:8 + 12])          # the magic, then part of the header record
    sc = scan_mcap(tmp_path / "h.mcap")
    assert sc.truncated_at == 8 and not sc.messages and not sc.complete
    with pytest.raises(BagError, match="nothing could be recovered"):
        BagReader(tmp_path / "h.mcap")
    for n in (0, 5):                                           # not even the magic
        (tmp_path / "m.mcap").write_bytes(data[:n])
        with pytest.raises(BagError, match="not an MCAP file"):
            scan_mcap(tmp_path / "m.mcap")
    (tmp_path / "t.mcap").write_bytes(b"PK\x03\x04" + data[4:])  # another magic
    with pytest.raises(BagError, match="not an MCAP file"):
        scan_mcap(tmp_path / "t.mcap")


def test_cut_file_warning_names_the_byte_and_the_count(tmp_path):
    f = tmp_path / "a.mcap"
    msgs = _write(f, "lz4")
    data = f.read_bytes()
    o, end, t1 = _chunks(data)[6]
    f.write_bytes(data[:(o + end) // 2])
    with BagReader(f) as r:
        n = sum(1 for _ in r.raw_messages())
        assert r.recovered
        assert f"a.mcap: no summary/footer, read up to byte {o} ({n} messages recovered)" in r.warnings
    assert n == sum(1 for t, _ in msgs if t <= _chunks(data)[5][2]) > 0


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_a_damaged_chunk_is_named_and_the_rest_read(tmp_path, compression):
    """8 flipped bytes inside the fourth chunk's data: that chunk is named (CRC, or its frame does not
    decompress) and skipped; the chunks before and after it are read whole. (One flipped byte of an lz4
    frame can leave the output unchanged: a match offset moved inside a run of equal bytes.)"""
    f = tmp_path / "a.mcap"
    msgs = _write(f, compression)
    data = bytearray(f.read_bytes())
    chunks = _chunks(bytes(data))
    o, end, t1 = chunks[3]
    t0 = chunks[2][2]
    data[end - 200:end - 192] = bytes(b ^ 0x55 for b in data[end - 200:end - 192])
    f.write_bytes(bytes(data))
    sc = scan_mcap(f)
    assert sc.complete and len(sc.bad_chunks) == 1
    b = sc.bad_chunks[0]
    assert b["offset"] == o and b["t_to_ns"] == t1
    assert b["why"] == "fails its CRC" or b["why"].startswith("is unreadable (")
    assert [(t, d) for _cid, t, d in sc.messages] == [m for m in msgs if not t0 < m[0] <= t1]
    assert check_mcap_chunks(f) == sc.bad_chunks
