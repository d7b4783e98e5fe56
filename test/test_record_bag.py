"""Bag writer/reader (valvetrain_twin.record.bag): read back by rosbags AND independently by
mcap + mcap-ros2-support, splits, compression, sqlite3, clean stop, hard kill, truncation, full disk."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from benchmarks._synthetic_bags import twin_messages, write_synthetic_bag
from valvetrain_twin.contract import CHANNEL_INDEX, N_CHANNELS, TOPICS
from valvetrain_twin.errors import BagError, InputError
from valvetrain_twin.record.bag import BagReader, BagWriter, repair_bag, scan_mcap

PY = sys.executable
REPO = Path(__file__).resolve().parent.parent  # the children import benchmarks._synthetic_bags from it


@pytest.fixture(scope="module")
def msgs():
    return twin_messages(rpm_start=600, rpm_end=1200, duration=1.5)


def _blocks_written(msgs):
    return [m.data.reshape(-1, N_CHANNELS) for t, _, m in msgs if t == "valvetrain/samples"]


def _check_samples(blocks_in, blocks_out):
    assert len(blocks_out) == len(blocks_in)
    a, b = np.vstack(blocks_in), np.vstack(blocks_out)
    np.testing.assert_array_equal(a, b)
    th = b[:, CHANNEL_INDEX["cam_angle"]]
    assert np.all(np.diff(th) > 0)  # every sample in cam-angle order


def _sigkill(p) -> None:
    """SIGKILL ``p`` (once) and reap it."""
    if p.poll() is None:
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)


@pytest.mark.parametrize("storage,compression", [("mcap", "none"), ("mcap", "zstd"), ("sqlite3", "none"),
                                                 ("sqlite3", "zstd")])
def test_roundtrip_rosbags(tmp_path, msgs, storage, compression):
    w = write_synthetic_bag(tmp_path / "bag", msgs, storage=storage, compression=compression)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    assert meta["storage_identifier"] == storage
    assert meta["message_count"] == len(msgs) == w.message_count
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"] for t in meta["topics_with_message_count"]}
    assert qos["valvetrain/derived"][0]["durability"] == "transient_local"
    assert qos["crank_angle"][0]["reliability"] == "reliable"
    # read back with plain rosbags (AnyReader), not our reader
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([tmp_path / "bag"], default_typestore=get_typestore(Stores.ROS2_KILTED)) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        assert types == {t.name: t.type for t in TOPICS}
        assert all(c.msgdef.data for c in r.connections)  # definitions embedded
        got = [(c.topic, t) for c, t, _ in r.messages()]
        blocks = [r.deserialize(d, c.msgtype).data.reshape(-1, N_CHANNELS)
                  for c, _, d in r.messages() if c.topic == "valvetrain/samples"]
    assert got == [(t, ts) for t, ts, _ in msgs]
    _check_samples(_blocks_written(msgs), blocks)


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_read_independently_by_mcap_ros2(tmp_path, msgs, compression):
    write_synthetic_bag(tmp_path / "bag", msgs, compression=compression, split_size=150_000)
    files = sorted((tmp_path / "bag").glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    assert len(files) >= 2  # split by size happened
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    seen, blocks = [], []
    types = {}
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for schema, channel, message, ros_msg in reader.iter_decoded_messages(log_time_order=True):
                types[channel.topic] = schema.name
                seen.append((channel.topic, message.log_time))
                if channel.topic == "valvetrain/samples":
                    blocks.append(np.asarray(ros_msg.data, float).reshape(-1, N_CHANNELS))
                assert "offered_qos_profiles" in channel.metadata
    assert set(types.items()) == {(t.name, t.type) for t in TOPICS if t.name in types}
    assert set(types) == {t for t, _, _ in msgs}
    assert seen == [(t, ts) for t, ts, _ in msgs]
    _check_samples(_blocks_written(msgs), blocks)


def test_split_by_duration_and_metadata(tmp_path, msgs):
    write_synthetic_bag(tmp_path / "bag", msgs, split_duration=0.4)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert len(meta["relative_file_paths"]) == 4  # 1.5 s in 0.4 s pieces
    for f in meta["files"]:
        assert f["duration"]["nanoseconds"] < 0.4e9
    assert sum(f["message_count"] for f in meta["files"]) == len(msgs)
    r = BagReader(tmp_path / "bag")
    assert not r.recovered and not r.warnings
    assert [(t, ts) for t, _, ts, _ in r.messages()] == [(t, ts) for t, ts, _ in msgs]


def test_bag_never_overwritten_and_bad_options(tmp_path, msgs):
    write_synthetic_bag(tmp_path / "bag", msgs[:5])
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "bag").open()
    with pytest.raises(InputError, match="storage"):
        BagWriter(tmp_path / "x", storage="rosbag1")
    with pytest.raises(InputError, match="compression"):
        BagWriter(tmp_path / "x", compression="lz4")


def test_unwritable_location_is_a_clear_error(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(BagError, match="cannot create bag .*; 0 messages"):
        BagWriter(tmp_path / "file" / "bag").open()


def test_truncated_mcap_is_recovered(tmp_path, msgs):
    write_synthetic_bag(tmp_path / "bag", msgs, flush_period=1e-3)  # many chunks
    f = next((tmp_path / "bag").glob("*.mcap"))
    data = f.read_bytes()
    f.write_bytes(data[: len(data) * 2 // 3])  # a copy cut short
    r = BagReader(tmp_path / "bag")
    assert r.recovered
    assert any("recovering" in w for w in r.warnings)
    got = [(t, ts) for t, _, ts, _ in r.messages()]
    assert 0.3 * len(msgs) < len(got) < len(msgs)
    assert got == [(t, ts) for t, ts, _ in msgs][: len(got)]  # a clean prefix, in order


def test_not_a_bag(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        BagReader(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="holds no bag"):
        BagReader(tmp_path / "empty")
    (tmp_path / "junk.mcap").write_bytes(b"hello world, not mcap")
    with pytest.raises(BagError, match="nothing could be recovered"):
        BagReader(tmp_path / "junk.mcap")


_KILL_CHILD = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, sys.argv[4])  # the repository: benchmarks._synthetic_bags
    from benchmarks._synthetic_bags import twin_messages
    from valvetrain_twin.record.bag import BagWriter
    msgs = twin_messages(rpm_start=1200, duration=600.0 if sys.argv[3] == 'long' else 2.0)
    w = BagWriter(sys.argv[1], storage=sys.argv[2], flush_period=0.5).open()
    w.add_contract_topics()
    t_wall0 = time.monotonic()
    for i, (topic, t, m) in enumerate(msgs):
        w.write_msg(topic, t, m)
        if i % 50 == 0:
            print(time.monotonic(), i + 1, flush=True)
        time.sleep(0.0005)   # ~1-2k msg/s: a live rate, not a burst
    if sys.argv[3] != 'long':
        w.close()
        print('closed', flush=True)
""")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_hard_kill_keeps_all_but_the_last_second(tmp_path, storage):
    """SIGKILL the writing process: the bag is readable up to shortly before the kill.

    The writer flushes every 0.5 s; the test asks for everything written 2.5 s (5 flush periods)
    before the kill, so a flush thread delayed on a loaded machine does not fail it, while a writer
    that only flushes at close (or loses flushed data) still does. The loss at a kill on an idle
    machine is a benchmark figure (benchmarks/bench_kill_loss.py)."""
    script = tmp_path / "child.py"
    script.write_text(_KILL_CHILD)
    bag = tmp_path / "bag"
    p = subprocess.Popen([PY, str(script), str(bag), storage, "long", str(REPO)], stdout=subprocess.PIPE, text=True)
    progress = []
    try:
        while True:
            line = p.stdout.readline()
            assert line, "writer died early"
            t, n = line.split()
            progress.append((float(t), int(n)))
            if progress[-1][0] - progress[0][0] > 3.5:
                break
        t_kill = time.monotonic()
        _sigkill(p)
    finally:
        _sigkill(p)
    assert p.returncode == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()  # it really died without closing
    r = BagReader(bag)
    assert r.recovered
    n = sum(1 for _ in r.messages())
    written_before = max(c for t, c in progress if t <= t_kill - 2.5)
    assert written_before >= 50 and n >= written_before, (n, written_before, progress[-1])
    # samples recovered are a consistent, ordered prefix
    th = np.concatenate([m.data.reshape(-1, N_CHANNELS)[:, 1] for tp, _, _, m in r.messages() if tp == "valvetrain/samples"])
    assert th.size > 0 and np.all(np.diff(th) > 0)
    # and repair makes it a clean bag again
    fixed, _ = repair_bag(bag, tmp_path / "fixed")
    r2 = BagReader(fixed)
    assert not r2.recovered and r2.message_count == n


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_clean_stop_closes_the_bag(tmp_path, sig):
    """The writer in a plain process with the node's signal handling: SIGINT/SIGTERM -> close()."""
    script = tmp_path / "child.py"
    script.write_text(textwrap.dedent("""
        import signal, sys, time
        sys.path.insert(0, sys.argv[2])  # the repository: benchmarks._synthetic_bags
        from benchmarks._synthetic_bags import twin_messages
        from valvetrain_twin.record.bag import BagWriter
        stop = []
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, lambda *a: stop.append(1))
        w = BagWriter(sys.argv[1]).open(); w.add_contract_topics()
        for i, (topic, t, m) in enumerate(twin_messages(duration=600.0)):
            if stop: break
            w.write_msg(topic, t, m)
            if i == 200: print('ready', flush=True)
            time.sleep(0.0005)
        w.close(); print('closed', w.message_count, flush=True)
    """))
    p = subprocess.Popen([PY, str(script), str(tmp_path / "bag"), str(REPO)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        p.send_signal(sig)
        out = p.communicate(timeout=20)[0]
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0
    n = int(out.split()[-1])
    r = BagReader(tmp_path / "bag")
    assert not r.recovered and r.message_count == n
    f = next((tmp_path / "bag").glob("*.mcap"))
    assert scan_mcap(f).complete  # footer and summary written


def test_full_disk_is_a_clear_error_and_keeps_what_was_written(tmp_path):
    """A file-size limit (RLIMIT_FSIZE, write -> EFBIG) stands in for a full disk."""
    script = tmp_path / "child.py"
    script.write_text(textwrap.dedent("""
        import resource, signal, sys, time
        sys.path.insert(0, sys.argv[2])  # the repository: benchmarks._synthetic_bags
        from benchmarks._synthetic_bags import twin_messages
        from valvetrain_twin.errors import BagError
        from valvetrain_twin.record.bag import BagWriter
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        msgs = twin_messages(duration=5.0)
        w = BagWriter(sys.argv[1], flush_period=0.01).open(); w.add_contract_topics()
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))
        try:
            for topic, t, m in msgs:
                w.write_msg(topic, t, m)
                time.sleep(0.0005)  # a live rate, so that the 10 ms flushes happen
            w.close()
        except BagError as e:
            print('ERR', e, flush=True)
            sys.exit(2)
    """))
    p = subprocess.run([PY, str(script), str(tmp_path / "bag"), str(REPO)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "disk is full" in p.stdout and "messages received are on disk and kept" in p.stdout
    assert "Traceback" not in p.stderr
    r = BagReader(tmp_path / "bag")
    n = sum(1 for _ in r.messages())
    words = p.stdout.split("; ")[1].split()       # "K of the R messages received are on disk and kept ..."
    kept, received = int(words[0]), int(words[3])
    # what it says is kept reads back (it claimed every received message before: 979 said, 710 read)
    assert 0 < kept <= n <= received
    assert kept > 0.8 * received - 200  # flushed every 10 ms: little is lost


# --------------------------------------------------------------- sqlite3: a write killed mid-transaction
_SQLITE_KILL_CHILD = textwrap.dedent("""
    import sqlite3, sys, time
    con = sqlite3.connect(sys.argv[1], isolation_level=None)
    if sys.argv[2] == 'wal':  # committed frames stay in the -wal: the process dies before a checkpoint
        con.execute("PRAGMA journal_mode=WAL")
        con.execute("PRAGMA wal_autocheckpoint=0")
        con.execute("INSERT INTO messages(topic_id, timestamp, data) SELECT topic_id, timestamp + 1, data FROM messages")
    else:
        con.execute("PRAGMA journal_mode=DELETE")
    con.execute("PRAGMA cache_size=2")  # the transaction spills its pages into the .db3 before the kill
    con.execute("BEGIN IMMEDIATE")
    con.execute("UPDATE messages SET data = zeroblob(length(data))")
    con.execute("INSERT INTO messages(topic_id, timestamp, data) SELECT topic_id, timestamp + 7, data FROM messages")
    print('ready', flush=True)
    time.sleep(120)
""")


def interrupt_sqlite_write(db: Path, mode: str = "delete") -> int:
    """SIGKILL a process in the middle of a write transaction on ``db`` (as a kill of ``ros2 bag
    record`` or of any tool editing the bag does): ``mode="delete"`` leaves a hot ``-journal``,
    ``"wal"`` a ``-wal`` with committed and uncommitted frames. Returns the messages an independent
    reader (Python's sqlite3 on a writable copy, which rolls back / replays) counts."""
    p = subprocess.Popen([PY, "-c", _SQLITE_KILL_CHILD, str(db), mode], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        _sigkill(p)
    finally:
        _sigkill(p)
    assert p.returncode == -signal.SIGKILL
    side = Path(f"{db}-{'wal' if mode == 'wal' else 'journal'}")
    assert side.is_file() and side.stat().st_size > 0, "no sidecar left"
    import shutil
    import sqlite3
    ref = db.parent.parent / f"{db.parent.name}_independent_copy"
    shutil.copytree(db.parent, ref)
    con = sqlite3.connect(ref / db.name)
    try:
        n = con.execute("SELECT count(*) FROM messages").fetchone()[0]
        assert con.execute("SELECT count(*) FROM messages WHERE data = zeroblob(length(data))").fetchone()[0] == 0
    finally:
        con.close()
    shutil.rmtree(ref)
    return n


def snapshot(folder: Path) -> dict:
    return {f.name: (f.read_bytes(), f.stat().st_mtime_ns) for f in sorted(folder.iterdir())}


@pytest.mark.parametrize("mode", ["delete", "wal"])
def test_sqlite_write_killed_mid_transaction_is_recovered_untouched(tmp_path, msgs, mode):
    """Issue 11 item 4: a hot -journal made BagReader open the .db3 read-only and fail ("attempt to
    write a readonly database"); it now reads a temporary copy (rolled back there), never the
    user's files, and gets exactly the committed messages."""
    write_synthetic_bag(tmp_path / "bag", msgs, storage="sqlite3")
    (tmp_path / "bag" / "metadata.yaml").unlink()  # killed recorder
    db = next((tmp_path / "bag").glob("*.db3"))
    n_ref = interrupt_sqlite_write(db, mode)
    assert n_ref == len(msgs) * (2 if mode == "wal" else 1)
    before = snapshot(tmp_path / "bag")
    for src in (tmp_path / "bag", db):  # the folder or the .db3 alone
        r = BagReader(src)
        assert r.recovered and r.message_count == n_ref, (r.message_count, n_ref, r.warnings)
        assert any("temporary copy" in w and "unchanged" in w for w in r.warnings), r.warnings
        got = [(t, ts, d) for t, _, ts, d in r.raw_messages()]
        assert len(got) == n_ref and all(any(d) for _, _, d in got)  # no page of the killed transaction
        if mode == "delete":  # exactly the bag as written
            assert [(t, ts) for t, ts, _ in got] == [(t, ts) for t, ts, _ in msgs]
    fixed, _ = repair_bag(tmp_path / "bag", tmp_path / "fixed")
    r2 = BagReader(fixed)
    assert not r2.recovered and r2.message_count == n_ref
    assert snapshot(tmp_path / "bag") == before  # bytes and mtimes of the .db3 and its sidecars


def test_sqlite_hot_journal_beside_a_complete_bag(tmp_path, msgs):
    """With metadata.yaml present, rosbags (immutable open) ignored the hot journal and returned the
    killed transaction's zeroed pages as messages; the bag is now recovered from a rolled-back copy."""
    write_synthetic_bag(tmp_path / "bag", msgs, storage="sqlite3")
    db = next((tmp_path / "bag").glob("*.db3"))
    n_ref = interrupt_sqlite_write(db)
    before = snapshot(tmp_path / "bag")
    r = BagReader(tmp_path / "bag")
    assert r.recovered and r.message_count == n_ref == len(msgs)
    assert any("-journal" in w for w in r.warnings), r.warnings
    assert [(t, ts, d) for t, _, ts, d in r.raw_messages()] == [(t, ts, bytes(d)) for t, _, ts, d in
                                                                   BagReader(_clean_copy(msgs, tmp_path)).raw_messages()]
    assert snapshot(tmp_path / "bag") == before


def _clean_copy(msgs, tmp_path) -> Path:
    write_synthetic_bag(tmp_path / "clean", msgs, storage="sqlite3")
    return tmp_path / "clean"


def test_sqlite_no_room_for_the_temporary_copy_is_one_line(tmp_path, msgs, monkeypatch):
    import errno
    import shutil

    from valvetrain_twin.record import bag as bagmod

    write_synthetic_bag(tmp_path / "bag", msgs, storage="sqlite3")
    (tmp_path / "bag" / "metadata.yaml").unlink()
    interrupt_sqlite_write(next((tmp_path / "bag").glob("*.db3")))
    before = snapshot(tmp_path / "bag")

    def full(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))

    tdir = tmp_path / "tmpdir"
    tdir.mkdir()
    monkeypatch.setattr(bagmod.tempfile, "tempdir", str(tdir))
    monkeypatch.setattr(bagmod.shutil, "copyfile", full)
    with pytest.raises(BagError) as ei:
        BagReader(tmp_path / "bag")
    msg = str(ei.value)
    assert "\n" not in msg and "bag_0.db3-journal" in msg and "No space left on device" in msg and "TMPDIR" in msg, msg
    monkeypatch.setattr(bagmod.shutil, "copyfile", shutil.copyfile)
    assert snapshot(tmp_path / "bag") == before
    assert not any(tdir.iterdir())  # the temporary folder is removed
