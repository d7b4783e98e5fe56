"""The bag writer in a child process (record/writer_proc.py, twin_node --record): what goes into the pipe
is in the bag byte for byte (read back by rosbags' own reader, not only the package's); the bag survives
its parent's SIGKILL (the child closes it at the end of its input); a dead child or an unwritable bag
is a BagError that names it; a stalled child never blocks the parent: the queue is bounded and what it
refuses is reported, not lost silently."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import yaml

from valvetrain_twin.errors import BagError
from valvetrain_twin.record.bag import BagReader, contract_qos
from valvetrain_twin.record.writer_proc import WriterProcess


def _msgs(n, size=2000):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_KILTED)
    S = ts.types["std_msgs/msg/String"]
    return [ts.serialize_cdr(S(data=f"{i:06d}" + "x" * size), "std_msgs/msg/String") for i in range(n)]


def test_every_message_sent_is_in_the_bag_byte_for_byte_read_by_rosbags(tmp_path):
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "bag"
    data = _msgs(3000, 5000)          # 15 MB: many times the pipe, so the queue and the pump are exercised
    w = WriterProcess(bag, compression="zstd", custom_data={"recorded_by": "test"})
    w.add_topic("/valvetrain/events", "std_msgs/msg/String", [contract_qos("events")], "valvetrain/events")
    w.add_topic("/other", "std_msgs/msg/String", [contract_qos("latched")], "")
    for i, d in enumerate(data):
        assert w.write("/valvetrain/events" if i % 3 else "/other", 1_700_000_000_000_000_000 + i * 1000, d)
    assert w.close({"recorder_stats": '{"ok": 1}'}) == bag
    assert w.message_count == 3000 and w.topic_counts == {"/valvetrain/events": 2000, "/other": 1000}
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["recorder_stats"] == '{"ok": 1}' and meta["custom_data"]["recorded_by"] == "test"
    assert w.proc.returncode == 0
    with AnyReader([bag]) as r:                       # rosbags' reader, independent of the package's
        got = [(c.topic, t, raw) for c, t, raw in r.messages()]
    assert len(got) == 3000
    got.sort(key=lambda x: x[1])
    for i, (topic, t, raw) in enumerate(got):
        assert topic == ("/valvetrain/events" if i % 3 else "/other") and t == 1_700_000_000_000_000_000 + i * 1000
        assert raw == data[i]


PARENT = textwrap.dedent("""
    import sys, time
    from valvetrain_twin.record.bag import contract_qos
    from valvetrain_twin.record.writer_proc import WriterProcess
    w = WriterProcess(sys.argv[1], flush_period=0.1)
    w.add_topic("/valvetrain/events", "std_msgs/msg/String", [contract_qos("events")], "valvetrain/events")
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_KILTED)
    S = ts.types["std_msgs/msg/String"]
    for i in range(500):
        assert w.write("/valvetrain/events", 1_700_000_000_000_000_000 + i, ts.serialize_cdr(S(data=str(i)), "std_msgs/msg/String"))
    while w.pending_bytes:
        w.pump(); time.sleep(0.01)
    print(w.proc.pid, flush=True)
    time.sleep(60)
""")


def test_the_bag_survives_its_parents_sigkill_closed_by_the_child(tmp_path):
    bag = tmp_path / "bag"
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    p = subprocess.Popen([sys.executable, str(script), str(bag)], stdout=subprocess.PIPE, text=True)
    try:
        child = int(p.stdout.readline())
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        end = time.monotonic() + 60
        while time.monotonic() < end and not (bag / "metadata.yaml").exists():
            time.sleep(0.05)
    finally:
        p.kill()
    assert (bag / "metadata.yaml").exists(), "the child did not close the bag at the end of its input"
    end = time.monotonic() + 10
    while time.monotonic() < end:           # the child is gone, not left behind
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail(f"writer child {child} still alive")
    r = BagReader(bag)
    assert not r.recovered and r.message_count == 500
    assert [int(m.data) for _, _, _, m in r.messages()] == list(range(500))


def test_a_dead_child_is_a_bag_error_that_says_so(tmp_path):
    w = WriterProcess(tmp_path / "bag")
    w.add_topic("/valvetrain/events", "std_msgs/msg/String", [contract_qos("events")], "valvetrain/events")
    assert w.write("/valvetrain/events", 1, _msgs(1)[0])
    w.proc.kill()
    w.proc.wait(10)
    with pytest.raises(BagError, match="bag writer process"):
        for _ in range(2000):             # the pipe breaks at a write, or check() sees the exit
            w.write("/valvetrain/events", 2, _msgs(1, 50_000)[0])
            w.check()


def test_an_unwritable_bag_fails_at_once_naming_the_folder(tmp_path):
    (tmp_path / "taken").mkdir()
    with pytest.raises(BagError) as ei:
        WriterProcess(tmp_path / "taken")
    assert "taken" in str(ei.value)


def test_a_stalled_child_never_blocks_the_parent_and_what_it_refuses_is_counted(tmp_path):
    bag = tmp_path / "bag"
    w = WriterProcess(bag, max_pending=3_000_000)
    w.add_topic("/valvetrain/events", "std_msgs/msg/String", [contract_qos("events")], "valvetrain/events")
    data = _msgs(1, 100_000)[0]
    os.kill(w.proc.pid, signal.SIGSTOP)          # the child descheduled (a busy machine)
    try:
        t0 = time.monotonic()
        ok = [w.write("/valvetrain/events", i, data) for i in range(100)]   # 10 MB against 1 MiB pipe + 3 MB queue
        assert time.monotonic() - t0 < 5.0                                   # never blocked on the pipe
    finally:
        os.kill(w.proc.pid, signal.SIGCONT)
    accepted = sum(ok)
    assert 10 <= accepted < 100 and ok[:accepted] == [True] * accepted     # the queue full: refused, in order
    w.close()
    assert BagReader(bag).message_count == accepted == w.message_count


GROUP_PARENT = textwrap.dedent("""
    import sys, time
    from valvetrain_twin.record.bag import contract_qos
    from valvetrain_twin.record.writer_proc import WriterProcess
    w = WriterProcess(sys.argv[1])
    w.add_topic("/valvetrain/events", "std_msgs/msg/String", [contract_qos("events")], "valvetrain/events")
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_KILTED)
    S = ts.types["std_msgs/msg/String"]
    import signal
    stop = []
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))     # as the nodes do (common.Shutdown): a flag
    i = 0
    print("ready", flush=True)
    while not stop:
        assert w.write("/valvetrain/events", 1_700_000_000_000_000_000 + i, ts.serialize_cdr(S(data=str(i)), "std_msgs/msg/String"))
        i += 1
        time.sleep(0.001)
    w.close({"written": str(i)})
    print("closed", i, w.message_count, w.proc.returncode, flush=True)
""")


def test_a_ctrl_c_to_the_process_group_leaves_the_closing_to_the_parent(tmp_path):
    """Ctrl-C in a terminal signals the whole process group, the writer child too: the child ignores it
    and the parent's close still gets every message into a closed bag (the child exits 0)."""
    bag = tmp_path / "bag"
    script = tmp_path / "parent.py"
    script.write_text(GROUP_PARENT)
    p = subprocess.Popen([sys.executable, str(script), str(bag)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        time.sleep(1.0)
        os.killpg(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 0 and "Traceback" not in err, err
    _, i, count, child_rc = out.split()
    assert int(i) == int(count) > 50 and child_rc == "0", out
    r = BagReader(bag)
    assert not r.recovered and r.message_count == int(i)
