"""The piecewise cam-lift profile: :class:`Segment` (one law over one angle) and :class:`ValveEvent`.

The types of a valve event, built by :func:`valvetrain_twin.cam.event.load_event` from a config (laws,
ramps; the profile and the ramp ``carry`` are described in :mod:`valvetrain_twin.cam.event`) and by
:func:`valvetrain_twin.cam.table.table_event` from a measured lift table. Both import them from here,
so neither imports the other's types (``cam.event`` re-exports them: the documented API is unchanged).
Angles are cam angles [rad], lifts [m], derivatives with respect to cam angle (docs/interfaces.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import LawError
from ..units import CRANK_PER_CAM, DEG, MM
from . import schema
from .laws import TWO_PI, Kinematics, Law



def carry_term(x, v: float, width: float) -> Kinematics:
    """Ramp-velocity carry term C(x) of a flank, x [rad] from the ramp/flank joint.

    C'(x) = v (1 - S(x/width)) with the 3-4-5 step S(u) = 10u³ - 15u⁴ + 6u⁵ (S and its first two
    derivatives: S(0) = 0, S(1) = 1, S' = S'' = 0 at both ends), so C' falls smoothly from ``v``
    [m/rad] to 0 over ``width`` [rad] with zero second and third derivative at both ends; beyond
    ``width`` C stays at L_c = v·width/2 [m]. C = v·width·(u - P(u)) with P(u) = 5u⁴/2 - 3u⁵ + u⁶
    (the integral of S); C'' = -v·S'(u)/width with S' = 30u²(1-u)²; C''' = -v·S''(u)/width² with
    S'' = 60u(1-u)(1-2u).
    """
    x = np.asarray(x, dtype=float)
    u = np.clip(x / width, 0.0, 1.0)
    inside = (x >= 0.0) & (x <= width)
    S = u ** 3 * (10.0 + u * (-15.0 + 6.0 * u))
    P = u ** 4 * (2.5 + u * (-3.0 + u))
    S1 = 30.0 * u ** 2 * (1.0 - u) ** 2
    S2 = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    lift = v * width * (u - P)
    return Kinematics(lift, np.where(inside, v * (1.0 - S), 0.0), np.where(inside, -v * S1 / width, 0.0),
                      np.where(inside, -v * S2 / width ** 2, 0.0))


@dataclass(frozen=True)
class Segment:
    """One piece of the cam-lift profile: a law moving the follower from ``lift0`` by ``dh``.

    ``start`` [rad] is measured from the start of the event; ``width`` [rad]; ``dh`` [m] is
    positive for a rise, negative for a fall, 0 for a dwell (``law`` None).

    ``carry`` [m/rad, >= 0]: ramp velocity carried through the joint with a ramp (``end: carry``):
    a rise then starts at velocity +carry, a fall ends at -carry; the law moves ``|dh| - L_c`` and
    the :func:`carry_term` (over ``carry_fraction``·width) the rest, L_c = carry·carry_fraction·width/2.
    ``reverse``: the law runs backwards (a closing ramp is the time reversal of an opening ramp:
    lift ``lift0 + dh + s(width - x)``); otherwise a fall is the mirrored law ``lift0 - s(x)``.
    """

    name: str
    start: float
    width: float
    lift0: float
    dh: float
    law: Law | None = None
    carry: float = 0.0
    carry_fraction: float = schema.OPENING_RAMP.si_default("carry_fraction")
    reverse: bool = False

    @property
    def carry_width(self) -> float:
        """Cam angle [rad] over which the carried ramp velocity decays to 0."""
        return self.carry_fraction * self.width

    @property
    def carry_lift(self) -> float:
        """Lift [m] contributed by the carry term, L_c = carry·carry_width/2."""
        return 0.5 * self.carry * self.carry_width

    @property
    def law_lift(self) -> float:
        """Lift [m] moved by the law itself (|dh| - L_c)."""
        return abs(self.dh) - self.carry_lift

    def evaluate(self, phi: np.ndarray) -> Kinematics:
        x = phi - self.start
        if self.law is None or self.dh == 0.0:
            z = np.zeros_like(x)
            return Kinematics(z + self.lift0, z, z, z.copy())
        end = self.lift0 + self.dh
        if self.reverse:  # time reversal of a rise of |dh| (closing ramp)
            if self.dh > 0:
                raise LawError(f"segment {self.name!r}: reverse is only defined for a fall")
            k = self.law.evaluate(self.width - x, -self.dh, self.width)
            return Kinematics(end + k.lift, -k.velocity, k.acceleration, -k.jerk)
        H = self.law_lift
        if self.dh > 0:
            k = self.law.evaluate(x, H, self.width)
            if self.carry == 0.0:
                return Kinematics(self.lift0 + k.lift, k.velocity, k.acceleration, k.jerk)
            c = carry_term(x, self.carry, self.carry_width)
            return Kinematics(self.lift0 + k.lift + c.lift, k.velocity + c.velocity,
                              k.acceleration + c.acceleration, k.jerk + c.jerk)
        k = self.law.evaluate_return(x, H, self.width)
        if self.carry == 0.0:
            return Kinematics(end + k.lift, k.velocity, k.acceleration, k.jerk)
        # the carry term time-reversed about the end of the fall: C(w - x)
        c = carry_term(self.width - x, self.carry, self.carry_width)
        return Kinematics(end + k.lift + c.lift, k.velocity - c.velocity, k.acceleration + c.acceleration,
                          k.jerk - c.jerk)


@dataclass
class ValveEvent:
    """A complete valve event on the camshaft (see module docstring); evaluate with :meth:`cam`/:meth:`valve`.

    Attributes (SI): ``open_angle`` cam angle [rad, mod 2π] where the opening ramp starts,
    ``rocker_ratio`` valve lift / cam lift [-], ``lash`` valve-side lash [m], ``segments``.
    """

    name: str
    open_angle: float
    segments: list[Segment]
    rocker_ratio: float = schema.EVENT.si_default("rocker_ratio")
    lash: float = schema.EVENT.si_default("lash_mm")
    source: str = ""
    _edges: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.open_angle = float(self.open_angle) % TWO_PI
        self._edges = np.array([s.start for s in self.segments] + [self.duration])
        if self.duration >= TWO_PI:
            raise LawError(f"valve event {self.name!r}: total angle {math.degrees(self.duration):g} cam deg "
                           f"must be < 360 cam deg")

    # -- geometry ---------------------------------------------------------------------------
    @property
    def duration(self) -> float:
        """Cam angle [rad] from the start of the opening ramp to the end of the closing ramp."""
        last = self.segments[-1]
        return last.start + last.width

    @property
    def close_angle(self) -> float:
        """Cam angle [rad, mod 2π] where the closing ramp ends (follower back on the base circle)."""
        return (self.open_angle + self.duration) % TWO_PI

    @property
    def peak_lift(self) -> float:
        """Cam (follower) lift at full lift [m]."""
        return max(s.lift0 + max(s.dh, 0.0) for s in self.segments)

    @property
    def peak_valve_lift(self) -> float:
        """Kinematic valve lift at full lift: rocker_ratio·peak_lift − lash [m]."""
        return max(self.rocker_ratio * self.peak_lift - self.lash, 0.0)

    @property
    def lash_lift(self) -> float:
        """Cam lift [m] at which the lash is taken up and the valve leaves its seat (lash / rocker)."""
        return self.lash / self.rocker_ratio

    #: samples of the event's angle in :meth:`valve_open_close` (its resolution: duration / 200 000)
    OPEN_CLOSE_SAMPLES = 200_001
    #: every ``OPEN_CLOSE_STRIDE``-th of them is evaluated first; (OPEN_CLOSE_SAMPLES - 1) % it == 0
    OPEN_CLOSE_STRIDE = 100

    def valve_open_close(self) -> tuple[float, float]:
        """Cam angles [rad, mod 2π] where the kinematic valve lift leaves and returns to zero.

        The crossings of the cam lift with the lash lift (``lash / rocker_ratio``) among
        :data:`OPEN_CLOSE_SAMPLES` equally spaced angles over the event, linearly interpolated between
        the two samples around each. Only the samples that can decide it are evaluated: every
        :data:`OPEN_CLOSE_STRIDE`-th first (Δ apart), then all of those in the intervals between two of
        them whose ends are not both farther than ``m = 2 (|v| Δ + max|a| Δ²/2)`` from the lash lift on
        the same side (|v| the larger of the cam velocity's at the two ends, max|a| the largest cam
        acceleration at any coarse sample; by Taylor's bound |L(φ) − L(φ_end)| ≤ |v| Δ + A Δ²/2 no
        sample of the other intervals is on the other side; the factor 2 covers an acceleration peak
        between the coarse samples). The result is
        that of evaluating every sample (same angles, same arithmetic; tested bit for bit against it on
        the shipped events, the study factors' ranges and a measured table) at about 1/60 of the cost:
        it is the exhaust-gas timing (``dynamics.params.evo_delay``) every loaded valvetrain needs.
        """
        n, s = self.OPEN_CLOSE_SAMPLES, self.OPEN_CLOSE_STRIDE
        dur = self.duration
        dphi = dur / (n - 1)

        def at(i):  # the angles of samples i: np.linspace(0, dur, n)[i], as numpy computes them
            p = i.astype(float) * dphi
            p[i == n - 1] = dur
            return p

        thr = self.lash_lift
        ci = np.arange(0, n, s)
        kc = self._cam_phi(at(ci))
        step = s * dphi
        av = np.abs(kc.velocity)
        amax = float(np.max(np.abs(kc.acceleration)))
        margin = 2.0 * (np.maximum(av[:-1], av[1:]) * step + 0.5 * amax * step * step)   # per interval
        lo = np.minimum(kc.lift[:-1], kc.lift[1:])
        hi = np.maximum(kc.lift[:-1], kc.lift[1:])
        j = np.nonzero(~((lo > thr + margin) | (hi < thr - margin)))[0]   # intervals that need every sample
        fine = (j[:, None] * s + np.arange(1, s)[None, :]).ravel()
        idx = np.concatenate([ci, fine])
        order = np.argsort(idx, kind="stable")
        idx = idx[order]
        lift = np.concatenate([kc.lift, self._cam_phi(at(fine)).lift if fine.size else np.zeros(0)])[order]
        # an interval skipped with both ends above the lash lift has every sample above, its ends included:
        # the first and last samples above are among the evaluated ones
        up = np.nonzero(lift > thr)[0]
        if up.size == 0:
            return (math.nan, math.nan)

        def cross(k0, k1):  # linear interpolation of the crossing between evaluated samples k0, k1 (positions)
            if idx[k1] - idx[k0] != 1:  # cannot happen (see above); say so if it does
                raise LawError(f"valve event {self.name!r}: the lash crossing fell between unevaluated samples "
                               f"(internal error in valve_open_close; please report it)")
            p0, p1 = at(idx[[k0, k1]])
            l0, l1 = lift[k0] - thr, lift[k1] - thr
            return p0 + (p1 - p0) * (l0 / (l0 - l1) if l0 != l1 else 0.0)

        first, last = up[0], up[-1]
        a = cross(first - 1, first) if idx[first] > 0 else 0.0
        b = cross(last, last + 1) if idx[last] + 1 < n else dur
        return ((self.open_angle + a) % TWO_PI, (self.open_angle + b) % TWO_PI)

    # -- evaluation -------------------------------------------------------------------------
    def _cam_phi(self, phi: np.ndarray) -> Kinematics:
        lift = np.zeros_like(phi)
        vel = np.zeros_like(phi)
        acc = np.zeros_like(phi)
        jerk = np.zeros_like(phi)
        idx = np.searchsorted(self._edges, phi, side="right") - 1
        for i, seg in enumerate(self.segments):
            m = idx == i
            if not m.any():
                continue
            k = seg.evaluate(phi[m])
            lift[m], vel[m], acc[m], jerk[m] = k
        return Kinematics(lift, vel, acc, jerk)

    def cam(self, theta) -> Kinematics:
        """Cam (follower) kinematics at cam angles ``theta`` [rad], any real (periodic in 2π).

        lift [m] (0 on the base circle), d/dθ [m/rad], d²/dθ² [m/rad²], d³/dθ³ [m/rad³].
        """
        t = np.asarray(theta, dtype=float)
        if t.size and not np.all(np.isfinite(t)):
            raise LawError(f"valve event {self.name!r}: cam angle contains NaN or inf")
        phi = np.atleast_1d(np.mod(t - self.open_angle, TWO_PI))
        k = self._cam_phi(phi)
        return Kinematics(*(a.reshape(t.shape) for a in k))

    def valve(self, theta) -> Kinematics:
        """Kinematic (rigid-train) valve lift ``rocker_ratio·cam − lash`` where > 0, else 0; derivatives alike."""
        k = self.cam(theta)
        lift = self.rocker_ratio * k.lift - self.lash
        open_ = lift > 0.0
        r = self.rocker_ratio
        return Kinematics(np.where(open_, lift, 0.0), np.where(open_, r * k.velocity, 0.0),
                          np.where(open_, r * k.acceleration, 0.0), np.where(open_, r * k.jerk, 0.0))

    def table(self, n: int = 7200, which: str = "cam") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(theta, lift, d1, d2) over one revolution, theta = 2π k / n, k = 0..n-1 (``which`` 'cam' or 'valve')."""
        n = int(n)
        if n < 8:
            raise LawError(f"table: n = {n} samples is too few (need >= 8)")
        theta = np.arange(n) * (TWO_PI / n)
        if which == "cam":
            k = self.cam(theta)
        elif which == "valve":
            k = self.valve(theta)
        else:
            raise LawError(f"table: which = {which!r} must be 'cam' or 'valve'")
        return theta, k.lift, k.velocity, k.acceleration

    def describe(self) -> dict:
        """Summary numbers (edge units) for the CLI and reports."""
        vo, vc = self.valve_open_close()
        return {
            "name": self.name,
            "open_crank_deg": math.degrees(self.open_angle) * CRANK_PER_CAM,
            "close_crank_deg": (math.degrees(self.close_angle) * CRANK_PER_CAM),
            "duration_cam_deg": math.degrees(self.duration),
            "duration_crank_deg": math.degrees(self.duration) * CRANK_PER_CAM,
            "valve_open_crank_deg": math.degrees(vo) * CRANK_PER_CAM,
            "valve_close_crank_deg": math.degrees(vc) * CRANK_PER_CAM,
            "valve_open_duration_crank_deg": (math.degrees((vc - vo) % TWO_PI) * CRANK_PER_CAM),
            "peak_cam_lift_mm": self.peak_lift / MM,
            "peak_valve_lift_mm": self.peak_valve_lift / MM,
            "rocker_ratio": self.rocker_ratio,
            "lash_mm": self.lash / MM,
            "segments": [{"name": s.name, "law": s.law.name if s.law else None,
                          "start_cam_deg": math.degrees(s.start), "angle_cam_deg": math.degrees(s.width),
                          "lift_mm": s.dh / MM, "carry_mm_per_cam_deg": s.carry * DEG / MM}
                         for s in self.segments],
        }
