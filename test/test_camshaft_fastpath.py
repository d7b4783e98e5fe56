"""The live camshaft's cheaper per-call path gives the samples of the form before it, to the bit.

The coupled kernel now takes the lobes' tables and states as stacked arrays (one array per input, lobe first)
instead of numba typed lists, keeps its inputs per speed bin, and writes the flat rows of
:class:`~valvetrain_twin.live_camshaft.CamshaftStepper` itself (``Camshaft.advance_rows``). The form before —
typed lists (``Camshaft.stacked = False``) and the per-lobe block transposed into the rows
(``direct_rows=False``) — is kept as the fallback and as the reference compared with here: the same kernel
source, the same arithmetic, so every sample must be equal (``assert_array_equal``, not a tolerance).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from valvetrain_twin import crank_profile as cp
from valvetrain_twin.live_camshaft import CamshaftConfig, CamshaftStepper
from valvetrain_twin.live_sim import LiveSim

REPO = Path(__file__).resolve().parents[1]
QSK = str(REPO / "config" / "camshaft" / "dmu_qsk19.yaml")
PUSHROD = str(REPO / "config" / "camshaft" / "qsk19_pushrod.yaml")


def _run(st: CamshaftStepper, profile, n: int) -> np.ndarray:
    """LiveSim (sim_node's) fed ``n`` 1 kHz readings of crank_publisher's signal (firing-order ripple)."""
    live = LiveSim(st)
    sig = cp.CrankSignal(profile, [3.0, 6.0], [0.15, 0.05], cp.Imperfections(), seed=0)
    out = []
    for i in range(n):
        s = sig.sample(i * 1e-3)
        r = live.feed(1.7e9 + s.time, s.angle, s.speed)
        assert not r.error, r.error
        out.extend(r.blocks)
    return np.concatenate(out)


def _pair(path: str, spacing: float, overrides=()):
    new = CamshaftStepper(CamshaftConfig(path, list(overrides), spacing, 0).camshaft)
    old = CamshaftStepper(CamshaftConfig(path, list(overrides), spacing, 0).camshaft, direct_rows=False)
    old.cam.stacked = False          # the typed lists, as before
    return new, old


@pytest.mark.parametrize("profile, n", [(cp.constant(2100.0), 700),                  # the ripple's bins
                                        (cp.ramp(1500.0, 2100.0, 0.4, 0.2), 700)])    # new bins every call
def test_stacked_direct_rows_equal_the_typed_list_path(profile, n):
    new, old = _pair(QSK, 0.5)
    a = _run(new, profile, n)
    b = _run(old, profile, n)
    assert new.cam._stacked and not old.cam._stacked
    assert a.shape == b.shape and a.shape[0] > n * 4.0 / 0.5     # >= 4.5 cam deg a reading at >= 1500 rpm
    assert np.isfinite(a).all()
    np.testing.assert_array_equal(a, b)
    # and the lobes' states and the chain's are the same after the run (the kernel updated the views)
    for s1, s2 in zip(new.cam.steppers, old.cam.steppers):
        np.testing.assert_array_equal(s1.state, s2.state)
        assert (s1._mode, s1._landed, s1.switches, s1._node) == (s2._mode, s2._landed, s2.switches, s2._node)
    np.testing.assert_array_equal(new.cam._y, old.cam._y)


def test_pushrod_lobes_stacked_equal_the_typed_list_path():
    new, old = _pair(PUSHROD, 1.0)
    a = _run(new, cp.constant(2100.0), 250)
    b = _run(old, cp.constant(2100.0), 250)
    assert new.cam._stacked
    np.testing.assert_array_equal(a, b)


def test_mixed_models_fall_back_to_typed_lists_and_restart_cleanly():
    """A lobe of another model (other state size): the typed lists (no stacking), the same samples as the
    reference; a restart (new state arrays) after a run is picked up (the states are gathered again)."""
    over = ["+camshaft.lobes.c6_intake.model=2dof"]
    new, old = _pair(QSK, 1.0, over)
    a = _run(new, cp.constant(2100.0), 150)
    b = _run(old, cp.constant(2100.0), 150)
    assert not new.cam._stacked
    np.testing.assert_array_equal(a, b)
    new2, _ = _pair(QSK, 1.0)
    first = _run(new2, cp.constant(2100.0), 150)
    assert new2.cam._stacked
    again = _run(new2, cp.constant(2100.0), 150)   # a new LiveSim: restart on the settled cycle, new states
    np.testing.assert_array_equal(first, again)
