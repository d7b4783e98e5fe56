"""Corruption is named, not silent (issue 11 §5): the recorder's MCAP chunks carry CRC-32 (checked by
the `mcap` reader, and here by the test's own struct code and zlib: record/bag.py reads the bags with
that same `mcap` package since issue 12), and a bag with a damaged chunk is read with that chunk named
and skipped and every other message kept."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from valvetrain_twin.record.bag import BagReader, BagWriter, check_mcap_chunks
from benchmarks._synthetic_bags import twin_messages


def _write(path, compression="none", chunks=6):
    """A bag of the synthetic twin messages, flushed into ``chunks`` chunks."""
    msgs = twin_messages(rpm_start=600, rpm_end=1200, duration=1.2)
    per = -(-len(msgs) // chunks)
    with BagWriter(path, compression=compression) as w:
        w.add_contract_topics()
        for i, (topic, t, m) in enumerate(msgs):
            w.write_msg(topic, t, m)
            if (i + 1) % per == 0:
                w.flush()                      # closes the pending chunk
    return msgs


def _chunks(f):
    """(offset, length, uncompressed_size, crc, data offset, compressed length) of each chunk record."""
    data = f.read_bytes()
    o, out = 8, []
    while o + 9 <= len(data):
        op = data[o]
        (ln,) = struct.unpack_from("<Q", data, o + 1)
        if op == 0x06:
            _t0, _t1, usize, crc = struct.unpack_from("<QQQI", data, o + 9)
            (n,) = struct.unpack_from("<I", data, o + 9 + 28)
            p = o + 9 + 32 + n
            (clen,) = struct.unpack_from("<Q", data, p)
            out.append((o, ln, usize, crc, p + 8, clen))
        if op == 0x02:
            break
        o += 9 + ln
    return out


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_every_chunk_carries_its_crc_and_the_mcap_reader_checks_it(tmp_path, compression):
    from mcap.reader import make_reader

    msgs = _write(tmp_path / "bag", compression)
    f = next((tmp_path / "bag").glob("*.mcap"))
    chunks = _chunks(f)
    assert len(chunks) >= 5
    data = f.read_bytes()
    for _o, _ln, usize, crc, p, clen in chunks:
        raw = data[p:p + clen]
        if compression == "zstd":
            import zstandard

            raw = zstandard.ZstdDecompressor().decompress(raw, max_output_size=usize)
        assert crc != 0 and crc == zlib.crc32(raw)
    with open(f, "rb") as fh:             # the maintained MCAP reader, CRC checking on
        n = sum(1 for _ in make_reader(fh, validate_crcs=True).iter_messages())
    assert n == len(msgs)
    assert check_mcap_chunks(f) == []
    with BagReader(tmp_path / "bag") as r:
        assert not r.recovered and not r.warnings and r.message_count == len(msgs)


def test_a_damaged_chunk_is_named_and_skipped_the_rest_is_read(tmp_path):
    """64 flipped bytes inside the third chunk (was: read without a warning beyond '1 steps back')."""
    msgs = _write(tmp_path / "bag")
    f = next((tmp_path / "bag").glob("*.mcap"))
    with BagReader(tmp_path / "bag") as r:
        clean = [(t, ty, ts, bytes(d)) for t, ty, ts, d in r.raw_messages()]
    c = _chunks(f)[2]
    buf = bytearray(f.read_bytes())
    mid = c[4] + c[5] // 2
    buf[mid:mid + 64] = bytes(b ^ 0xFF for b in buf[mid:mid + 64])
    f.write_bytes(bytes(buf))

    bad = check_mcap_chunks(f)
    assert len(bad) == 1 and bad[0]["offset"] == c[0] and bad[0]["why"] == "fails its CRC"
    with BagReader(tmp_path / "bag") as r:
        got = [(t, ty, ts, bytes(d)) for t, ty, ts, d in r.raw_messages()]
        warnings = list(r.warnings)
        assert r.recovered
    line = [w for w in warnings if "fails its CRC" in w]
    assert line and f"chunk at byte {c[0]:,}" in line[0] and "its messages are skipped" in line[0]
    # every message outside the damaged chunk, unchanged; none of its messages (damaged or not)
    assert 0 < len(clean) - len(got) < len(msgs) // 2
    assert set(got) <= set(clean)
    # the damage was inside the messages' bytes: without the CRC those would have been read as data
    missing = [m for m in clean if m not in set(got)]
    assert missing
    ts_missing = np.array([m[2] for m in missing])
    ts_got = np.array([m[2] for m in got])
    assert not ((ts_got > ts_missing.min()) & (ts_got < ts_missing.max())).any()   # one contiguous stretch


def test_analyze_reports_the_damaged_chunk(tmp_path):
    from valvetrain_twin.analysis.bag_analysis import load_bag

    _write(tmp_path / "bag")
    f = next((tmp_path / "bag").glob("*.mcap"))
    c = _chunks(f)[1]
    buf = bytearray(f.read_bytes())
    buf[c[4] + 100] ^= 0x5A
    f.write_bytes(bytes(buf))
    bag = load_bag(tmp_path / "bag")
    assert any("fails its CRC" in w for w in bag.warnings), bag.warnings
    assert bag.samples.shape[0] > 0


def test_a_full_disk_reports_what_is_really_kept(tmp_path):
    """On a full disk the recorder claimed every received message as kept (979 claimed, 710 readable,
    issue 11 §8): it now counts what reached the file at the last flush, and that is what reads back."""
    import errno
    import os

    from valvetrain_twin.errors import BagError

    msgs = twin_messages(rpm_start=600, rpm_end=1200, duration=0.6)
    w = BagWriter(tmp_path / "bag").open()
    w.add_contract_topics()
    half = len(msgs) // 2
    for topic, t, m in msgs[:half]:
        w.write_msg(topic, t, m)
    w.flush()
    st = w._writer.storage

    def full():
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    for topic, t, m in msgs[half:half + 40]:
        w.write_msg(topic, t, m)
    st.bio.flush = full                      # the disk is full from here on
    with pytest.raises(BagError) as ei:
        w.flush()
    text = str(ei.value)
    assert f"{half} of the {half + 40} messages received are on disk and kept (the 40 since the last flush" in text
    with BagReader(tmp_path / "bag") as r:
        assert r.message_count >= half
