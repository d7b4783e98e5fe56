"""The recorder and the Rerun output of ``valvetrain-twin demo`` (plugged into :mod:`valvetrain_twin.demo`).

It lives beside the demo it plugs into (not in ``record/``, which holds storage only).

:func:`install` adds

* an extra process: the ``recorder`` node writing every topic to ``<run folder>/bag`` (MCAP, zstd),
  optionally showing the run live in Rerun (``rerun="spawn"`` starts a viewer, ``"serve"`` serves
  gRPC for a viewer elsewhere); with ``demo --composed`` no process: the recorder runs inside
  ``twin_node`` (``twin_node --record``: fed the crank batches and blocks in the process);
* a post-run hook: ``analyze`` of that bag (the live monitor's code run again offline) writing the
  report and ``demo.rrd`` (checked with ``rerun rrd verify``) to ``<run folder>/analysis``,
  comparing the events found offline with those the live monitor published during the run (as the
  demo heard them, not as they reached the bag), and the bag with what the publishers said they
  published (:func:`~valvetrain_twin.analysis.bag_analysis.completeness`: crank gaps, cam-angle
  holes of the sample blocks, missing events; ``recording_lines`` in the summary).
"""

from __future__ import annotations

import sys
from pathlib import Path

from . import demo
from .config import load_config
from .contract import CRANK_TOPICS
from .demo import ProcessSpec

_installed: dict = {}


def install(record: bool = True, rerun: str = "off", analyze: bool = True, compression: str = "zstd") -> None:
    """Register the hooks (idempotent: a second call replaces the settings)."""
    _installed.update(record=record, rerun=rerun, analyze=analyze, compression=compression)
    if _installed.get("done"):
        return
    _installed["done"] = True
    demo.EXTRA_PROCESSES.append(_recorder_process)
    demo.POST_RUN_HOOKS.append(_post_run)


def _recorder_process(ctx):
    if not _installed.get("record"):
        return []
    bag = Path(ctx.out_dir) / "bag"
    params = {"output": str(bag), "compression": _installed["compression"]}
    if _installed.get("rerun", "off") != "off":
        params["rerun"] = _installed["rerun"]
    if getattr(ctx, "composed", False):     # the recorder inside twin_node: no process, no DDS hop
        ctx.twin_args.append("--record")
        ctx.twin_params.update(params)
        return []
    argv = [sys.executable, "-m", "valvetrain_twin.ros.recorder_node", "--ros-args"]
    for k, v in params.items():
        argv += ["-p", f"{k}:={v}"]
    return [ProcessSpec("recorder", argv, required=True,
                        waits_for=(getattr(ctx, "samples_topic", "valvetrain/samples"), *CRANK_TOPICS))]


def _post_run(ctx, summary: dict) -> dict | None:
    if not _installed.get("record"):
        return None
    bag = Path(ctx.out_dir) / "bag"
    out = {"bag": str(bag)}
    if not bag.exists():
        out["bag_error"] = "the recorder wrote no bag"
        return out
    if not _installed.get("analyze"):
        return out
    from .analysis.bag_analysis import compare_events
    from .analysis.camshaft_analysis import compare_lobe_events
    from .analysis.recording import analyze_bag
    from .analysis.report import write_report
    from .record.rerun_log import rrd_verify

    # the bag against what the publishers said they published, as this process heard it live (their
    # last diagnostics before the recorder stopped may be older), and the live events this process
    # heard against those analyze finds offline: nothing lost without a word. A camshaft bag
    # (camshaft/samples) is analysed per lobe, its stream checked once on the drive's angle.
    a = analyze_bag(bag, published=summary.get("published") or {})
    comp = a.summary["completeness"]
    files = write_report(a, Path(ctx.out_dir) / "analysis", config=load_config(None)[0])
    rrd = files.get("analysis.rrd")
    if rrd is not None:
        demo_rrd = Path(ctx.out_dir) / "demo.rrd"
        rrd.replace(demo_rrd)
        ok, text = rrd_verify(demo_rrd)
        out["rrd"] = str(demo_rrd)
        out["rrd_verify"] = "ok" if ok else text.splitlines()[-1:]
    c = a.summary.get("live_vs_offline", {})
    heard = summary.get("events") or []
    if a.summary.get("mode") == "camshaft":
        per = compare_lobe_events(heard, a)
        c = {"matched": sum(x["matched"] for x in per.values()), "live": sum(x["live"] for x in per.values())}
        out["lobes"] = _lobe_findings(a, per)
    elif a.cycles is not None:
        c = compare_events(heard, a.summary.get("events") or [], tol_rad=a.cycles.spacing * 1.000001)
    out["bag_samples"] = a.summary.get("samples")
    out["bag_recovered"] = a.summary.get("recovered")
    out["offline_events"] = a.summary.get("event_counts")
    out["live_events_found_offline"] = f"{c.get('matched', 0)}/{c.get('live', 0)}"
    out["live_events_in_bag"] = comp["events"]["recorded"]
    out["recording_complete"] = comp["complete"]
    out["recording_lines"] = comp["lines"]
    out["recording"] = {k: comp[k] for k in ("crank", "samples", "events", "recorder")}
    out["monitor_config"] = a.summary.get("monitor", {}).get("source")
    sep = a.summary.get("separation", {})
    if sep.get("separation_speed_rpm"):
        out["separation_speed_rpm"] = round(sep["separation_speed_rpm"], 1)
    out["analysis"] = str(Path(ctx.out_dir) / "analysis")
    return out


def _lobe_findings(a, per: dict) -> dict:
    """Per lobe of a camshaft analysis: its identity, the offline monitor's events by kind, the live events
    (as the demo heard them) found again offline, its separation speed and offline verdict."""
    from .analysis.camshaft_analysis import lobe_label

    out = {}
    for name, e in (a.summary.get("lobe_summaries") or {}).items():
        c = per.get(name) or {}
        sep = e.get("separation") or {}
        kinds: dict[str, int] = {}
        for ev in e.get("events") or []:
            kinds[str(ev.get("kind"))] = kinds.get(str(ev.get("kind")), 0) + 1
        out[name] = {"label": lobe_label(e), "cylinder": e.get("cylinder"), "valvetrain": e.get("valvetrain"),
                     "offline_events": kinds, "live": c.get("live", 0), "matched": c.get("matched", 0),
                     "offline_only": c.get("offline_only", 0),
                     "status": (e.get("status") or {}).get("level"),
                     "separation_speed_rpm": (round(sep["separation_speed_rpm"], 1)
                                              if sep.get("crossed") and sep.get("separation_speed_rpm") else None),
                     "max_twist_deg": e.get("max_twist_deg")}
    return out
