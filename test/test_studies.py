"""Design studies (valvetrain_twin.studies, ``valvetrain-twin explore``): design generation, study-file
checks, a response against the sweep / float-speed commands, invalid designs, the Zarr store with
resume, and a study run through a real ``dask scheduler`` with two ``dask worker`` processes."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from valvetrain_twin.cli import main
from valvetrain_twin.config import load_config
from valvetrain_twin.dynamics import load_valvetrain
from valvetrain_twin.dynamics.batch import sweep
from valvetrain_twin.errors import ConfigError
from valvetrain_twin.studies import design_count, evaluate, generate, open_store, parse_study, run_study

REPO = Path(__file__).resolve().parent.parent
CFG = REPO / "config" / "dmu_engine.yaml"
RATE = "valvetrains.exhaust.springs.0.rate_n_per_mm"
PRELOAD = "valvetrains.exhaust.springs.0.preload_n"
RETURN_LAW = "events.exhaust.return.law"
LASH = "events.exhaust.lash_mm"
FAST_SPEEDS = {"from_rpm": 2100, "to_rpm": 2700, "step_rpm": 100}   # includes rated 2100 and overspeed 2300


def study(design: dict, factors: dict, **kw) -> dict:
    d = {"study": "t", "config": str(CFG), "valve": "exhaust", "model": "1dof", "speeds": FAST_SPEEDS,
         "design": design, "factors": factors, "batch_size": 2}
    d.update(kw)
    return d


# ---------------------------------------------------------------------------------------------
# designs
# ---------------------------------------------------------------------------------------------
def test_full_factorial_counts_levels_and_law_names():
    st = parse_study(study({"type": "full-factorial"},
                           {"rate": {"path": RATE, "range": [25.0, 33.0], "n_levels": 3},
                            "law": {"path": RETURN_LAW, "levels": ["modified-sine", "cycloidal"]}}))
    d = generate(st)
    assert design_count(st) == len(d) == 3 * 2 + 1
    assert d[0] == {"rate": 29.0, "law": "modified-sine"}          # the base design: the config's values
    grid = {(x["rate"], x["law"]) for x in d[1:]}
    assert grid == {(r, law) for r in (25.0, 29.0, 33.0) for law in ("modified-sine", "cycloidal")}


def test_latin_hypercube_bounds_strata_and_seed():
    f = {"rate": {"path": RATE, "range": [25.0, 33.0]}, "preload": {"path": PRELOAD, "range": [500.0, 600.0]},
         "law": {"path": RETURN_LAW, "levels": ["modified-sine", "cycloidal", "poly-345", "poly-4567"]}}
    st = parse_study(study({"type": "latin-hypercube", "samples": 20, "seed": 3, "include_base": False}, f))
    d = generate(st)
    assert len(d) == 20
    for name, (lo, hi) in (("rate", (25.0, 33.0)), ("preload", (500.0, 600.0))):
        x = np.array([v[name] for v in d])
        assert x.min() >= lo and x.max() <= hi
        # Latin hypercube: exactly one sample in each of the 20 equal strata of every factor
        strata = np.floor((x - lo) / (hi - lo) * 20).astype(int)
        assert sorted(strata.tolist()) == list(range(20))
    laws = [v["law"] for v in d]
    assert all(laws.count(k) == 5 for k in f["law"]["levels"])      # 20 strata over 4 levels: 5 each
    assert generate(st) == d                                           # seeded: the same designs again
    st2 = parse_study(study({"type": "latin-hypercube", "samples": 20, "seed": 4, "include_base": False}, f))
    assert generate(st2) != d


def test_sobol_bounds_seed_and_power_of_two():
    f = {"rate": {"path": RATE, "range": [25.0, 33.0]}, "lash": {"path": LASH, "range": [0.6, 0.8]}}
    st = parse_study(study({"type": "sobol", "samples": 16, "seed": 1}, f))
    d = generate(st)
    assert len(d) == 17 and d[0] == {"rate": 29.0, "lash": 0.69}
    x = np.array([[v["rate"], v["lash"]] for v in d[1:]])
    assert (x[:, 0] >= 25).all() and (x[:, 0] <= 33).all() and (x[:, 1] >= 0.6).all() and (x[:, 1] <= 0.8).all()
    # scrambled Sobol with 16 points: each half of each factor holds 8 of them
    assert ((x[:, 0] < 29).sum(), (x[:, 1] < 0.7).sum()) == (8, 8)
    assert generate(parse_study(study({"type": "sobol", "samples": 16, "seed": 1}, f))) == d
    with pytest.raises(ConfigError, match="power of 2.*use 16 or 8"):
        parse_study(study({"type": "sobol", "samples": 10}, f))


def test_monte_carlo_tolerances_around_the_nominal():
    f = {"lash": {"path": LASH, "tolerance": {"plus_minus": 0.06}},
         "rate": {"path": RATE, "tolerance": {"percent": 5}, "distribution": "uniform"},
         "preload": {"path": PRELOAD, "tolerance": {"percent": 3}, "nominal": 600.0}}
    st = parse_study(study({"type": "monte-carlo", "samples": 4000, "seed": 5}, f))
    d = generate(st)
    assert d[0] == {"lash": 0.69, "rate": 29.0, "preload": 600.0}
    lash = np.array([v["lash"] for v in d[1:]])
    rate = np.array([v["rate"] for v in d[1:]])
    pre = np.array([v["preload"] for v in d[1:]])
    assert abs(lash.mean() - 0.69) < 0.002 and abs(lash.std() - 0.02) < 0.002       # normal: tolerance = 3 sigma
    assert rate.min() >= 29 * 0.95 and rate.max() <= 29 * 1.05                     # uniform over +-5 %
    assert abs(rate.std() - 29 * 0.05 / math.sqrt(3)) < 0.03
    assert abs(pre.mean() - 600.0) < 1.0
    assert generate(st) == d


@pytest.mark.parametrize("mutate, match", [
    (lambda s: s["factors"]["rate"].update(path="valvetrains.exhaust.springs.0.rate_n_per_m"),
     r"factors.rate.path: .*unknown key .*did you mean 'rate_n_per_mm'"),
    (lambda s: s["factors"]["rate"].update(levels=[1, 2]), r"factors.rate: give exactly one of levels, range"),
    (lambda s: s["design"].update(type="latin-hypercub"), r"design.type .*did you mean 'latin-hypercube'"),
    (lambda s: s["design"].pop("samples"), r"design.samples: required"),
    (lambda s: s["factors"]["rate"].update(range=[33.0, 25.0]), r"factors.rate.range\[1\] = 25 N/mm is out of range"),
    (lambda s: s.update(speeds={"from_rpm": 2000, "to_rpm": 90000, "step_rpm": 100}), r"speeds.*above the limit"),
    (lambda s: s["factors"].update(separation_speed_rpm={"path": LASH, "range": [0.6, 0.7]}),
     r"not a response name"),
    (lambda s: s.update(valve="exhuast"), r"valvetrains.exhuast: no such valvetrain"),
    (lambda s: s.update(speedz=1), r"study.speedz: unknown key"),
    (lambda s: s.update(batch_size="big"), r"batch_size = 'big': expected a number of designs per Dask task or auto"),
    (lambda s: s.update(batch_size=0), r"batch_size = 0 is out of range"),
])
def test_bad_study_is_one_config_error(mutate, match):
    s = study({"type": "latin-hypercube", "samples": 4}, {"rate": {"path": RATE, "range": [25.0, 33.0]}})
    mutate(s)
    with pytest.raises(ConfigError, match=match) as ei:
        parse_study(s)
    assert "\n" not in str(ei.value)


def test_bad_study_file_is_one_line_on_the_cli(tmp_path, capsys):
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(study({"type": "monte-carlo", "samples": 4},
                                      {"rate": {"path": RATE, "range": [25.0, 33.0]}})))
    assert main(["explore", str(p), "--out", str(tmp_path / "r.zarr")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "monte-carlo design draws every factor from its tolerance" in err[0]
    assert not (tmp_path / "r.zarr").exists()


# ---------------------------------------------------------------------------------------------
# responses against independent computations
# ---------------------------------------------------------------------------------------------
def test_responses_match_sweep_float_speed_and_the_cam(capsys):
    sets = [f"{RATE}=25.0", f"{PRELOAD}=520.0"]
    st = parse_study(study({"type": "full-factorial"}, {"rate": {"path": RATE, "levels": [25.0]},
                                                       "preload": {"path": PRELOAD, "levels": [520.0]}},
                           speeds={"from_rpm": 1900, "to_rpm": 2700, "step_rpm": 100}))
    job = st.job()
    paths = {f.name: f.path for f in st.factors}
    r = evaluate(job, {"rate": 25.0, "preload": 520.0}, paths)
    assert r["valid"], r["reason"]
    # the sweep command's library call on the same --set config and speeds
    cfg, _ = load_config(CFG, sets)
    vt = load_valvetrain(cfg, "exhaust")
    sw = sweep(vt, "1dof", 1900, 2700, 100, processes=1)
    assert sw["dynamic_separation_speed_rpm"] is not None
    assert r["scalars"]["separation_speed_rpm"] == sw["dynamic_separation_speed_rpm"]
    by_rpm = {x["rpm"]: x for x in sw["results"]}
    assert r["scalars"]["min_contact_force_rated_n"] == pytest.approx(by_rpm[2100.0]["min_contact_force_n"], rel=1e-12)
    assert r["scalars"]["min_contact_force_overspeed_n"] == pytest.approx(by_rpm[2300.0]["min_contact_force_n"],
                                                                          rel=1e-12)
    assert r["scalars"]["max_seating_velocity_m_s"] == pytest.approx(
        max(by_rpm[s]["seating_velocity_m_s"] for s in by_rpm if s <= 2300.0), rel=1e-12)
    assert r["scalars"]["qs_separation_speed_rpm"] == pytest.approx(sw["qs_separation_speed_rpm"])
    # refined by bisection: what `float-speed` prints for the same --set, speeds and resolution
    job["separation_resolution_rpm"] = 4.0
    r4 = evaluate(job, {"rate": 25.0, "preload": 520.0}, paths)
    argv = ["float-speed", "--config", str(CFG), "--valve", "exhaust", "--rpm-from", "1900", "--rpm-to", "2700",
            "--rpm-step", "100", "--resolution", "4", "--processes", "1", "--json"]
    for s in sets:
        argv += ["--set", s]
    capsys.readouterr()
    assert main(argv) == 0
    fs = json.loads(capsys.readouterr().out)
    assert r4["scalars"]["separation_speed_rpm"] == fs["dynamic_separation_speed_rpm"]
    assert abs(r4["scalars"]["separation_speed_rpm"] - r["scalars"]["separation_speed_rpm"]) < 100
    # lift area and max lift from the cam alone (trapezoid rule on a finer grid)
    th = np.linspace(0.0, 2 * math.pi, 40001)
    lift_mm = vt.event.valve(th).lift * 1e3
    area = float(np.sum(0.5 * (lift_mm[1:] + lift_mm[:-1]) * np.diff(np.degrees(th)))) * 2.0  # crank deg
    assert r["scalars"]["lift_area_mm_crank_deg"] == pytest.approx(area, rel=1e-4)
    assert r["scalars"]["max_lift_mm"] == pytest.approx(lift_mm.max(), rel=1e-4)


def test_responses_unchanged_by_the_sparse_gas_timing(monkeypatch):
    """A design's responses (separation speed, contact forces, every per-speed quantity) are the same
    bit for bit whether the gas timing (ValveEvent.valve_open_close, the EVO of every loaded
    valvetrain) evaluates the cam at every one of its 200 001 samples (the reference, as before) or
    only at those that decide the crossings (the code); 1dof and ohc, two laws and lashes."""
    from test_cam_event import _open_close_every_sample

    from valvetrain_twin.cam.segments import ValveEvent

    st = parse_study(study({"type": "full-factorial"},
                           {"lash": {"path": LASH, "levels": [0.6, 0.74]},
                            "law": {"path": RETURN_LAW, "levels": ["cycloidal", "poly-345"]}},
                           speeds={"from_rpm": 2100, "to_rpm": 3300, "step_rpm": 300}))
    paths = {f.name: f.path for f in st.factors}
    designs = [{"lash": 0.6, "law": "cycloidal"}, {"lash": 0.74, "law": "poly-345"}]
    for model in ("1dof", "ohc"):
        job = dict(st.job(), model=model)
        got = [evaluate(job, d, paths) for d in designs]
        with monkeypatch.context() as mp:
            mp.setattr(ValveEvent, "valve_open_close", _open_close_every_sample)
            ref = [evaluate(job, d, paths) for d in designs]
        for g, r in zip(got, ref):
            assert g["valid"] and r["valid"], (g["reason"], r["reason"])
            assert math.isfinite(g["scalars"]["separation_speed_rpm"])
            for k, v in r["scalars"].items():
                assert g["scalars"][k] == v or (math.isnan(v) and math.isnan(g["scalars"][k])), (model, k)
            for k, v in r["per_speed"].items():
                assert np.array_equal(g["per_speed"][k], v, equal_nan=True), (model, k)


# ---------------------------------------------------------------------------------------------
# invalid designs, the store, resume
# ---------------------------------------------------------------------------------------------
def test_invalid_designs_are_recorded_and_the_study_goes_on(tmp_path):
    st = parse_study(study({"type": "full-factorial"},
                           {"law": {"path": RETURN_LAW, "levels": ["cycloidal", "no-such-law"]},
                            "stem": {"path": "valvetrains.exhaust.valve.stem_stiffness_n_per_mm",
                                     "levels": [1.1e5, -5.0]}}))
    out = tmp_path / "r.zarr"
    info = run_study(st, out, serial=True)
    assert info["designs_run"] == 5
    ds = open_store(out).load()
    laws = [str(v) for v in ds["law"].values]
    stems = ds["stem"].values
    for i in range(5):
        ok = laws[i] != "no-such-law" and stems[i] > 0
        assert bool(ds["valid"].values[i]) == ok, (i, str(ds["reason"].values[i]))
        assert bool(ds["done"].values[i])
        if ok:
            assert math.isfinite(ds["min_contact_force_rated_n"].values[i]) and not str(ds["reason"].values[i])
        else:
            assert math.isnan(ds["separation_speed_rpm"].values[i])
    reasons = {i: str(ds["reason"].values[i]) for i in range(5)}
    assert any("events.exhaust.return.law = 'no-such-law': unknown cam law" in v for v in reasons.values())
    assert any("stem_stiffness_n_per_mm = -5" in v for v in reasons.values())


def _same(a, b) -> None:
    for v in ("separation_speed_rpm", "min_contact_force_rated_n", "max_seating_velocity_m_s", "min_contact_force_n",
              "valid", "done"):
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)


def test_store_created_directly_is_the_store_xarray_writes(tmp_path):
    """create_store makes the arrays with zarr's asynchronous API in one round trip; the store is the
    one xarray's to_zarr writes for the same empty Dataset and chunks, file for file (metadata as JSON,
    chunks byte for byte), with the base design, a string factor and a float factor; it reads back as
    that Dataset."""
    import xarray as xr

    from valvetrain_twin.studies import store

    st = parse_study(study({"type": "latin-hypercube", "samples": 9, "seed": 3, "include_base": True},
                           {"rate": {"path": RATE, "range": [25.0, 33.0]},
                            "law": {"path": RETURN_LAW, "levels": ["modified-sine", "cycloidal"]}}))
    designs = generate(st)
    ref = store.empty_dataset(st, designs)
    ref.attrs["batch_size"] = 4
    store._to_zarr(ref, tmp_path / "xarray.zarr", mode="w-",
                   encoding={v: {"chunks": (4,) + ref[v].shape[1:]} for v in ref.data_vars})
    store.create_store(tmp_path / "direct.zarr", store.empty_dataset(st, designs), 4)

    def tree(p):
        return {str(f.relative_to(p)): (json.loads(f.read_bytes()) if f.name == "zarr.json" else f.read_bytes())
                for f in sorted(p.rglob("*")) if f.is_file()}

    a, b = tree(tmp_path / "xarray.zarr"), tree(tmp_path / "direct.zarr")
    assert sorted(a) == sorted(b)
    assert any(k.startswith("is_base/c") for k in a) and any(k.startswith("law/c") for k in a)
    for k in a:
        assert a[k] == b[k], k
    xr.testing.assert_identical(open_store(tmp_path / "direct.zarr").load(), ref)


def test_batch_chunks_written_as_files_are_the_files_zarr_writes(tmp_path):
    """BatchWriter writes a batch's chunks as the store's files (the arrays' codec chain applied directly):
    byte for byte the chunk files zarr's own API writes for the same batches, where zarr writes one (it
    leaves out a chunk that is all fill value; ours then decodes to that fill value), with an invalid
    design, text with non-ASCII characters and the last, partial chunk; the store reads back the same."""
    import xarray as xr

    from valvetrain_twin.studies import store
    from valvetrain_twin.studies.evaluate import PER_SPEED, RESPONSES

    st = parse_study(study({"type": "latin-hypercube", "samples": 9, "seed": 3, "include_base": True},
                           {"rate": {"path": RATE, "range": [25.0, 33.0]},
                            "law": {"path": RETURN_LAW, "levels": ["modified-sine", "cycloidal"]}}))
    designs = generate(st)
    n, speeds = len(designs), st.eval_speeds()
    rng = np.random.default_rng(5)

    def result(i):
        if i == 5:      # an invalid design: no per-speed rows, its reason
            return {"scalars": {}, "per_speed": None, "valid": False, "reason": "négative stiffness Δk < 0 (N/m)",
                    "eval_s": 0.01, "worker": ""}
        sc = {k: float(rng.normal()) for k in RESPONSES}
        sc["separation_speed_rpm"] = math.nan if i % 3 else 2400.0 + i
        return {"scalars": sc, "per_speed": {k: rng.normal(size=len(speeds)) for k in PER_SPEED}, "valid": True,
                "reason": "", "eval_s": 0.02 + i, "worker": f"tcp://127.0.0.1:{4000 + i}"}

    batches = [[(i, result(i)) for i in range(a, min(a + 4, n))] for a in range(0, n, 4)]
    assert n % 4      # the last chunk is partial
    for name, files in (("files", True), ("zarr", False)):
        store.create_store(tmp_path / f"{name}.zarr", store.empty_dataset(st, designs), 4)
        w = store.BatchWriter(tmp_path / f"{name}.zarr", speeds)
        assert (w._files is not None) is True
        if not files:
            w._files = None      # zarr 3's own asynchronous writes
        for b in batches:
            w.write(b)
        assert (w._files is not None) is files
        w.close()

    def chunks(p):
        return {str(f.relative_to(p)): f.read_bytes() for f in sorted(p.rglob("*"))
                if f.is_file() and "/c/" in str(f.relative_to(p)) and not str(f.relative_to(p)).startswith(
                    tuple(store.empty_dataset(st, designs).coords))}

    ours, theirs = chunks(tmp_path / "files.zarr"), chunks(tmp_path / "zarr.zarr")
    assert not any(k.endswith(".part") for k in ours)
    assert set(theirs) <= set(ours) and len(theirs) > 3 * 30
    for k in theirs:
        assert ours[k] == theirs[k], k
    a, b = open_store(tmp_path / "files.zarr").load(), open_store(tmp_path / "zarr.zarr").load()
    xr.testing.assert_identical(a, b)
    assert a["reason"].values[5] == "négative stiffness Δk < 0 (N/m)" and not a["valid"].values[5]
    assert bool(a["done"].all()) and np.isnan(a["min_contact_force_n"].values[5]).all()
    assert a["worker"].values[8] == "tcp://127.0.0.1:4008"


def test_zarr_round_trip_interrupt_and_resume(tmp_path, capsys):
    s = study({"type": "latin-hypercube", "samples": 7, "seed": 2},
              {"rate": {"path": RATE, "range": [25.0, 33.0]},
               "law": {"path": RETURN_LAW, "levels": ["modified-sine", "cycloidal"]}})
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(s, sort_keys=False))
    from valvetrain_twin.studies import load_study

    st = load_study(p)
    full = tmp_path / "full.zarr"
    run_study(st, full, serial=True)
    ref = open_store(full).load()
    # round trip: dims, factor coordinates with units, the study in attrs
    assert dict(ref.sizes) == {"design": 8, "speed_rpm": 7}
    assert ref["rate"].attrs["units"] == "N/mm" and ref["rate"].attrs["config_path"] == RATE
    assert ref["separation_speed_rpm"].attrs["units"] == "rpm"
    assert json.loads(ref.attrs["study"]) == json.loads(json.dumps(s))
    assert [d["rate"] for d in generate(st)] == ref["rate"].values.tolist()
    assert bool(ref["done"].all()) and int(ref["is_base"].sum()) == 1

    # interrupted after 2 of 4 batches
    out = tmp_path / "r.zarr"

    def stop(k, total):
        if k == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(st, out, serial=True, on_batch=stop)
    part = open_store(out).load()
    assert part["done"].values.tolist() == [True] * 4 + [False] * 4
    assert np.isnan(part["separation_speed_rpm"].values[4:]).all()
    # a second run without --resume refuses the existing store
    assert main(["explore", str(p), "--out", str(out), "--workers", "0"]) == 2
    assert "--resume" in capsys.readouterr().err
    # resume on a local Dask cluster (1 worker process) through the CLI, with the CSV
    csv_path = tmp_path / "r.csv"
    assert main(["explore", str(p), "--out", str(out), "--resume", "--workers", "1", "--csv", str(csv_path),
                 "--plots", str(tmp_path / "plots")]) == 0
    txt = capsys.readouterr().out
    assert "4 designs run" in txt and "(2 of 4 batches were already in the store)" in txt and "base design rank" in txt
    res = open_store(out).load()
    _same(res, ref)                        # each design exactly once, as in the uninterrupted run
    assert all((tmp_path / "plots" / f).stat().st_size > 10000 for f in ("main_effects.png", "scatter_matrix.png"))
    rows = csv_path.read_text().splitlines()
    assert len(rows) == 9 and rows[0].startswith("design,is_base,done,valid,reason,rate [N/mm],law,")
    import csv as _csv

    table = list(_csv.DictReader(csv_path.read_text().splitlines()))
    assert [float(r["rate [N/mm]"]) for r in table] == ref["rate"].values.tolist()      # full precision
    assert [float(r["separation_speed_rpm [rpm]"]) for r in table] == ref["separation_speed_rpm"].values.tolist()
    # resume refuses a changed study
    s["factors"]["rate"]["range"] = [25.0, 34.0]
    p.write_text(yaml.safe_dump(s, sort_keys=False))
    assert main(["explore", str(p), "--out", str(out), "--resume", "--workers", "0"]) == 2
    assert "holds another study" in capsys.readouterr().err


def test_auto_batch_size_from_the_cost_a_design_and_the_workers(tmp_path):
    from valvetrain_twin.studies.runner import (MIN_TASKS_PER_WORKER, TASK_TARGET_S, auto_batch_size,
                                                design_cost_s)

    s = study({"type": "latin-hypercube", "samples": 200, "seed": 1}, {"rate": {"path": RATE, "range": [25.0, 33.0]}},
              speeds={"from_rpm": 1500, "to_rpm": 2700, "step_rpm": 50})
    del s["batch_size"]                                   # the default: auto
    st = parse_study(s)
    assert st.batch_size is None
    c1 = design_cost_s(st)
    assert c1 == design_cost_s(parse_study({**s, "model": "1dof"}))
    assert design_cost_s(parse_study({**s, "model": "ohc"})) > c1    # the full train costs more a speed
    by_cost = round(TASK_TARGET_S / c1)
    assert 2 <= by_cost <= 50
    # a large study on few workers: tasks of about TASK_TARGET_S; on many workers: enough tasks for each
    assert auto_batch_size(st, 10000, 2) == by_cost
    assert auto_batch_size(st, 200, 64) == math.ceil(200 / (MIN_TASKS_PER_WORKER * 64)) == 1
    assert auto_batch_size(st, 201, 2) <= math.ceil(201 / (MIN_TASKS_PER_WORKER * 2))
    # the store records the size it was chunked by (resume runs the same batches)
    small = study({"type": "latin-hypercube", "samples": 7, "seed": 2}, {"rate": {"path": RATE, "range": [25.0, 33.0]}})
    del small["batch_size"]
    st2 = parse_study(small)
    info = run_study(st2, tmp_path / "a.zarr", serial=True)
    bs = auto_batch_size(st2, 8, 1)
    assert info["batch_size"] == bs == 1 and info["batches"] == 8
    ds = open_store(tmp_path / "a.zarr")
    assert int(ds.attrs["batch_size"]) == bs and bool(ds["done"].all())
    # an explicit size is kept
    assert run_study(parse_study({**small, "batch_size": 3}), tmp_path / "b.zarr", serial=True)["batches"] == 3


def test_worker_malloc_tuning_and_the_local_cluster_environment():
    import dask
    from distributed.nanny import _get_env_variables

    from valvetrain_twin.studies.evaluate import tune_malloc
    from valvetrain_twin.studies.runner import WORKER_CONFIG

    if sys.platform.startswith("linux") and "glibc" in " ".join(__import__("platform").libc_ver()):
        assert tune_malloc() is True
    assert tune_malloc() == tune_malloc()          # once per process
    old = os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    try:
        assert "MALLOC_TRIM_THRESHOLD_" in _get_env_variables("distributed.nanny.pre-spawn-environ")  # Dask's default
        with dask.config.set(WORKER_CONFIG):
            env = _get_env_variables("distributed.nanny.pre-spawn-environ")
        assert "MALLOC_TRIM_THRESHOLD_" not in env and env.get("OMP_NUM_THREADS") == "1"
    finally:
        if old is not None:
            os.environ["MALLOC_TRIM_THRESHOLD_"] = old


def test_local_cluster_workers_run_their_periodic_checks_at_the_study_intervals():
    """The worker's event-loop tick, memory monitor and system monitor (each takes the GIL from the running
    design) run at WORKER_CONFIG's 1 s / 1 s / 5 s in the spawned worker process, not Dask's 20 / 100 / 500 ms."""
    from distributed import Client

    from valvetrain_twin.studies.runner import local_cluster

    cl = local_cluster(1)
    try:
        with Client(cl) as client:
            got = client.run(lambda dask_worker: {k: pc.callback_time for k, pc in dask_worker.periodic_callbacks.items()})
    finally:
        cl.close()
    (pcs,) = got.values()
    assert pcs["tick"] == 1000 and pcs["memory_monitor"] == 1000 and pcs["monitor"] == 5000, pcs


# ---------------------------------------------------------------------------------------------
# a real dask scheduler and two dask workers on localhost
# ---------------------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask_cli() -> list[str]:
    exe = Path(sys.executable).parent / "dask"
    return [str(exe)] if exe.exists() else [shutil.which("dask") or "dask"]


def _dask_logs(folder) -> str:
    """The tails of the scheduler's and the workers' logs (for a failure's message)."""
    return "".join(f"\n--- {f.name} (tail)\n{f.read_text(errors='replace')[-3000:]}" for f in sorted(folder.glob("*.log")))


def test_study_through_an_external_dask_scheduler_and_two_workers(tmp_path, capsys):
    from distributed import Client

    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ)
    procs = []
    logs = []
    try:
        log = open(tmp_path / "scheduler.log", "w")
        logs.append(log)
        procs.append(subprocess.Popen(_dask_cli() + ["scheduler", "--host", "127.0.0.1", "--port", str(port),
                                                     "--no-dashboard"], stdout=log, stderr=log, env=env,
                                      cwd=tmp_path, start_new_session=True))
        for k in range(2):
            log = open(tmp_path / f"worker{k}.log", "w")
            logs.append(log)
            procs.append(subprocess.Popen(_dask_cli() + ["worker", addr, "--host", "127.0.0.1", "--nthreads", "1",
                                                         "--no-nanny", "--no-dashboard", "--name", f"w{k}"],
                                          stdout=log, stderr=log, env=env, cwd=tmp_path, start_new_session=True))
        try:
            with Client(addr, timeout="60s") as cl:
                cl.wait_for_workers(2, timeout=60)
                assert len(cl.scheduler_info()["workers"]) == 2
        except Exception as exc:  # noqa: BLE001 - say what the cluster said
            raise AssertionError(f"the cluster did not come up: {exc!r}\n{_dask_logs(tmp_path)}") from exc
        s = study({"type": "latin-hypercube", "samples": 9, "seed": 8},
                  {"rate": {"path": RATE, "range": [25.0, 33.0]}, "lash": {"path": LASH, "range": [0.6, 0.75]}},
                  batch_size=1)
        p = tmp_path / "s.yaml"
        p.write_text(yaml.safe_dump(s))
        out = tmp_path / "r.zarr"
        assert main(["explore", str(p), "--out", str(out), "--scheduler", addr]) == 0, \
            capsys.readouterr().err + _dask_logs(tmp_path)
        txt = capsys.readouterr().out
        assert f"scheduler {addr}" in txt and "10 designs run" in txt
        res = open_store(out).load()
        assert bool(res["done"].all()) and bool(res["valid"].all())
        from valvetrain_twin.studies import load_study

        ref_out = tmp_path / "ref.zarr"
        run_study(load_study(p), ref_out, serial=True)
        _same(res, open_store(ref_out).load())
        # the tasks ran on the two workers (the store records who computed each design)
        assert set(map(str, res["worker"].values)) == {"w0", "w1"}

        # a worker killed mid-study: its tasks run on the other one, every design is in the store once
        s2 = study({"type": "latin-hypercube", "samples": 23, "seed": 9},
                   {"rate": {"path": RATE, "range": [25.0, 33.0]}, "preload": {"path": PRELOAD, "range": [500, 600]}},
                   batch_size=1, speeds={"from_rpm": 1800, "to_rpm": 2800, "step_rpm": 50})
        p2 = tmp_path / "s2.yaml"
        p2.write_text(yaml.safe_dump(s2))
        st2 = load_study(p2)
        lost: list[int] = []
        with Client(addr, timeout="30s") as cl:
            w1 = next(a for a, w in cl.scheduler_info()["workers"].items() if w["name"] == "w1")

            def kill_w1(k, total):
                # from the first finished batch on, at the first moment w1 holds tasks (under load the
                # scheduler may be between two of its tasks when a batch comes in: try again, for up to 5 s)
                if k < 1 or procs[2].poll() is not None:
                    return
                end = time.monotonic() + 5.0
                keys = cl.processing().get(w1, [])
                while not keys and time.monotonic() < end and k < total - 4:
                    time.sleep(0.02)
                    keys = cl.processing().get(w1, [])
                if keys:
                    lost.extend(int(str(key).split("-")[2]) for key in keys)
                    os.killpg(procs[2].pid, signal.SIGKILL)
                    procs[2].wait(timeout=10)

            out2 = tmp_path / "killed.zarr"
            run_study(st2, out2, client=cl, on_batch=kill_w1)
        assert procs[2].poll() is not None and lost, f"w1 was not killed while it held tasks\n{_dask_logs(tmp_path)}"
        got = open_store(out2).load()
        ref2 = tmp_path / "ref2.zarr"
        run_study(st2, ref2, serial=True)
        _same(got, open_store(ref2).load())
        assert any(str(got["worker"].values[i]) == "w0" for i in lost)
    finally:
        for pr in procs[::-1]:
            if pr.poll() is None:
                os.killpg(pr.pid, signal.SIGTERM)
        for pr in procs[::-1]:
            try:
                pr.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(pr.pid, signal.SIGKILL)
                pr.wait(timeout=5)
        for log in logs:
            log.close()


def test_docs_list_every_response_and_the_examples_parse():
    from valvetrain_twin.studies import PER_SPEED, RESPONSES, load_study

    doc = (REPO / "docs" / "studies.md").read_text()
    missing = [k for k in list(RESPONSES) + list(PER_SPEED) if f"`{k}`" not in doc]
    assert not missing, f"docs/studies.md does not describe {missing}"
    examples = sorted((REPO / "config" / "studies").glob("*.yaml"))
    assert len(examples) >= 2
    types = set()
    for p in examples:
        st = load_study(p)
        assert p.name in doc and st.model == "1dof"
        types.add(st.design_type)
        assert design_count(st) == len(generate(st)) <= 300
    assert {"latin-hypercube", "monte-carlo", "optimize"} <= types


# ---------------------------------------------------------------------------------------------
# optimize (NSGA-II)
# ---------------------------------------------------------------------------------------------
def test_optimize_beats_the_base_design_and_writes_configs_that_load(tmp_path, capsys):
    import xarray as xr

    s = yaml.safe_load((REPO / "config" / "studies" / "exhaust_optimize.yaml").read_text())
    s["config"] = str(CFG)
    s["speeds"] = {"from_rpm": 2100, "to_rpm": 3000, "step_rpm": 50}
    s.pop("separation_resolution_rpm")
    s["optimize"].update(population=12, generations=4, seed=3)
    p = tmp_path / "opt.yaml"
    p.write_text(yaml.safe_dump(s, sort_keys=False))
    out = tmp_path / "opt"
    assert main(["optimize", str(p), "--out", str(out)]) == 0, capsys.readouterr().err
    txt = capsys.readouterr().out
    assert "48 trials" in txt
    ds = xr.open_zarr(out / "trials.zarr", consolidated=False).load()
    assert ds.sizes["design"] == 48 and int(ds["pareto"].sum()) >= 1
    base_sep, base_v = ds.attrs["base_separation_speed_rpm"], ds.attrs["base_max_seating_velocity_m_s"]
    par = ds.isel(design=np.flatnonzero(ds["pareto"].values))
    beats = (par["separation_speed_rpm"] > base_sep) & (par["max_seating_velocity_m_s"] < base_v)
    assert bool(beats.any()), "no Pareto design beats the base design on both objectives"
    # the Pareto set: feasible (lift area >= base, spring force <= 1150 N) and mutually non-dominated
    st_base = parse_study(dict(s, design={"type": "full-factorial"}, factors={
        "rate": {"path": RATE, "levels": [29.0]}}))
    base = evaluate(st_base.job(), {}, {})["scalars"]
    assert (par["lift_area_mm_crank_deg"] >= base["lift_area_mm_crank_deg"] - 1e-9).all()
    assert (par["max_spring_force_n"] <= 1150).all()
    assert base["separation_speed_rpm"] == base_sep
    # each Pareto design is a config simulate takes, and it reproduces its trial
    cfgs = sorted(out.glob("pareto_*.yaml"))
    assert len(cfgs) == int(ds["pareto"].sum())
    cfg, _ = load_config(cfgs[0])
    job = dict(st_base.job(), base_config=cfg)
    again = evaluate(job, {}, {})["scalars"]
    assert again["separation_speed_rpm"] in par["separation_speed_rpm"].values
    assert main(["simulate", "--config", str(cfgs[0]), "--rpm", "2100", "--json"]) == 0
    assert (out / "pareto.png").stat().st_size > 1000
