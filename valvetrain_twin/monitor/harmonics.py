"""Cam-order spectrum of the kinematic valve acceleration: how strongly each cam harmonic excites.

The cam imposes the kinematic valve lift x(θ) (rigid train, :meth:`ValveEvent.valve`), periodic in
the cam angle θ with period 2π. Its cam-angle derivative x''(θ) [m/rad²] is a Fourier series

    x''(θ) = Σ_k A_k cos(k θ + φ_k),        time acceleration  a(t) = ω² x''  (ω constant)

and order k excites the valvetrain at k·ω/2π Hz with the force m·ω²·A_k. A resonance k·ω ≈ Ω
(paper eq. 1) or ≈ 2π f_surge matters only when A_k is not negligible against the cam's main orders.

Weight (``MonitorConfig.harmonic_min_fraction``, default 6 %). At resonance a mode of damping ratio
ζ amplifies its harmonic by Q = 1/(2ζ); the strongest order, far below the mode, reaches it with an
amplification of about 1. An order k therefore dominates the mode's response only if
Q·A_k ≳ A_max, i.e. A_k / A_max ≳ 2ζ. Steel valve springs have surge damping ratios of about 1–3 %;
the shipped springs have ``spring_damping_ratio`` 0.03, hence the default 2ζ = 6 % (the value of
config/monitor_node.yaml and config/twin.yaml). For a spring with less damping lower it to 2ζ of
that spring (2 % for ζ = 1 %).

Numpy only; the event comes from :mod:`valvetrain_twin.cam.event` (the same one sim_node runs).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ..config import brepr, check_config_path, load_config

#: orders computed (the highest ``harmonic_max`` allowed is 200)
N_ORDERS = 200
#: samples per revolution of the FFT (0.05° cam; the 200th order has 36 samples per period)
N_FFT = 7200


def cam_order_amplitudes(event, n_orders: int = N_ORDERS, n: int = N_FFT) -> np.ndarray:
    """Amplitudes A_k [m/rad²] of x''(θ) of the kinematic valve lift, orders k = 1..n_orders.

    One cam revolution sampled uniformly (θ = 2πj/n), FFT, single-sided amplitude 2|X_k|/n
    (exact for a trigonometric polynomial of degree < n/2). Same construction as
    ``dynamics.batch.harmonic_orders``.
    """
    th = np.arange(n) * (2.0 * math.pi / n)
    a = np.asarray(event.valve(th).acceleration, dtype=np.float64)
    spec = np.abs(np.fft.rfft(a)) * 2.0 / n
    return spec[1:n_orders + 1].copy()


def cam_orders_from_derived(derived: Mapping[str, Any] | None, n_orders: int = N_ORDERS,
                            roots=None) -> tuple[np.ndarray | None, str]:
    """The cam-order amplitudes of the valvetrain a sim_node describes on ``valvetrain/derived``
    (its ``config_file``, ``overrides`` and ``valve``), or (None, reason) when that cannot be loaded.
    ``roots``: the folders the config file must be in (a message from the network names it; None:
    any). The overrides are data: a list of at most ``config.MAX_OVERRIDES`` strings."""
    d = dict(derived or {})
    valve = d.get("valve")
    if not valve:
        return None, "no valve named in the derived quantities"
    try:
        from ..cam.event import load_event

        over = d.get("overrides") or []
        if not isinstance(over, list) or not all(isinstance(o, str) for o in over):
            raise ValueError("overrides is not a list of strings")
        cfg = d.get("config_file") or None
        if cfg is not None and not isinstance(cfg, str):
            raise ValueError("config_file is not a string")
        if cfg and roots is not None:
            check_config_path(cfg, roots, "derived config_file")
        data, _ = load_config(cfg, over)
        ev = load_event(data, str(valve))
        return cam_order_amplitudes(ev, n_orders), f"{d.get('config_file') or 'shipped config'}: {valve}"
    except Exception as exc:  # noqa: BLE001 - any failure: the monitor runs unweighted and says so
        return None, f"cam event of {brepr(valve)} not loadable ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
