"""Bad bags (issue 6 §1, bags row): truncated file, missing metadata, foreign topics, types the analysis
does not know, a corrupt message. Through the real ``valvetrain-twin analyze`` (subprocess).

Exit-code policy of ``analyze`` (docs/reliability.md):
* exit 0 when anything of the twin's topics could be read: it is analysed, and every problem is a
  ``warning: ...`` line of the printed summary and an entry of ``summary.json["warnings"]``
  (``"recovered": true`` when the bag was not closed cleanly);
* exit 2 with one line ``valvetrain-twin: error: ...`` when nothing usable is in the bag.
What can be read is never thrown away: the tests compare the recovered samples with the intact bag's.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from valvetrain_twin.analysis.bag_analysis import load_bag
from valvetrain_twin.record.bag import BagWriter, typestore
from benchmarks._synthetic_bags import twin_messages, write_synthetic_bag

from test_record_bag import interrupt_sqlite_write, snapshot

CUSTOM = "bench_msgs/msg/ValveLift"
CUSTOM_DEF = "builtin_interfaces/Time stamp\nfloat64 lift_m\nfloat64 cam_angle_rad\n"


def cli(*args, cwd=None, timeout=180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd)


def analyze(bag: Path, out: Path, *extra) -> tuple[subprocess.CompletedProcess, dict | None]:
    r = cli("analyze", bag, "--out", out, "--no-rrd", *extra, cwd=out.parent)
    assert "Traceback" not in r.stderr + r.stdout, r.stderr
    summ = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return r, summ


def one_line_error(r, *needles):
    assert r.returncode == 2, f"exit {r.returncode}\n{r.stdout}\n{r.stderr}"
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("valvetrain-twin: error: "), r.stderr
    assert all(n in lines[0] for n in needles), lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def intact(tmp_path_factory):
    """A clean bag (float above 1700 rpm) and what load_bag reads from it."""
    d = tmp_path_factory.mktemp("intact")
    msgs = twin_messages(rpm_start=1500, rpm_end=2000, duration=1.5, float_rpm=1700)
    write_synthetic_bag(d / "bag", msgs, flush_period=1e-3)
    ref = load_bag(d / "bag")
    assert ref.samples.shape[0] > 5000 and not ref.warnings and not ref.recovered
    return d / "bag", msgs, ref


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _mcap(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


# ------------------------------------------------------------------------------------- truncated
def test_mcap_cut_in_half_is_analysed_up_to_the_cut(intact, tmp_path):
    src, _, ref = intact
    bag = _copy(src, tmp_path / "cut")
    f = _mcap(bag)
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    r, s = analyze(bag, tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert "recovered" in r.stdout and "warning:" in r.stdout
    assert s["recovered"] is True and s["warnings"]
    got = load_bag(bag).samples
    n = got.shape[0]
    # how much of the file before the cut holds samples depends on where the writer's timed flushes put
    # the chunk boundaries (wall clock, so machine load); the prefix property below is the real check
    assert 0.1 * ref.samples.shape[0] < n < ref.samples.shape[0]
    np.testing.assert_array_equal(got, ref.samples[:n])  # a prefix: nothing before the cut is lost
    assert s["samples"] == n and s["complete_cycles"] >= 3


def test_killed_recorder_no_metadata_and_cut(intact, tmp_path):
    src, _, ref = intact
    bag = _copy(src, tmp_path / "killed")
    (bag / "metadata.yaml").unlink()
    f = _mcap(bag)
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * 0.6)])
    r, s = analyze(bag, tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert s["recovered"] and any("metadata.yaml" in w for w in s["warnings"])
    got = load_bag(bag).samples
    assert 0.15 * ref.samples.shape[0] < got.shape[0] < ref.samples.shape[0]
    np.testing.assert_array_equal(got, ref.samples[: got.shape[0]])


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_missing_metadata_loses_nothing(storage, tmp_path):
    msgs = twin_messages(rpm_start=1500, duration=0.6)
    write_synthetic_bag(tmp_path / "bag", msgs, storage=storage)
    ref = load_bag(tmp_path / "bag")
    (tmp_path / "bag" / "metadata.yaml").unlink()
    r, s = analyze(tmp_path / "bag", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert s["recovered"] and any("metadata.yaml" in w for w in s["warnings"])
    got = load_bag(tmp_path / "bag")
    np.testing.assert_array_equal(got.samples, ref.samples)
    assert got.derived == ref.derived and got.crank.shape == ref.crank.shape


def test_sqlite_hot_journal_is_analysed_and_repaired_untouched(tmp_path):
    """Issue 11 item 4: a .db3 left with a hot -journal by a kill mid-transaction was "nothing could
    be recovered (attempt to write a readonly database)" for analyze and record --repair. Both now
    read a rolled-back temporary copy: the committed messages (as counted by Python's sqlite3 on a
    copy), the intact bag's samples, and the bag's files keep their bytes and mtimes."""
    msgs = twin_messages(rpm_start=1500, duration=0.6)
    write_synthetic_bag(tmp_path / "bag", msgs, storage="sqlite3")
    ref = load_bag(tmp_path / "bag")
    (tmp_path / "bag" / "metadata.yaml").unlink()  # the recorder was killed
    n_ref = interrupt_sqlite_write(next((tmp_path / "bag").glob("*.db3")))
    assert n_ref == len(msgs)
    before = snapshot(tmp_path / "bag")
    r, s = analyze(tmp_path / "bag", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert s["recovered"] and any("-journal" in w and "unchanged" in w for w in s["warnings"]), s["warnings"]
    got = load_bag(tmp_path / "bag")
    np.testing.assert_array_equal(got.samples, ref.samples)
    assert got.derived == ref.derived and got.crank.shape == ref.crank.shape
    rp = cli("record", "--repair", tmp_path / "bag", "--out", tmp_path / "fixed", cwd=tmp_path)
    assert rp.returncode == 0 and f"repaired {n_ref} messages" in rp.stdout, rp.stdout + rp.stderr
    assert snapshot(tmp_path / "bag") == before


def test_empty_and_non_bag_inputs(tmp_path):
    (tmp_path / "empty_dir").mkdir()
    one_line_error(cli("analyze", tmp_path / "empty_dir", "--out", tmp_path / "o1", cwd=tmp_path), "holds no bag")
    one_line_error(cli("analyze", tmp_path / "nope", "--out", tmp_path / "o2", cwd=tmp_path), "does not exist")
    (tmp_path / "zero.mcap").write_bytes(b"")
    one_line_error(cli("analyze", tmp_path / "zero.mcap", "--out", tmp_path / "o3", cwd=tmp_path), "zero.mcap")
    (tmp_path / "text.mcap").write_text("this is not an MCAP file\n" * 50)
    one_line_error(cli("analyze", tmp_path / "text.mcap", "--out", tmp_path / "o4", cwd=tmp_path), "text.mcap")


def test_corrupt_message_skips_only_itself(intact, tmp_path):
    _, msgs, ref = intact
    k = 0
    bad_block = None
    with BagWriter(tmp_path / "bag") as w:
        w.add_contract_topics()
        for topic, t, m in msgs:
            if topic == "valvetrain/samples":
                k += 1
                if k == 7:
                    bad_block = m.data.size
                    w.write(topic, t, b"\x00\x01\x00\x00" + b"\xff" * 12)  # CDR header, nonsense body
                    continue
            w.write_msg(topic, t, m)
    r, s = analyze(tmp_path / "bag", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert any("1 undecodable message skipped" in w for w in s["warnings"]), s["warnings"]
    n_lost = bad_block // ref.samples.shape[1]
    assert s["samples"] == ref.samples.shape[0] - n_lost  # the other blocks of the topic are all there


# ------------------------------------------------------------------------ foreign and unknown types
def _custom_typestore():
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    ts = get_typestore(Stores.ROS2_KILTED)
    ts.register(get_types_from_msg(CUSTOM_DEF, CUSTOM))
    return ts


def _write_mixed(path: Path, msgs, storage="mcap", samples_type=None, extra=True, twin=True):
    """A bag of the twin's topics (optionally the samples under a custom type) plus foreign topics:
    /chatter (std_msgs/String), /rosout (rcl_interfaces/Log), /bench/valve_lift (a custom type)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _custom_typestore()
    T = ts.types
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {}

        def conn(name, typ):
            if name not in conns:
                conns[name] = w.add_connection(name, typ, typestore=ts)
            return conns[name]

        for topic, t, m in msgs:
            if not twin and topic != "crank_angle":
                continue
            if topic == "valvetrain/samples" and samples_type:
                lift = T[CUSTOM](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                                 lift_m=float(m.data[4]), cam_angle_rad=float(m.data[1]))
                w.write(conn(topic, samples_type), t, ts.serialize_cdr(lift, samples_type))
                continue
            typ = {"crank_angle": "sensor_msgs/msg/JointState", "valvetrain/joint_states": "sensor_msgs/msg/JointState",
                   "valvetrain/samples": "std_msgs/msg/Float64MultiArray"}.get(topic, "std_msgs/msg/String")
            w.write(conn(topic, typ), t, ts.serialize_cdr(m, typ))
            if extra and topic == "valvetrain/samples":
                w.write(conn("/chatter", "std_msgs/msg/String"), t, ts.serialize_cdr(T["std_msgs/msg/String"](data="hi"),
                                                                                      "std_msgs/msg/String"))
                log = T["rcl_interfaces/msg/Log"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), level=20,
                                                  name="bench", msg="running", file="f", function="g", line=1)
                w.write(conn("/rosout", "rcl_interfaces/msg/Log"), t, ts.serialize_cdr(log, "rcl_interfaces/msg/Log"))
                lift = T[CUSTOM](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), lift_m=0.01, cam_angle_rad=1.0)
                w.write(conn("/bench/valve_lift", CUSTOM), t, ts.serialize_cdr(lift, CUSTOM))
    return path


def test_foreign_topics_beside_the_twin_change_nothing(intact, tmp_path):
    _, msgs, ref = intact
    bag = _write_mixed(tmp_path / "mixed", msgs)
    r, s = analyze(bag, tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert {"/chatter", "/rosout", "/bench/valve_lift"} <= set(s["topics"])
    got = load_bag(bag)
    np.testing.assert_array_equal(got.samples, ref.samples)
    r2, s2 = analyze(Path(intact[0]), tmp_path / "out_ref")
    assert s["event_counts"] == s2["event_counts"] and s["event_counts"].get("float", 0) > 0
    assert s["separation"] == s2["separation"]


def test_only_foreign_topics_is_one_line(tmp_path):
    msgs = twin_messages(duration=0.2)
    bag = _write_mixed(tmp_path / "foreign", [m for m in msgs if m[0] == "valvetrain/samples"], samples_type=None)
    # keep only the foreign topics: rename by rewriting without the twin's
    only = tmp_path / "only_foreign"
    with BagWriter(only) as w:
        w.add_topic("/chatter", "std_msgs/msg/String", qos=[])
        w.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", qos=[])
        w.write_msg("/chatter", 1, typestore().types["std_msgs/msg/String"](data="hello"))
    one_line_error(cli("analyze", only, "--out", tmp_path / "o", cwd=tmp_path), "none of the twin's topics",
                   "/chatter", "/tf_static")
    assert bag.exists()


def test_twin_topic_under_a_type_the_analysis_does_not_know(intact, tmp_path):
    _, msgs, ref = intact
    # samples published by a bench under its own type: skipped with a warning naming both types,
    # the crank speed trace is still analysed
    bag = _write_mixed(tmp_path / "bench", msgs, samples_type=CUSTOM, extra=False)
    r, s = analyze(bag, tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert any(f"has type '{CUSTOM}', expected 'std_msgs/msg/Float64MultiArray'" in w for w in s["warnings"])
    assert s["samples"] == 0 and s["speed_rpm"]["max"] == pytest.approx(ref.crank[:, 2].max() * 30 / np.pi, rel=1e-9)
    # nothing else: one line that says why (the type), not just 'no topics'
    only = _write_mixed(tmp_path / "bench_only", [m for m in msgs if m[0] == "valvetrain/samples"],
                        samples_type=CUSTOM, extra=False)
    one_line_error(cli("analyze", only, "--out", tmp_path / "o2", cwd=tmp_path), "none of the twin's topics",
                   f"has type '{CUSTOM}'")


def test_type_without_any_definition(intact, tmp_path):
    """A foreign type whose definition is not in the bag (old rosbag2 sqlite3 files have none) nor in
    the typestore: the topic is listed and skipped, the twin's topics are analysed in full."""
    _, msgs, ref = intact
    bag = _write_mixed(tmp_path / "nodef", msgs, storage="sqlite3")
    db = next(bag.glob("*.db3"))
    con = sqlite3.connect(db)
    con.execute("DELETE FROM message_definitions WHERE topic_type = ?", (CUSTOM,))
    con.commit()
    con.close()
    r, s = analyze(bag, tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert "/bench/valve_lift" in s["topics"]
    np.testing.assert_array_equal(load_bag(bag).samples, ref.samples)
    # and the reader, asked for that topic, says why it is skipped instead of failing
    from valvetrain_twin.record.bag import BagReader

    with BagReader(bag) as rd:
        assert list(rd.messages(["/bench/valve_lift"])) == []
        assert any(CUSTOM in w and "no definition" in w for w in rd.warnings), rd.warnings
