"""`valvetrain-twin calibrate` recovers known parameter offsets from a synthetic bench file.

The file: an MDF4 written with asammdf's writer from the 1dof model of config/paper_fig2b.yaml with
the spring rate 5 % up (50 -> 52.5 N/mm) and the train damping 50 % up (400 -> 600 N·s/m), over a
2600 -> 3000 rpm ramp, plus sensor noise (lift σ 2 µm, acceleration σ 5 g, spring force σ 2 N);
imported with `import`. The fit starts from the shipped (nominal) values.

Stated tolerances: spring rate within 0.5 % of 52.5 N/mm, damping within 5 % of 600 N·s/m, each
truth inside the reported 95 % interval; the spring mass (which only sets the surge frequency the
reduced 1dof model reports, not its motion) is reported as not identifiable and keeps its value.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from valvetrain_twin.cli import main

REPO = Path(__file__).resolve().parent.parent
CFG = REPO / "config" / "paper_fig2b.yaml"
V = "valvetrains.paper.reduced."
TRUE_RATE, TRUE_DAMP = 52.5, 600.0


@pytest.fixture(scope="module")
def bench_bag(tmp_path_factory):
    from valvetrain_twin.bench import synthetic as sy
    from valvetrain_twin.bench.importer import import_bench
    from valvetrain_twin.bench.mapping import mapping_from_dict

    d = tmp_path_factory.mktemp("cal")
    rec = sy.make_recording(str(CFG), "paper", rpm=lambda t: 2600.0 + 1000.0 * t, duration=0.4, fs=50e3, seed=11,
                            overrides=[f"{V}spring_rate_n_per_mm={TRUE_RATE}", f"{V}train_damping_n_s_per_m={TRUE_DAMP}"],
                            angle_lsb_deg=0.001)
    sy.write_mdf4(rec, d / "run.mf4")
    m = yaml.safe_load((REPO / "config" / "bench" / "mdf4_angle_channel.yaml").read_text())
    m["valve"] = "paper"
    import_bench(d / "run.mf4", mapping_from_dict(m), d / "bag")
    return d


def test_calibration_recovers_spring_rate_and_damping_and_flags_spring_mass(bench_bag, capsys):
    d = bench_bag
    out = d / "calibrated.yaml"
    rc = main(["calibrate", str(d / "bag"), "--config", str(CFG), "--json", "--out", str(out),
               "--fit", f"{V}spring_rate_n_per_mm,{V}train_damping_n_s_per_m,{V}spring_mass_kg"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    res = json.loads(cap.out)
    est = {e["path"].rsplit(".", 1)[-1]: e for e in res["estimates"]}
    k, c, ms = est["spring_rate_n_per_mm"], est["train_damping_n_s_per_m"], est["spring_mass_kg"]
    assert k["identifiable"] and abs(k["value"] / TRUE_RATE - 1) < 0.005
    assert k["ci95"][0] <= TRUE_RATE <= k["ci95"][1]
    assert c["identifiable"] and abs(c["value"] / TRUE_DAMP - 1) < 0.05
    assert c["ci95"][0] <= TRUE_DAMP <= c["ci95"][1]
    # bounds from the loader (spring_rate_n_per_mm: > 0 and <= 10000 N/mm in dynamics/params.py)
    assert k["bounds_source"] == "loader" and k["bounds"][1] == pytest.approx(1e4) and 0 < k["bounds"][0] < 1e-6
    assert not ms["identifiable"] and ms["value"] is None and "zero sensitivity" in ms["reason"]
    # residuals fall; the correlation matrix is there and symmetric
    for ch in res["channels"]:
        assert res["residual_after"][ch]["rms"] <= res["residual_before"][ch]["rms"]
    assert res["residual_after"]["spring_force_seat"]["rms"] < 0.3 * res["residual_before"]["spring_force_seat"]["rms"]
    R = res["correlation"]
    assert R[0][1] == pytest.approx(R[1][0]) and abs(R[0][1]) < 1
    # the calibrated config: the estimates written, the unidentifiable value kept, and it loads
    from valvetrain_twin.config import load_config
    from valvetrain_twin.dynamics import load_valvetrain

    cfg, _ = load_config(out)
    red = cfg["valvetrains"]["paper"]["reduced"]
    assert red["spring_rate_n_per_mm"] == pytest.approx(k["value"])
    assert red["train_damping_n_s_per_m"] == pytest.approx(c["value"])
    assert red["spring_mass_kg"] == 0.12
    load_valvetrain(cfg, "paper")
    text = out.read_text()
    assert text.startswith("# calibrated by `valvetrain-twin calibrate`") and "not identifiable" in text
    assert "# assumed: k_rv, eq (7)" in text            # the original comments kept


def test_calibrate_text_report_and_bad_requests(bench_bag, capsys, tmp_path):
    d = bench_bag
    rc = main(["calibrate", str(d / "bag"), "--config", str(CFG), "--out", str(tmp_path / "c.yaml"),
               "--fit", f"{V}spring_rate_n_per_mm", "--channels", "valve_lift,spring_force_seat"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "spring_rate_n_per_mm = 52." in cap.out and "95 % CI" in cap.out and "residual RMS" in cap.out
    for args, want in ((["--fit", f"{V}no_such_key"], "no such value"),
                       (["--fit", f"{V}spring_rate_n_per_mm", "--channels", "drive_torque"], "not measured"),
                       (["--fit", "engine.name"], "not a number")):
        rc = main(["calibrate", str(d / "bag"), "--config", str(CFG), "--out", str(tmp_path / "x.yaml"), *args])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and want in err[0], err
