"""``valvetrain-twin export``: one message / CSV row per sample, read back by independent readers.

The exported MCAP is read with the ``mcap`` + ``mcap_ros2`` packages (not the package's own reader),
the CSV with the standard ``csv`` module; every sample's values and stamps are compared with the
source blocks (for the shipped sample bag: the blocks as ``mcap_ros2`` decodes them from the source)."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks._synthetic_bags import string_msg, twin_messages, write_synthetic_bag
from valvetrain_twin.contract import CHANNEL_INDEX as CI
from valvetrain_twin.contract import CHANNELS, N_CHANNELS
from valvetrain_twin.errors import BagError, InputError
from valvetrain_twin.record.export import (CHANNELS_TOPIC, EXTRA_CHANNELS, JOINTS_TOPIC, export_bag,
                                           stamp_parts)

REPO = Path(__file__).resolve().parent.parent
SAMPLE_BAG = REPO / "bags" / "sample_demo"


def cli(*args, cwd=None) -> subprocess.CompletedProcess:
    """The command in its own process (what a user runs: no traceback may reach the terminal)."""
    return subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=120, cwd=cwd)


def cli_here(capsys, *args) -> subprocess.CompletedProcess:
    """The same command in this process (``cli.main``: the same output, without an interpreter start)."""
    from valvetrain_twin.cli import main

    capsys.readouterr()
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return subprocess.CompletedProcess(args, rc, out.out, out.err)


def one_line_error(r, *needles) -> str:
    assert r.returncode == 2, f"exit {r.returncode}\n{r.stdout}\n{r.stderr}"
    assert "Traceback" not in r.stdout + r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("valvetrain-twin: error: "), r.stderr
    assert all(n in lines[0] for n in needles), lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    """A synthetic bag (1500 -> 2000 rpm, float above 1700 rpm, 0.6 s) with two events and a diagnostic,
    and the samples written into it (rows in time order)."""
    d = tmp_path_factory.mktemp("synth")
    msgs = twin_messages(rpm_start=1500, rpm_end=2000, duration=0.6, float_rpm=1700, block_samples=97)
    t_mid = msgs[len(msgs) // 2][1]
    msgs += [("valvetrain/events", t_mid, string_msg({"kind": "float", "n": 1})),
             ("valvetrain/events", t_mid + 1000, string_msg({"kind": "bounce", "n": 2}))]
    msgs.sort(key=lambda m: m[1])
    write_synthetic_bag(d / "bag", msgs, flush_period=1e-3)   # many chunks: a cut file keeps a prefix
    rows = np.concatenate([np.asarray(m.data).reshape(-1, N_CHANNELS) for t, _, m in msgs if t == "valvetrain/samples"])
    assert rows.shape[0] > 1000 and rows[:, CI["contact_lost"]].any()
    return d / "bag", rows, msgs


def read_mcap(folder: Path):
    """{topic: [(log_time, publish_time, schema name, decoded message)]} of every .mcap file in ``folder``."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    files = sorted(folder.glob("*.mcap"))
    assert files, f"no .mcap in {folder}"
    for f in files:
        with open(f, "rb") as fh:
            r = make_reader(fh, decoder_factories=[DecoderFactory()])
            for schema, channel, message, ros_msg in r.iter_decoded_messages(log_time_order=True):
                out.setdefault(channel.topic, []).append((message.log_time, message.publish_time, schema.name, ros_msg))
    return out


def check_exported(got: dict, rows: np.ndarray) -> None:
    """Every exported sample message against the source rows: names, values (bit for bit), stamps."""
    js, ch = got[JOINTS_TOPIC], got[CHANNELS_TOPIC]
    assert len(js) == len(ch) == rows.shape[0]
    t = rows[:, CI["time"]]
    for i, ((lt, pt, sname, m), (lt2, _, sname2, m2)) in enumerate(zip(js, ch)):
        assert sname == sname2 == "sensor_msgs/msg/JointState"
        r = rows[i]
        assert list(m.name) == ["camshaft", "valve"]
        assert list(m.position) == [r[CI["cam_angle"]], r[CI["valve_lift"]]]
        assert list(m.velocity) == [r[CI["cam_speed"]], r[CI["valve_velocity"]]]
        assert list(m.effort) == [r[CI["drive_torque"]], r[CI["contact_force"]]]
        assert list(m2.name) == list(EXTRA_CHANNELS)
        assert list(m2.position) == [r[CI[c]] for c in EXTRA_CHANNELS]
        assert len(m2.velocity) == len(m2.effort) == 0
        # the stamp is the sample time (to the ns), the same in the header and the bag's log time
        for mm in (m, m2):
            sec, ns = mm.header.stamp.sec, mm.header.stamp.nanosec
            assert 0 <= ns < 1_000_000_000
            base = math.floor(t[i])
            assert sec in (base, base + 1)
            assert abs((sec - base) + ns * 1e-9 - (t[i] - base)) <= 0.6e-9, (i, sec, ns, t[i])
        assert lt == lt2 == pt == sec * 1_000_000_000 + ns
    assert all(a[0] <= b[0] for a, b in zip(js, js[1:]))   # samples in time order


def test_every_sample_to_mcap_read_by_mcap_ros2(synth, tmp_path):
    bag, rows, msgs = synth
    res = export_bag(bag, tmp_path / "out")
    assert res.samples_read == res.samples_written == rows.shape[0] and not res.warnings
    got = read_mcap(tmp_path / "out")
    check_exported(got, rows)
    # the other topics come along under their absolute names, unchanged, at their log times
    assert "valvetrain/samples" not in got and "/valvetrain/samples" not in got
    ev = got["/valvetrain/events"]
    assert [json.loads(m.data)["kind"] for _, _, _, m in ev] == ["float", "bounce"]
    src_ev = [t for topic, t, _ in msgs if topic == "valvetrain/events"]
    assert [lt for lt, _, _, _ in ev] == src_ev
    n_crank = sum(1 for topic, _, _ in msgs if topic == "crank_angle")
    assert len(got["/crank_angle"]) == n_crank == res.passthrough["/crank_angle"]
    # the bag folder is a rosbag2 bag the package (and ros2 bag) reads again
    from valvetrain_twin.record.bag import BagReader

    r = BagReader(tmp_path / "out")
    assert r.topics[JOINTS_TOPIC].count == rows.shape[0] and not r.recovered


def test_every_nth_sample_and_csv(synth, tmp_path):
    bag, rows, _ = synth
    res = export_bag(bag, tmp_path / "every7", every=7, compression="none")
    want = rows[np.arange(rows.shape[0]) % 7 == 0]
    assert res.samples_written == want.shape[0] < rows.shape[0] / 6
    check_exported(read_mcap(tmp_path / "every7"), want)

    res = export_bag(bag, tmp_path / "s.csv", fmt="csv", every=3)
    with open(tmp_path / "s.csv", newline="") as f:
        table = list(csv.reader(f))
    assert table[0] == [f"{n}[{u}]" for n, u in CHANNELS] and table[0][0] == "time[s]"
    got = np.array([[float(x) for x in row] for row in table[1:]])
    np.testing.assert_array_equal(got, rows[::3])   # 17 significant digits: bit for bit
    assert res.samples_written == got.shape[0]


def test_stamp_parts_carry_and_rounding():
    sec, ns = stamp_parts(np.array([1.9999999999, 2.0, 1.7e9 + 0.25, 0.0]))
    assert sec.tolist() == [2, 2, 1_700_000_000, 0] and ns.tolist() == [0, 0, 250_000_000, 0]


def test_shipped_sample_bag_against_its_blocks(tmp_path, capsys):
    """A real recording: every sample of the shipped demo bag, against the blocks as mcap_ros2 decodes them."""
    src = read_mcap(SAMPLE_BAG)
    rows = np.concatenate([np.asarray(m.data, float).reshape(-1, N_CHANNELS) for _, _, _, m in src["/valvetrain/samples"]])
    r = cli_here(capsys, "export", SAMPLE_BAG, "--out", tmp_path / "demo_export", "--every", "5")
    assert r.returncode == 0, r.stderr
    assert f"{rows[::5].shape[0]:,} of {rows.shape[0]:,} samples (one in 5)" in r.stdout, r.stdout
    got = read_mcap(tmp_path / "demo_export")
    check_exported(got, rows[::5])
    assert len(got["/diagnostics"]) == len(src["/diagnostics"])
    assert len(got["/valvetrain/events"]) == len(src["/valvetrain/events"]) > 0
    r = cli_here(capsys, "export", SAMPLE_BAG, "--out", tmp_path / "demo.csv")
    assert r.returncode == 0 and "(csv," in r.stdout, r.stderr
    with open(tmp_path / "demo.csv", newline="") as f:
        got = np.array([[float(x) for x in row] for row in list(csv.reader(f))[1:]])
    np.testing.assert_array_equal(got, rows)


def test_truncated_bag_exports_what_is_recovered(synth, tmp_path):
    bag, rows, _ = synth
    cut = tmp_path / "cut"
    shutil.copytree(bag, cut)
    (cut / "metadata.yaml").unlink()
    f = next(cut.glob("*.mcap"))
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    r = cli("export", cut, "--out", tmp_path / "cut.csv", cwd=tmp_path)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert "warning:" in r.stdout and "recover" in r.stdout, r.stdout
    with open(tmp_path / "cut.csv", newline="") as fh:
        got = np.array([[float(x) for x in row] for row in list(csv.reader(fh))[1:]])
    assert 0 < got.shape[0] < rows.shape[0]
    np.testing.assert_array_equal(got, rows[: got.shape[0]])   # a prefix: nothing before the cut is lost


def test_bad_input_is_one_line(synth, tmp_path, capsys):
    bag, _, _ = synth
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "x_0.mcap").write_bytes(b"not an mcap file at all")
    one_line_error(cli_here(capsys, "export", tmp_path / "junk", "--out", tmp_path / "o1"), "junk")
    one_line_error(cli_here(capsys, "export", tmp_path / "nope", "--out", tmp_path / "o2"), "nope")
    (tmp_path / "file").write_text("x")
    one_line_error(cli_here(capsys, "export", bag, "--out", tmp_path / "file" / "out"), "--out", "does not exist")
    one_line_error(cli_here(capsys, "export", bag, "--out", tmp_path / "file"), "--out", "exists already")
    one_line_error(cli_here(capsys, "export", bag, "--out", tmp_path / "o3", "--every", "0"), "--every")
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o3").exists()
    # a bag without sample blocks
    only = [m for m in twin_messages(duration=0.2) if m[0] == "crank_angle"]
    write_synthetic_bag(tmp_path / "crank_only", only)
    with pytest.raises(BagError, match="no 'valvetrain/samples' messages"):
        export_bag(tmp_path / "crank_only", tmp_path / "o4")
    with pytest.raises(InputError, match="--format"):
        export_bag(bag, tmp_path / "o5", fmt="parquet")
    # a write that fails midway (a full disk) is one line too
    if Path("/dev/full").exists():
        with pytest.raises(InputError, match="cannot write"):
            from valvetrain_twin.record import export as ex

            res = ex.ExportResult(Path("/dev/full"), "csv")
            from valvetrain_twin.record.bag import BagReader

            ex._write_csv(BagReader(bag), Path("/dev/full"), 1, res)


# ---------------------------------------------------------------------------------- Foxglove layout
LAYOUT = REPO / "config" / "foxglove" / "valvetrain_twin.json"
PANEL_TYPES = {"Plot", "DiagnosticSummary", "DiagnosticStatusPanel", "RawMessages"}


def _leaves(node):
    if isinstance(node, str):
        return [node]
    assert set(node) >= {"first", "second", "direction"} and node["direction"] in ("row", "column"), node
    return _leaves(node["first"]) + _leaves(node["second"])


def _resolve(path: str, msgs_by_topic: dict):
    """Values of a Foxglove message path ``/topic.field[i]`` over the decoded messages of its topic."""
    import re

    m = re.fullmatch(r"(/[\w/]+)\.(\w+)\[(\d+)\]", path)
    assert m, f"message path {path!r} is not /topic.field[i]"
    topic, fld, i = m.group(1), m.group(2), int(m.group(3))
    assert topic in msgs_by_topic, f"{path}: topic {topic} is not in the export"
    return np.array([getattr(msg, fld)[i] for _, _, _, msg in msgs_by_topic[topic]])


def test_foxglove_layout_names_what_the_export_holds(synth, tmp_path):
    """The shipped layout is valid JSON, every panel of its mosaic is configured (and only those), each
    plot path resolves on an exported bag to the channel its label names, and the diagnostics and events
    panels name topics the export of the shipped sample bag holds."""
    doc = json.loads(LAYOUT.read_text(encoding="utf-8"))
    assert set(doc) >= {"configById", "layout", "globalVariables", "playbackConfig"}
    ids = _leaves(doc["layout"])
    assert sorted(ids) == sorted(doc["configById"]) and len(set(ids)) == len(ids)
    assert {i.split("!")[0] for i in ids} <= PANEL_TYPES
    bag, rows, _ = synth
    export_bag(bag, tmp_path / "exp")
    got = read_mcap(tmp_path / "exp")
    plotted = set()
    for pid, cfg in doc["configById"].items():
        if not pid.startswith("Plot!"):
            continue
        assert cfg["xAxisVal"] == "timestamp" and cfg["paths"]
        for p in cfg["paths"]:
            chan = p["label"].split(" [")[0]
            unit = dict(CHANNELS)[chan]
            assert p["label"] == f"{chan} [{unit}]" and p["timestampMethod"] == "receiveTime"
            np.testing.assert_array_equal(_resolve(p["value"], got), rows[:, CI[chan]], err_msg=p["value"])
            plotted.add(chan)
    assert {"valve_lift", "valve_velocity", "valve_acceleration", "contact_force"} <= plotted
    demo = tmp_path / "demo"
    export_bag(SAMPLE_BAG, demo, every=50)
    demo_topics = set(read_mcap(demo))
    cfg = doc["configById"]
    diag = [c["topicToRender"] for k, c in cfg.items() if k.startswith("Diagnostic")]
    events = [c["topicPath"] for k, c in cfg.items() if k.startswith("RawMessages")]
    assert diag == ["/diagnostics"] and events == ["/valvetrain/events"]
    assert set(diag + events) <= demo_topics, demo_topics


def test_rclpy_reads_the_exported_messages(synth, tmp_path):
    """The exported CDR decodes with ROS 2's own deserialiser (what rosbag2 / PlotJuggler's ROS 2 plugin
    use), not only with mcap_ros2: the bytes built from the template are the real JointState layout."""
    pytest.importorskip("rclpy", reason="rclpy not importable (install the [ros] extra)")
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    bag, rows, _ = synth
    export_bag(bag, tmp_path / "out", every=11, compression="none")
    from mcap.reader import make_reader

    want = rows[np.arange(rows.shape[0]) % 11 == 0]
    got = {JOINTS_TOPIC: [], CHANNELS_TOPIC: []}
    with open(next((tmp_path / "out").glob("*.mcap")), "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(topics=list(got)):
            got[channel.topic].append(deserialize_message(message.data, JointState))
    assert len(got[JOINTS_TOPIC]) == len(got[CHANNELS_TOPIC]) == want.shape[0]
    for r, m, m2 in zip(want, got[JOINTS_TOPIC], got[CHANNELS_TOPIC]):
        assert list(m.name) == ["camshaft", "valve"] and list(m2.name) == list(EXTRA_CHANNELS)
        assert list(m.position) == [r[CI["cam_angle"]], r[CI["valve_lift"]]]
        assert list(m.effort) == [r[CI["drive_torque"]], r[CI["contact_force"]]]
        assert list(m2.position) == [r[CI[c]] for c in EXTRA_CHANNELS]
        sec, ns = stamp_parts(np.array([r[CI["time"]]]))
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (int(sec[0]), int(ns[0]))


def test_samples_without_a_stampable_time_are_named_not_fatal(tmp_path):
    """A NaN or negative sample time cannot be a ROS stamp: those samples are left out with a warning
    that counts them; the CSV keeps every row as it is."""
    from benchmarks._synthetic_bags import block_msg, sample_blocks

    blocks = list(sample_blocks(rpm_start=1200, duration=0.1, block_samples=50, t0=0.0))
    blocks[1][3, CI["time"]] = np.nan
    blocks[1][4, CI["time"]] = -1.0
    msgs = [("valvetrain/samples", 1000 + i, block_msg(b)) for i, b in enumerate(blocks)]
    write_synthetic_bag(tmp_path / "bag", msgs)
    rows = np.vstack(blocks)
    res = export_bag(tmp_path / "bag", tmp_path / "out")
    assert res.samples_written == rows.shape[0] - 2
    assert any("2 sample(s) with a time outside" in w for w in res.warnings), res.warnings
    keep = np.isfinite(rows[:, CI["time"]]) & (rows[:, CI["time"]] >= 0)
    check_exported(read_mcap(tmp_path / "out"), rows[keep])
    res = export_bag(tmp_path / "bag", tmp_path / "out.csv", fmt="csv")
    assert res.samples_written == rows.shape[0]
