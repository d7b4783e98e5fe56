"""benchmarks/bench_explore.py's ``--profile`` (where one design's CPU goes, issue 14 §4): its phases
are the evaluation's own functions, nested ones inside their parent, and they account for the total."""

from __future__ import annotations

from benchmarks import bench_explore as be


def test_design_profile_phases_add_up_to_the_total():
    prof = be.design_profile("1dof", n=2, step=400.0)
    assert set(be.PHASES) | {"total", "rest of _run (responses, lift area)"} == set(prof)
    top = [k for k in be.PHASES if not k.startswith(" ")]
    assert all(prof[k] > 0.0 for k in be.PHASES), prof      # each phase is found in the profile
    assert prof["  of it evo_delay (gas timing)"] <= prof["load_valvetrain"]
    # the top-level phases and the rest are disjoint parts of evaluate(): they sum to at most its total
    parts = sum(prof[k] for k in top) + prof["rest of _run (responses, lift area)"]
    assert 0.0 <= prof["rest of _run (responses, lift area)"]
    assert 0.8 * prof["total"] <= parts <= prof["total"] * (1 + 1e-9)


def test_worker_probe_runs_the_designs_on_the_worker_process():
    """``--probe``: the designs run in the LocalCluster's worker process (its CPU grows by about a
    design's, the client's far less), the loop in this one; one row per repeat."""
    rows = be.worker_probe("1dof", n=4, repeats=1, step=600.0)
    assert len(rows) == 1
    r = rows[0]
    assert r["loop_cpu_ms"] > 1.0 and r["worker_cpu_ms"] > 1.0
    assert r["client_cpu_ms"] < r["worker_cpu_ms"]
    assert r["worker_wall_ms"] > 0.0 and r["loop_wall_ms"] > 0.0
