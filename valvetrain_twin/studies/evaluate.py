"""Evaluation of one design: the factor values applied as ``--set`` overrides to the base config,
the valvetrain loaded (:func:`valvetrain_twin.dynamics.load_valvetrain`), the study's speeds run to
their settled cycle with the batch code of :mod:`valvetrain_twin.dynamics.batch` (the ``sweep``
command's per-speed summary) and the responses computed.

A design that does not load or run (a law composition that does not close, a negative stiffness
from a range, a non-finite state) is returned with ``valid`` False and the one-line reason; the
study goes on. Workers receive the study's ``job`` (a plain mapping, the base config included) and
read no files.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

#: per-speed quantities (dims design x speed) taken from :func:`valvetrain_twin.dynamics.batch.summarize`:
#: name -> (unit, description)
PER_SPEED = {
    "min_contact_force_n": ("N", "lowest cam contact force while the valve is open (sweep's minFc)"),
    "seating_velocity_m_s": ("m/s", "fastest seating impact of the settled cycle"),
    "bounces_per_cycle": ("1/cycle", "lift-offs >= 5 um after the closing seating"),
    "max_rebound_height_m": ("m", "highest valve lift after the closing"),
    "peak_spring_force_n": ("N", "peak spring force at the retainer"),
    "peak_drive_torque_n_m": ("N·m", "peak camshaft drive torque of the lobe"),
    "peak_acceleration_m_s2": ("m/s²", "peak |valve acceleration|"),
    "float_total_cam_deg": ("cam deg/cycle", "cam angle with the follower off the cam (valve float)"),
    "peak_lift_mm": ("mm", "peak dynamic valve lift"),
    "settled": ("1", "1 when the cycle settled (periodic) within 40 revolutions"),
}

#: per-design responses: name -> (unit, better: +1 higher is better, -1 lower, 0 neither; description)
RESPONSES = {
    "separation_speed_rpm": ("rpm", +1, "dynamic separation speed: lowest study speed whose settled cycle floats "
                             "(refined by bisection to separation_resolution_rpm when set); NaN: none up to the "
                             "highest study speed (see separation_found)"),
    "separation_found": ("1", 0, "1 when the valve floats at some study speed"),
    "separation_margin": ("1", +1, "separation speed / overspeed (engine.overspeed_rpm)"),
    "qs_separation_speed_rpm": ("rpm", +1, "quasi-static separation speed (rigid train, paper eq. 9)"),
    "min_contact_force_rated_n": ("N", +1, "min cam contact force while open at rated speed (engine.rated_speed_rpm)"),
    "min_contact_force_overspeed_n": ("N", +1, "min cam contact force while open at overspeed (engine.overspeed_rpm)"),
    "max_seating_velocity_m_s": ("m/s", -1, "fastest seating impact over the study speeds up to overspeed"),
    "max_bounces_per_cycle": ("1/cycle", -1, "most bounces per cycle over the study speeds up to overspeed"),
    "max_spring_force_n": ("N", -1, "peak spring force over the study speeds up to overspeed"),
    "max_drive_torque_n_m": ("N·m", -1, "peak camshaft drive torque over the study speeds up to overspeed"),
    "lift_area_mm_crank_deg": ("mm·crank deg", +1, "kinematic valve lift area over one cycle, the breathing measure"),
    "max_lift_mm": ("mm", +1, "kinematic peak valve lift"),
    "surge_orders_in_range": ("1", -1, "cam orders (relative amplitude >= 0.02, as sweep lists them) whose spring "
                              "surge resonance lies within the study speeds up to overspeed"),
    "f_n_hz": ("Hz", +1, "train eigenfrequency (paper eq. 7)"),
    "surge_hz": ("Hz", +1, "first spring surge frequency"),
    "all_settled": ("1", 0, "1 when every speed settled"),
}
RESPONSE_NAMES = frozenset(RESPONSES) | frozenset(PER_SPEED)
assert not set(RESPONSES) & set(PER_SPEED), "a response and a per-speed quantity share a name"
#: other names of the result Dataset a factor may not take
RESERVED_NAMES = frozenset({"design", "speed_rpm", "valid", "reason", "done", "is_base", "eval_s", "worker"})


def _nan_result(reason: str) -> dict:
    return {"valid": False, "reason": reason, "scalars": {k: math.nan for k in RESPONSES},
            "per_speed": None}


def evaluate(job: dict, values: dict, paths: dict) -> dict:
    """Evaluate one design: ``values`` {factor name: value}, ``paths`` {factor name: config path}.

    Returns {"valid", "reason", "scalars": {response: value}, "per_speed": {quantity: array over
    job["speeds_rpm"]}, "eval_s"}. TwinErrors (and numeric failures) make an invalid design; any other
    exception too, with its reason marked as an internal error.
    """
    from ..config import apply_overrides
    from ..errors import TwinError
    from .study import override_item

    t0 = time.perf_counter()
    try:
        overrides = [override_item(paths[k], v) for k, v in values.items() if v is not None]
        cfg = apply_overrides(job["base_config"], overrides)
        out = _run(job, cfg)
    except TwinError as exc:
        out = _nan_result(str(exc))
    except (ArithmeticError, ValueError) as exc:  # a numeric failure of one design is its result
        out = _nan_result(f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # noqa: BLE001 - any other failure is recorded too (a bug: it says so), the study goes on
        out = _nan_result(f"internal error (a bug; please report it): {type(exc).__name__}: {exc}")
    out["eval_s"] = time.perf_counter() - t0
    return out


def _run(job: dict, cfg: dict) -> dict:
    from ..dynamics import derived_quantities, load_valvetrain
    from ..dynamics.batch import dynamic_separation_speed, harmonic_orders, simulate
    from ..units import DEG, MM

    vt = load_valvetrain(cfg, job["valve"])
    speeds = [float(s) for s in job["speeds_rpm"]]
    res = simulate(vt, job["model"], speeds, cycles=1, spacing_deg=job["spacing_deg"], settle=True, processes=1)
    summ = [r.summary() for r in res]
    per = {k: np.array([float(s[k]) for s in summ]) for k in PER_SPEED}
    fl = [bool(s["float"]) for s in summ]
    sp = np.array(speeds)
    # dynamic separation speed: the sweep's rule (lowest speed that floats), optionally refined by the
    # float-speed bisection between the last speed below it and it
    idx = next((i for i, f in enumerate(fl) if f), None)
    if idx is None:
        sep = math.nan
    else:
        sep = speeds[idx]
        resol = job.get("separation_resolution_rpm")
        if resol and idx > 0 and speeds[idx] - speeds[idx - 1] > resol:
            lo, hi = speeds[idx - 1], speeds[idx]
            sep = float(dynamic_separation_speed(vt, job["model"], lo, hi, hi - lo, resol, job["spacing_deg"], 1))
    d = derived_quantities(vt)
    over = job.get("overspeed_rpm")
    rated = job.get("rated_rpm")
    upto = sp <= over + 1e-9 if over else np.ones(len(sp), dtype=bool)

    def at(name, rpm):
        if rpm is None:
            return math.nan
        j = int(np.argmin(np.abs(sp - rpm)))
        return float(per[name][j]) if abs(sp[j] - rpm) < 1e-6 else math.nan

    th = np.arange(7200) * (2.0 * math.pi / 7200)
    lift = vt.event.valve(th).lift
    area = float(lift.sum() * (2.0 * math.pi / 7200)) / MM / DEG * 2.0  # mm · crank deg (crank = 2 x cam)
    top = float(sp[upto].max()) if upto.any() else float(sp.max())
    orders = sum(1 for h in harmonic_orders(vt, d) if h["relative"] >= 0.02
                 and math.isfinite(h["resonance_rpm_surge"]) and sp.min() <= h["resonance_rpm_surge"] <= top)
    scal = {
        "separation_speed_rpm": sep,
        "separation_found": float(idx is not None),
        "separation_margin": (sep if idx is not None else math.nan) / over if over else math.nan,
        "qs_separation_speed_rpm": float(d["qs_separation_speed_rpm"]),
        "min_contact_force_rated_n": at("min_contact_force_n", rated),
        "min_contact_force_overspeed_n": at("min_contact_force_n", over),
        "max_seating_velocity_m_s": float(per["seating_velocity_m_s"][upto].max()) if upto.any() else math.nan,
        "max_bounces_per_cycle": float(per["bounces_per_cycle"][upto].max()) if upto.any() else math.nan,
        "max_spring_force_n": float(per["peak_spring_force_n"][upto].max()) if upto.any() else math.nan,
        "max_drive_torque_n_m": float(per["peak_drive_torque_n_m"][upto].max()) if upto.any() else math.nan,
        "lift_area_mm_crank_deg": area,
        "max_lift_mm": float(vt.event.peak_valve_lift / MM),
        "surge_orders_in_range": float(orders),
        "f_n_hz": float(d.get("f_n_hz", math.nan)),
        "surge_hz": float(d.get("surge_hz", math.nan)),
        "all_settled": float(all(s["settled"] for s in summ)),
    }
    return {"valid": True, "reason": "", "scalars": scal, "per_speed": per}


def worker_name() -> str:
    """Name of the Dask worker running this task, else ``local:<pid>``."""
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):
        return f"local:{os.getpid()}"


#: the result of the first call in this process ([ok]; valvetrain_twin.memory sets the thresholds)
_MALLOC_TUNED: list[bool] = []


def tune_malloc() -> bool:
    """Keep the evaluation's large temporary arrays on the heap (glibc), once per process; True when set.

    A Dask nanny starts its worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (Dask's default, to give
    memory back to the OS). With it glibc returns freed memory above 64 KiB at once and also stops
    raising its mmap threshold, so each of a design's arrays above 128 KiB (the cam at 200 001 points
    of ``evo_delay``, the 7200-point lift and spectrum) is mapped and unmapped anew: measured here
    22 000 page faults and ~25-35 ms of system CPU a 1dof design (about a fifth of its CPU) against
    7 000 faults and ~15 ms in a plain process (``benchmarks/bench_explore.py``, docs/benchmarks.md).
    mmap threshold 32 MiB (glibc's own upper limit of its dynamic threshold) and trim threshold
    64 MiB: a worker keeps at most that much freed memory. No-op where glibc's mallopt is absent.
    """
    if _MALLOC_TUNED:
        return _MALLOC_TUNED[0]
    from ..memory import set_malloc_thresholds

    ok = set_malloc_thresholds(32 * 1024 * 1024, 64 * 1024 * 1024)
    _MALLOC_TUNED.append(ok)
    return ok


def run_batch(job: dict, batch: list[tuple[int, dict]], paths: dict) -> list[tuple[int, dict]]:
    """Evaluate a batch of designs [(index, values)] in this process (a Dask task)."""
    tune_malloc()
    who = worker_name()
    out = []
    for i, values in batch:
        r = evaluate(job, values, paths)
        r["worker"] = who
        out.append((i, r))
    return out
