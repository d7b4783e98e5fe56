"""The model beside a live measured sample stream, cycle by cycle (``monitor_node``'s bench mode).

A bench publishes its measured channels as sample blocks on the twin's ``valvetrain/samples``
(``import``'s layout: measured columns filled, the others NaN). :class:`LiveBenchCompare` keeps a
:class:`~valvetrain_twin.dynamics.Stepper` of a twin config in step with the stream, exactly as
``compare`` does offline (:func:`valvetrain_twin.analysis.model_compare.run_model_on_trace`): reset
at the first sample (θ0 − Δθ/2, ω0, t0), advanced to every block's last (θ, ω, t), rows paired with
the samples by grid index. When a cam cycle is complete its lift deviation is reported: RMS and
largest |model − measured| [m] and the cycle's mean speed; the first cycle after a (re)start is not
reported (the model's start-up from its quasi-static state). A step back in cam angle or a hole
longer than ``max_gap_deg`` restarts the model. ROS-free: the node is a thin adapter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..contract import CHANNEL_INDEX
from ..errors import InputError

TWO_PI = 2.0 * math.pi
CI = CHANNEL_INDEX


@dataclass
class CycleDeviation:
    cycle: int
    speed_rpm: float
    samples: int
    lift_rms_m: float
    lift_max_m: float

    def to_dict(self) -> dict:
        return {"cycle": self.cycle, "speed_rpm": self.speed_rpm, "samples": self.samples,
                "lift_rms_mm": self.lift_rms_m * 1e3, "lift_max_mm": self.lift_max_m * 1e3}


@dataclass
class _Acc:
    cycle: int
    d: list = field(default_factory=list)
    w: list = field(default_factory=list)


class LiveBenchCompare:
    """See module docstring. ``vt``: a loaded Valvetrain; ``spacing_deg``: the stream's grid (None:
    learnt from the first block); ``min_fill``: share of a cycle's samples that must have been paired."""

    def __init__(self, vt, model: str = "1dof", spacing_deg: float | None = None, max_gap_deg: float = 30.0,
                 min_fill: float = 0.9):
        self.vt, self.model = vt, model
        self.spacing = math.radians(spacing_deg) if spacing_deg else None
        self.max_gap = math.radians(max_gap_deg)
        self.min_fill = min_fill
        self.st = None
        self._last_theta = None
        self._acc: _Acc | None = None
        self._skip_cycle: int | None = None
        self.cycles: list[CycleDeviation] = []
        self.restarts = 0
        self.blocks = 0

    def _start(self, th0, w0, t0):
        from ..dynamics import Stepper

        self.st = Stepper(self.vt, model=self.model, spacing_deg=math.degrees(self.spacing))
        self.st.reset(cam_angle=th0 - 0.5 * self.spacing, cam_speed=w0, time=t0)
        self._skip_cycle = int(math.floor(th0 / TWO_PI + 1e-9))
        self._acc = None
        self.restarts += 1

    def feed(self, block: np.ndarray, channels) -> list[CycleDeviation]:
        """One block (n × C, columns named by ``channels``: (name, unit) pairs or names); returns the
        cycles it completed."""
        names = [c[0] if isinstance(c, (tuple, list)) else str(c) for c in channels]
        need = ("time", "cam_angle", "cam_speed", "valve_lift")
        if any(n not in names for n in need):
            raise InputError(f"bench comparison needs the channels {', '.join(need)}; the block has {', '.join(names)}")
        a = np.asarray(block, dtype=np.float64)
        t, th, w, x = (a[:, names.index(n)] for n in need)
        ok = np.isfinite(th) & np.isfinite(w) & (w > 0) & np.isfinite(t)
        if not ok.any():
            return []
        t, th, w, x = t[ok], th[ok], w[ok], x[ok]
        self.blocks += 1
        if self.spacing is None:
            d = np.diff(th)
            d = d[d > 0]
            if d.size == 0:
                return []
            n_bins = max(1, int(round(TWO_PI / float(np.median(d)))))
            self.spacing = TWO_PI / n_bins
        done: list[CycleDeviation] = []
        if (self.st is None or self._last_theta is None or th[0] <= self._last_theta
                or th[0] - self._last_theta > self.max_gap):
            done += self._close()
            self._start(float(th[0]), float(w[0]), float(t[0]))
        rows = self.st.advance(cam_angle=float(th[-1]), cam_speed=float(w[-1]), time=float(t[-1]))
        self._last_theta = float(th[-1])
        if rows.size == 0:
            return done
        km = np.rint(rows[:, CI["cam_angle"]] / self.spacing).astype(np.int64)
        ks = np.rint(th / self.spacing).astype(np.int64)
        _, ib, im = np.intersect1d(ks, km, return_indices=True)
        cyc = np.floor(th[ib] / TWO_PI + 1e-9).astype(np.int64)
        dev = rows[im, CI["valve_lift"]] - x[ib]
        for c in np.unique(cyc):
            sel = cyc == c
            if self._acc is not None and self._acc.cycle != c:
                done += self._close()
            if self._acc is None:
                self._acc = _Acc(int(c))
            self._acc.d.append(dev[sel])
            self._acc.w.append(w[ib][sel])
        return done

    def _close(self) -> list[CycleDeviation]:
        acc, self._acc = self._acc, None
        if acc is None or acc.cycle == self._skip_cycle:
            return []
        d = np.concatenate(acc.d)
        d = d[np.isfinite(d)]
        if d.size < self.min_fill * TWO_PI / self.spacing:
            return []
        from ..units import cam_rad_s_to_engine_rpm

        cd = CycleDeviation(acc.cycle, float(cam_rad_s_to_engine_rpm(np.mean(np.concatenate(acc.w)))), int(d.size),
                            float(np.sqrt(np.mean(d ** 2))), float(np.max(np.abs(d))))
        self.cycles.append(cd)
        if len(self.cycles) > 1000:
            del self.cycles[:-1000]
        return [cd]

    def finish(self) -> list[CycleDeviation]:
        """Close the open cycle (end of a recording): reported if it is filled enough."""
        return self._close()

    def summary(self) -> dict:
        """Counts and the last / worst cycle (for a status)."""
        last = self.cycles[-1] if self.cycles else None
        worst = max(self.cycles, key=lambda c: c.lift_max_m) if self.cycles else None
        return {"cycles": len(self.cycles), "restarts": self.restarts, "blocks": self.blocks,
                "last": last.to_dict() if last else None, "worst": worst.to_dict() if worst else None}

