"""valvetrain-twin demo: profile mapping (no ROS), launch file sanity, and one short real run."""

from __future__ import annotations

import ast
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from valvetrain_twin import crank_profile as cp
from valvetrain_twin import demo
from valvetrain_twin.units import CRANK_PER_CAM, RPM

REPO = Path(__file__).resolve().parent.parent
DERIVED = {"qs_separation_speed_rpm": 2400.0, "surge_hz": 320.0, "omega_n_rad_s": 5400.0}


def _signal_from(params: dict) -> cp.CrankSignal:
    keys = ("rpm", "low_rpm", "high_rpm", "period_s", "ramp_s", "hold_s", "cycles", "steps_rpm", "step_s",
            "transition_s", "csv_path")
    prof = cp.build_profile(params["profile"], **{k: params[k] for k in keys if k in params})
    imp_keys = {f.name for f in cp.Imperfections.__dataclass_fields__.values()}
    return cp.CrankSignal(prof, imperfections=cp.Imperfections(**{k: v for k, v in params.items() if k in imp_keys}))


@pytest.mark.parametrize("name", demo.PROFILES)
def test_every_demo_profile_builds_a_valid_crank_signal(name):
    p = demo.crank_params_for(name, 30.0, DERIVED)
    assert p["duration"] == 30.0
    sig = _signal_from(p)
    w = sig.profile.speed([0.0, 15.0, 29.9])
    assert all(x >= 0 for x in w)


def test_default_profile_passes_overspeed_and_separation():
    idle, rated, over = demo.engine_speeds()
    p = demo.crank_params_for("overspeed", 40.0, DERIVED)
    assert p["profile"] == "sweep" and p["low_rpm"] == idle
    assert p["high_rpm"] > over and p["high_rpm"] >= 1.1 * DERIVED["qs_separation_speed_rpm"] - 1e-9
    sig = _signal_from(p)
    assert float(sig.profile.speed(20.0)) == pytest.approx(p["high_rpm"] * RPM)   # top at mid-run
    assert float(sig.profile.speed(40.0)) == pytest.approx(idle * RPM)            # back to idle


def test_resonance_speed_puts_a_cam_harmonic_on_the_surge_frequency():
    rpm = demo.resonance_rpm(DERIVED, 700.0, 2300.0)
    omega_cam = rpm * RPM / CRANK_PER_CAM
    k = 2 * math.pi * DERIVED["surge_hz"] / omega_cam
    assert 700.0 <= rpm <= 2300.0 and abs(k - round(k)) < 1e-9
    # the highest such speed: the next lower order would exceed the range
    assert CRANK_PER_CAM * 2 * math.pi * DERIVED["surge_hz"] / (round(k) - 1) / RPM > 2300.0


def test_ros_value_literals():
    assert demo.ros_value(1.0) == "1.0" and demo.ros_value(2) == "2" and demo.ros_value(True) == "true"
    assert demo.ros_value([600.0, 1200.0]) == "[600.0,1200.0]" and demo.ros_value("") == "''"
    assert demo.ros_value(1e-5) == "1e-05"


def test_bad_arguments_are_one_line_errors(capsys, monkeypatch):
    from valvetrain_twin.cli import main

    monkeypatch.setattr(demo, "EXTRA_PROCESSES", [])   # the command installs the recorder hooks
    monkeypatch.setattr(demo, "POST_RUN_HOOKS", [])

    assert main(["demo", "--duration", "-1"]) == 2
    err = capsys.readouterr().err
    assert "--duration" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit):
        main(["demo", "--profile", "warp"])


def _ev(kind, cam0, cam1, rpm, **kw):
    th0 = 100 * 2 * math.pi + math.radians(cam0)
    d = {"kind": kind, "time_start_s": 1.797e9, "cam_start_rad": th0, "cam_end_rad": th0 + math.radians(cam1 - cam0),
         "cam_start_deg": cam0 % 360, "cam_end_deg": cam1 % 360, "crank_start_deg": (2 * cam0) % 720,
         "crank_end_deg": (2 * cam1) % 720, "span_cam_deg": cam1 - cam0, "speed_rpm": rpm, "cycle": 100}
    d.update(kw)
    return d


def test_format_summary_is_an_engineers_summary_grouped_by_kind():
    evs = ([_ev("float", 100.0 + i, 120.0 + i, 2500.0 + 10 * i, min_contact_force_n=0.0, max_separation_m=1e-4 * i)
            for i in range(7)]
           + [_ev("bounce", 250.0, 252.0, 2300.0 + i, seating_velocity_m_s=0.5 + 0.1 * i, bounce_height_m=1e-4,
                  bounce_index=1 + i % 2) for i in range(3)]
           + [_ev("resonance", 0.0, 359.5, r, order=14, target="surge", target_hz=252.0, relative_amplitude=0.216)
              for r in (2121.0, 2220.0)]
           + [_ev("resonance", 0.0, 359.5, 2677.0, order=11, target="surge", target_hz=252.0, relative_amplitude=0.167)])
    s = {"profile": "overspeed", "duration_s": 40.0, "wall_s": 45.0, "samples": 500000, "blocks": 8000,
         "blocks_out_of_order": 0, "max_engine_rpm": 2925.0, "out_dir": "/tmp/x",
         "crank_params": {"profile": "sweep", "low_rpm": 700.0, "high_rpm": 2925.0},
         "derived": {"f_n_hz": 819.2, "omega_n_rad_s": 5147.3, "surge_hz": 252.2, "valve": "exhaust", "model": "1dof"},
         "events": evs, "event_counts": {"float": 7, "bounce": 3, "resonance": 3},
         "monitor_params": {"params": {"omega_ratio_min": 10.0, "delta_d_limit": 1e-4, "harmonic_min_pct": 6.0,
                                       "harmonic_max": 40, "resonance_band_pct": 3.0}},
         "diagnostics": {"monitor_node: valvetrain monitor": {"level": "STALE", "message": "no input"}},
         "diagnostics_final": {"monitor_node: valvetrain monitor": {"level": "OK", "message": "no float"}},
         "diagnostics_worst_status": {"monitor_node: valvetrain monitor": {"level": "ERROR", "message": "valve float"}},
         "extras": {"bag": "/tmp/x/bag", "rrd": "/tmp/x/demo.rrd", "analysis": "/tmp/x/analysis",
                    "live_events_found_offline": "13/13", "monitor_config": "recorded", "rrd_verify": "ok"}}
    text = demo.format_summary(s)
    lines = text.splitlines()
    assert len(lines) <= 40
    flt = next(ln for ln in lines if ln.strip().startswith("float"))
    assert "7 event(s)" in flt and "onset 2500 rpm" in flt and "2500–2560 rpm" in flt
    assert "cam 100.0–126.0°" in flt and "crank 200.0–252.0°" in flt
    assert "max separation 0.600 mm (at 2560 rpm)" in text and "min contact force 0.0 N" in text
    assert "max seating velocity 0.70 m/s" in text and "max bounce height 0.100 mm" in text
    k14 = next(ln for ln in lines if "k=14" in ln)
    assert "spring surge 252 Hz" in k14 and "met at 2160 rpm" in k14 and "2121, 2220" in k14 and "22 %" in k14
    assert "weighed: ≥ 6 % of the strongest" in text
    # Ω/ω and δ_d at the top speed (cam ω = engine / 2); δ_d = 1e-4 at ω = Ω/100 = 983 engine rpm
    w = 2925.0 * RPM / CRANK_PER_CAM
    top = next(ln for ln in lines if "top speed 2925 rpm" in ln)
    assert f"Ω/ω = {5147.3 / w:.1f}" in top and f"{(w / 5147.3) ** 2:.2e}" in top
    assert f"from {CRANK_PER_CAM * 5147.3 / 100 / RPM:.0f} rpm" in top
    assert "final OK (no float)" in text and "worst ERROR (valve float)" in text and "then STALE" in text
    assert "found 13 of the 13 events the monitor published live (heard live 13)" in text and "/tmp/x/demo.rrd" in text and "/tmp/x/events.jsonl" in text
    for bad in ("e+09", "e-12", "1797", "time_start"):  # no epoch seconds, no raw dicts
        assert bad not in text, bad


def test_circular_range_across_zero():
    from valvetrain_twin.analysis.findings import circular_range

    assert circular_range([350.0, 355.0], [5.0, 10.0], 360.0) == pytest.approx((350.0, 10.0))
    assert circular_range([100.0], [120.0], 360.0) == pytest.approx((100.0, 120.0))


def test_launch_file_compiles_and_names_real_executables():
    src = (REPO / "launch" / "twin.launch.py").read_text()
    tree = ast.parse(src)
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    exes = {kw.value.value for n in ast.walk(tree) if isinstance(n, ast.Call)
            for kw in n.keywords if kw.arg == "executable"}
    assert exes == {"crank_publisher", "sim_node", "monitor_node"}
    setup = (REPO / "setup.py").read_text()
    for exe in exes:
        assert f'"{exe} = valvetrain_twin.ros.' in setup
        mod = setup.split(f'"{exe} = ')[1].split(":")[0]
        assert (REPO / (mod.replace(".", "/") + ".py")).is_file()


def test_params_files_are_ros_params_with_float_literals():
    import yaml

    for name, node in (("crank_publisher.yaml", "crank_publisher"), ("sim_node.yaml", "sim_node"),
                       ("twin.yaml", "crank_publisher")):
        text = (REPO / "config" / name).read_text()
        data = yaml.safe_load(text)
        params = data[node]["ros__parameters"]
        assert params
        for k in ("rate_hz", "spacing_deg", "duration", "high_rpm", "block_max_delay_s"):
            if k in params:
                assert isinstance(params[k], float), (name, k)


@pytest.mark.ros
@pytest.mark.parametrize("composed", [False, True], ids=["processes", "composed"])
def test_short_demo_runs_end_to_end_and_exits_0(tmp_path, ros_env, composed):
    """4 s of the default sweep, recorded: exit 0, every sample in order, and `analyze` of its bag
    (with the live monitor's recorded settings) finds every event the live monitor published.
    Composed (sim_node and monitor_node in one twin_node process), the same holds."""
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", "demo", "--duration", "4", "--out", str(out),
                        "--domain-id", ros_env["ROS_DOMAIN_ID"]] + (["--composed"] if composed else []),
                       env=ros_env, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "== valvetrain twin demo ==" in p.stdout and "Traceback" not in p.stdout + p.stderr
    s = json.loads((out / "summary.json").read_text())
    # the report is the engineer's summary, short, without raw dicts or epoch times
    report = p.stdout[p.stdout.index("== valvetrain twin demo =="):]
    assert len(report.splitlines()) <= 40 and "e+09" not in report and "{" not in report
    assert "verdict: final" in report and "final STALE" not in report
    assert s["diagnostics_final"] and all(v["level"] != "STALE" for v in s["diagnostics_final"].values())
    # offline = live: analyze of the demo's bag reproduces every live event (kind, cam range within
    # one sample spacing, speed)
    from valvetrain_twin.analysis.bag_analysis import analyze_bag

    live = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    assert len(live) == len(s["events"]) > 0 and {e["kind"] for e in live} >= {"float"}
    a = analyze_bag(out / "bag").summary
    assert a["monitor"]["source"] == "recorded"
    assert a["monitor"]["params"] == s["monitor_params"]["params"]
    assert len(a["live_events"]) == len(live)
    c = a["live_vs_offline"]
    # sim_node's restarts share the topic; the run starts once, on the settled cycle, and never again
    restarts = [e for e in live if e["kind"] == "restart"]
    assert [(e["reason"], e["start_state"]) for e in restarts] == [("first_reading", "settled cycle")]
    verdicts = [e for e in live if e["kind"] != "restart"]
    assert c["restarts"] == 1
    assert c["matched"] == c["live"] == len(verdicts), c["unmatched_live"][:3]
    assert c["tolerance"]["cam_angle_deg"] <= 0.5 + 1e-6
    assert s["extras"]["live_events_found_offline"] == f"{len(verdicts)}/{len(verdicts)}"
    # the bag holds every sample sim_node published (its own count); the demo's listener is only an
    # observer that may miss the last blocks on a loaded machine (seen: 42,270 heard of 43,495 recorded)
    assert a["samples"] == s["published"]["samples"] >= s["samples"]
    assert s["extras"]["recording_complete"] is True
    assert s["samples"] > 1000 and s["blocks_out_of_order"] == 0
    assert s["derived"]["f_n_hz"] > 0
    sim_proc = "twin_node" if composed else "sim_node"
    assert set(s["exit_codes"]) >= {sim_proc, "crank_publisher"} and all(v == 0 for v in s["exit_codes"].values())
    assert ("monitor_node" in s["exit_codes"]) is not composed
    # both nodes reported, whichever process they ran in
    names = " ".join(s["diagnostics_final"])
    assert "sim_node" in names and "monitor_node" in names, names
    # the sweep reached past idle: samples of 4 s at a mean above idle (0.5 deg spacing)
    idle = demo.engine_speeds()[0]
    assert s["samples"] >= 0.9 * 4 * idle / 60 * 360 / 2 / 0.5
    for n in (sim_proc, "crank_publisher"):
        assert (out / f"{n}.log").is_file()


@pytest.mark.ros
def test_extra_process_hook_starts_and_stops_with_the_nodes(tmp_path, ros_env, monkeypatch):
    flag = tmp_path / "got_sigint"
    script = tmp_path / "extra.py"
    script.write_text("import signal, sys, time, pathlib\n"
                      "def h(*a):\n"
                      f"    pathlib.Path({str(flag)!r}).write_text('ok'); sys.exit(0)\n"
                      "signal.signal(signal.SIGINT, h)\n"
                      "while True: time.sleep(0.05)\n")
    seen = []
    monkeypatch.setattr(demo, "EXTRA_PROCESSES", [lambda ctx: [demo.ProcessSpec("extra", [sys.executable, str(script)])]])
    monkeypatch.setattr(demo, "POST_RUN_HOOKS", [lambda ctx, summary: seen.append(ctx.out_dir) or {"hook": "ran"}])
    s = demo.run_demo(duration=2.0, out_dir=tmp_path / "run", domain_id=int(ros_env["ROS_DOMAIN_ID"]),
                      printer=lambda _t: None, with_monitor=False)
    assert flag.read_text() == "ok" and s["exit_codes"]["extra"] == 0
    assert seen == [tmp_path / "run"] and s["extras"] == {"hook": "ran"}


@pytest.mark.ros
def test_demo_config_and_set_reach_sim_node(tmp_path, ros_env):
    """`demo --config/--set` (issue 2 §3: --set on every command that takes a config): the override
    reaches sim_node, whose latched derived quantities (received by the demo over DDS) show it."""
    from valvetrain_twin.config import load_config
    from valvetrain_twin.dynamics import derived_quantities, load_valvetrain

    item = "valvetrains.exhaust.springs.0.preload_n=650.0"
    want = derived_quantities(load_valvetrain(load_config(None, [item])[0], valve="exhaust"))
    base = derived_quantities(load_valvetrain(load_config(None)[0], valve="exhaust"))
    assert want["qs_separation_speed_rpm"] > base["qs_separation_speed_rpm"] + 50
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", "demo", "--duration", "2", "--out", str(out),
                        "--no-record", "--domain-id", ros_env["ROS_DOMAIN_ID"], "--set", item],
                       env=ros_env, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stdout + p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["derived"].get("overrides") == [item], "derived must be sim_node's latched message, with the override"
    assert s["derived"]["qs_separation_speed_rpm"] == pytest.approx(want["qs_separation_speed_rpm"], rel=1e-9)


@pytest.mark.parametrize("args, needle", [
    (["--set", "valvetrains.exhaust.valve.mas_kg=0.3"], "did you mean 'mass_kg'"),
    (["--set", "valvetrains.exhaust.valve.mass_kg=-0.3"], "valvetrains.exhaust.valve.mass_kg"),
    (["--config", "/nonexistent/x.yaml"], "does not exist"),
    (["--camshaft", "/nonexistent/cam.yaml"], "does not exist"),
    (["--camshaft", "--set", "camshaft.lobes.c3_exhaust.valvetrain=nosuch"], "camshaft.lobes.c3_exhaust.valvetrain"),
    (["--camshaft", "--config", "config/dmu_engine.yaml"], "names its valvetrain config"),
    (["--camshaft", "--spacing-deg", "0"], "--spacing-deg"),
])
def test_demo_refuses_a_bad_config_before_starting_anything(tmp_path, args, needle):
    """Single valve and camshaft: one error line, exit 2, no traceback, no run folder."""
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", "demo", "--out", str(out), *args],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stdout + p.stderr
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("valvetrain-twin: error:") and needle in err[0], p.stderr
    assert "Traceback" not in p.stdout + p.stderr
    assert not out.exists(), "a refused config must not leave a run folder behind"


def test_domain_ids_are_the_valid_ones_and_a_random_one_is_free():
    """`demo --domain-id` took only 0-101 and a random domain was not checked (issue 11 §8)."""
    from valvetrain_twin.errors import InputError

    assert demo.check_domain_id(0) == 0 and demo.check_domain_id(101) == 101 and demo.check_domain_id(232) == 232
    for bad in (102, 214, 233, -1, True, 1.5):
        with pytest.raises(InputError, match="0-101 or 215-232"):
            demo.check_domain_id(bad)
    seen, said = [], []

    def probe(d):
        seen.append(d)
        return ["someone_else"] if len(seen) < 3 else []

    d = demo.pick_free_domain(probe=probe, printer=said.append)
    assert len(seen) == 3 and d == seen[-1] and 1 <= d <= 100
    assert sum("is in use on this host (someone_else)" in s for s in said) == 2


@pytest.mark.ros
def test_nodes_in_a_domain_are_seen_before_the_demo_uses_it(ros_env):
    from _ros_helpers import output, spawn, stop

    d = int(ros_env["ROS_DOMAIN_ID"])
    p = spawn("sim", ros_env, {"spacing_deg": 1.0})
    try:
        names = []
        end = time.monotonic() + 60
        while time.monotonic() < end and "sim_node" not in names and p.poll() is None:
            names = demo.nodes_in_domain(d, seconds=1.0)
        assert "sim_node" in names, output(p)
    finally:
        stop(p)


# ------------------------------------------------------------------ demo --camshaft (issue 16 §2)

def test_camshaft_demo_speeds_pass_every_lobes_separation():
    """The camshaft's sweep is chosen for the lobe with the highest quasi-static separation speed."""
    d = {"mode": "camshaft", "lobes": [{"lobe": "a", "qs_separation_speed_rpm": 2400.0, "surge_hz": 300.0},
                                       {"lobe": "b", "qs_separation_speed_rpm": 2800.0, "surge_hz": 250.0},
                                       {"lobe": "c", "qs_separation_speed_rpm": float("nan")}]}
    assert demo.camshaft_speed_basis(d)["lobe"] == "b"
    p = demo.crank_params_for("overspeed", 10.0, d)
    assert p["high_rpm"] == pytest.approx(max(1.12 * demo.engine_speeds()[2], 1.1 * 2800.0))


def test_publisher_counts_read_the_camshaft_monitors_events():
    """monitor_node in camshaft mode reports its events on `<node>: camshaft` (was "not reported")."""
    from valvetrain_twin.analysis.bag_analysis import publisher_counts

    st = {"monitor_node: camshaft": {"values": {"lobes": "a, b", "lobes not OK": "none", "events published": "17"}},
          "monitor_node: a": {"values": {"lobe": "a", "events published": "99"}}}
    assert publisher_counts(st)["events"] == 17
    assert publisher_counts({"sim_node: camshaft": {"values": {"events published": "5"}}})["events"] is None


def test_camshaft_summary_names_every_lobe_live_beside_offline():
    evs = [_ev("float", 100.0 + i, 120.0 + i, 2500.0 + 10 * i, min_contact_force_n=0.0, max_separation_m=2e-4,
               lobe="c5_exhaust", cylinder=5, valvetrain="exhaust") for i in range(4)]
    lobes = [{"lobe": "c1_exhaust", "cylinder": 1, "valvetrain": "exhaust"},
             {"lobe": "c5_exhaust", "cylinder": 5, "valvetrain": "exhaust"}]
    s = {"profile": "constant", "duration_s": 3.0, "wall_s": 30.0, "samples": 30000, "blocks": 300,
         "blocks_out_of_order": 0, "max_engine_rpm": 2100.0, "out_dir": "/tmp/x",
         "crank_params": {"profile": "constant", "rpm": 2100.0},
         "derived": {"mode": "camshaft", "lobes": lobes}, "events": evs, "event_counts": {"float": 4},
         "camshaft": {"config": "/c/cam.yaml", "lobes": ["c1_exhaust", "c5_exhaust"], "spacing_deg": 1.0,
                      "coupling_samples": 1, "shaft_eigenfrequencies_hz": [559.0, 1662.0],
                      "live_events_by_lobe": {"c1_exhaust": {}, "c5_exhaust": {"float": 4}},
                      "input_lag_worst_ms": 40.0, "input_lag_last_ms": 3.0},
         "diagnostics": {"monitor_node: camshaft": {"level": "ERROR", "message": "2 lobes, c5_exhaust ERROR"},
                         "monitor_node: c5_exhaust": {"level": "ERROR", "message": "c5_exhaust: valve float"}},
         "diagnostics_final": {"monitor_node: camshaft": {"level": "ERROR", "message": "2 lobes, c5_exhaust ERROR"},
                               "monitor_node: c1_exhaust": {"level": "OK", "message": "c1_exhaust: no float"},
                               "monitor_node: c5_exhaust": {"level": "ERROR", "message": "c5_exhaust: valve float"}},
         "diagnostics_worst_status": {"monitor_node: c5_exhaust": {"level": "ERROR", "message": "c5_exhaust: valve float"}},
         "extras": {"lobes": {"c1_exhaust": {"offline_events": {}, "live": 0, "matched": 0},
                              "c5_exhaust": {"offline_events": {"float": 5}, "live": 4, "matched": 4,
                                             "separation_speed_rpm": 1400.0}},
                    "live_events_found_offline": "4/4", "monitor_config": "recorded", "rrd_verify": "ok"}}
    text = demo.format_summary(s)
    assert "the whole camshaft" in text and "2 lobes of /c/cam.yaml, spacing 1 cam°" in text
    assert "at most 40 ms behind the crank input" in text and "too busy" not in text
    assert "monitor: 4 event(s) in 1 of 2 lobes: float 4" in text
    c1 = next(ln for ln in text.splitlines() if "c1_exhaust (cylinder 1, exhaust)" in ln)
    assert "final OK" in c1 and "no event live, none offline" in c1
    lines = text.splitlines()
    i = next(k for k, ln in enumerate(lines) if "c5_exhaust (cylinder 5, exhaust)" in ln)
    assert "worst ERROR (valve float), final ERROR" in lines[i]
    assert lines[i + 1].split() [:4] == ["live:", "float", "4", "from"] and "max separation 0.200 mm" in lines[i + 1]
    assert "offline: float 5; 4 of the 4 live event(s) found again; separation (float) speed ~1400 rpm" in lines[i + 2]
    assert "per lobe" in text and "found 4 of the 4" in text
    # the per lobe statuses are in the lobe lines, not repeated below as "other statuses"
    assert not any(ln.startswith("monitor_node: c5_exhaust") for ln in lines)


@pytest.mark.ros
@pytest.mark.slow      # ~60-90 s on the shared 2-core machine: four node processes, the analysis of 3 lobes, the .rrd
@pytest.mark.parametrize("composed", [False, True], ids=["processes", "composed"])
def test_camshaft_demo_end_to_end_every_lobe_live_equals_offline(tmp_path, ros_env, composed):
    """`demo --camshaft` of a 3-lobe camshaft (c5_exhaust with a weakened spring: it floats at 2100 rpm, the
    others do not) at 1°, 3 s at rated speed: crank → sim_node (camshaft_config) → monitor_node
    (camshaft_mode) → recorder, then analyze of the bag per lobe and the Rerun camshaft view. Exit 0; every
    lobe's live events found again offline, per lobe; float in c5_exhaust only, named with its cylinder;
    the bag complete (every sample sim_node published); the .rrd verifies. Composed (twin_node --record:
    the monitor and the recorder fed in the process), the same holds."""
    from test_ros_camshaft import WEAK, _camshaft_file

    from valvetrain_twin.analysis.recording import analyze_bag

    cam = _camshaft_file(tmp_path)
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", "demo", "--camshaft", str(cam), "--profile",
                        "constant", "--duration", "3", "--out", str(out), "--domain-id", ros_env["ROS_DOMAIN_ID"]]
                       + (["--composed"] if composed else []),
                       env=ros_env, capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "== valvetrain twin demo: the whole camshaft ==" in p.stdout and "Traceback" not in p.stdout + p.stderr
    s = json.loads((out / "summary.json").read_text())
    names = ["c1_exhaust", "c1_intake", WEAK]
    assert s["camshaft"]["lobes"] == names and s["derived"]["mode"] == "camshaft"
    procs = {"twin_node"} if composed else {"sim_node", "monitor_node", "recorder"}
    assert all(v == 0 for v in s["exit_codes"].values()) and set(s["exit_codes"]) >= procs | {"crank_publisher"}
    names_diag = " ".join(s["diagnostics_final"])
    assert "sim_node" in names_diag and f"monitor_node: {WEAK}" in names_diag, names_diag
    live = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    verdicts = [e for e in live if e["kind"] != "restart"]
    # the weak lobe floats, live, named with its cylinder; the others do not
    floats = [e for e in verdicts if e["kind"] == "float"]
    assert floats and {(e["lobe"], e["cylinder"]) for e in floats} == {(WEAK, 5)}
    # offline = live, per lobe: every live event of every lobe found again in that lobe's analysis
    x = s["extras"]
    for name in names:
        mine = [e for e in verdicts if e.get("lobe") == name]
        lb = x["lobes"][name]
        assert lb["live"] == len(mine) and lb["matched"] == len(mine), (name, lb)
    assert x["lobes"][WEAK]["offline_events"].get("float", 0) >= len(floats) > 0
    assert not x["lobes"]["c1_exhaust"]["offline_events"].get("float") and not x["lobes"]["c1_intake"]["offline_events"].get("float")
    assert x["live_events_found_offline"] == f"{len(verdicts)}/{len(verdicts)}"
    # the bag: complete against the publishers' counts, every sample sim_node published, every lobe
    a = analyze_bag(out / "bag").summary
    assert a["mode"] == "camshaft" and a["lobes"] == names
    assert x["recording_complete"] is True, x["recording_lines"]
    assert a["samples"] == s["published"]["samples"] == s["samples"] > 3 * 2100 * 3 * 0.8    # 3 s at 2100 rpm, 1°
    assert s["catch_up"] == {} or s["catch_up"]["caught_up"] is True
    # the Rerun camshaft recording verifies
    assert x["rrd_verify"] == "ok" and (out / "demo.rrd").stat().st_size > 0
    report = p.stdout[p.stdout.index("== valvetrain twin demo"):]
    assert f"{WEAK} (cylinder 5, exhaust)" in report and "c1_intake (cylinder 1, intake)" in report
    assert "{" not in report and "e+09" not in report
