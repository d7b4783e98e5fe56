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


# ------------------------------------------------------------------ a new speed bin's cost (issue 16 §3)
def test_chain_modal_steps_equal_the_block_exponential():
    """The chain's steps from its eigendecomposition against the block exponential (Van Loan), the reference,
    from 300 to 5000 rpm at 0.25°: within 1e-13 of each matrix's largest entry (they are used when within
    chain.MODAL_RTOL at the first step)."""
    from valvetrain_twin.camshaft import chain as chain_mod
    from valvetrain_twin.units import RPM

    cam = CamshaftConfig(QSK, [], 0.25, 0).camshaft
    ch = cam.chain
    ch.step_matrices(cam.spacing / (2100 * RPM / 2))
    assert ch._modal, "the shipped chain is diagonalisable: its steps come from the modes"
    for rpm in (300.0, 900.0, 2100.0, 5000.0):
        h = cam.spacing / (rpm * RPM / 2)
        for a, b in zip(ch._modal_steps(h), ch._expm_steps(h)):
            assert np.abs(a - b).max() <= 1e-13 * np.abs(b).max()
    # where they would not agree, the block exponential stays
    ch2 = CamshaftConfig(QSK, [], 0.25, 0).camshaft.chain
    old = chain_mod.MODAL_RTOL
    try:
        chain_mod.MODAL_RTOL = -1.0
        h = cam.spacing / (2100 * RPM / 2)
        got = ch2.step_matrices(h)
    finally:
        chain_mod.MODAL_RTOL = old
    assert ch2._modal is False
    for a, b in zip(got, ch2._expm_steps(h)):
        np.testing.assert_array_equal(a, b)


def test_ramp_samples_with_modal_steps_agree_with_the_block_exponential():
    """Over a speed ramp (every call a new bin) the samples with the modal chain steps agree with those of
    the block exponential within 1e-9 of each channel's range over the run (measured: ≤ 5e-10, the twist
    rate of the pushrod camshaft; the lift ≤ 3e-13), and the contact flags are the same."""
    prof = cp.ramp(1500.0, 2100.0, 0.4, 0.1)
    a_st = CamshaftStepper(CamshaftConfig(QSK, [], 0.5, 0).camshaft)
    b_st = CamshaftStepper(CamshaftConfig(QSK, [], 0.5, 0).camshaft)
    b_st.cam.chain._modal = False           # the block exponential for every step
    a, b = _run(a_st, prof, 500), _run(b_st, prof, 500)
    assert a_st.cam.chain._modal
    assert a.shape == b.shape
    rng = np.ptp(b, axis=0)
    rng[rng == 0] = 1.0
    assert (np.abs(a - b) / rng).max() <= 1e-9
    from valvetrain_twin.contract import CHANNEL_INDEX as C
    from valvetrain_twin.live_camshaft import N_CAM_CHANNELS

    for name in ("contact_lost", "seated"):
        cols = [j * N_CAM_CHANNELS + C[name] for j in range(a_st.n_lobes)]
        np.testing.assert_array_equal(a[:, cols], b[:, cols])


def test_a_new_speed_bin_builds_each_distinct_lobe_table_once():
    """12 lobes of two valvetrains (intake, exhaust) and one model: a new speed bin builds 2 table sets,
    not 12; a lobe with its own overrides is its own valvetrain and builds its own."""
    from valvetrain_twin.units import RPM

    def builds_per_bin(overrides=()):
        st = CamshaftStepper(CamshaftConfig(QSK, list(overrides), 1.0, 0).camshaft)
        st.reset_settled(0.0, 2000 * RPM / 2, 0.0)
        before = sum(s.builds for s in st.cam.steppers)
        th = st._theta_prev
        for k in range(1, 6):                       # 5 calls, each at a new speed (5 bins)
            st.advance(th + 0.1 * k, (2000 + 20 * k) * RPM / 2, 0.01 * k)
        return (sum(s.builds for s in st.cam.steppers) - before) / 5

    assert builds_per_bin() == 2
    assert builds_per_bin(["+camshaft.lobes.c3_exhaust.overrides={valve: {mass_kg: 0.25}}"]) == 3


# ------------------------------------------------------------------ monitor_node's camshaft head
def test_estimator_phase_moves_the_spectra_not_the_events(monkeypatch):
    """CycleTracker.set_estimate_phase (monitor_node staggers its lobes' Ω-estimator windows with it, so two
    lobes' spectra do not fall into one block): the spectra come ``phase`` revolutions later, every
    ``estimate_window_cycles`` after; the events are the same."""
    import _monitor_synth as syn

    from valvetrain_twin.monitor import StreamMonitor, resonance

    rec = syn.recording(30, 110.0, spacing_deg=0.5)
    syn.add_float(rec, 5, 150.0, 170.0)
    at: list[int] = []
    real = resonance.estimate_omega_spectrum
    monkeypatch.setattr(resonance, "estimate_omega_spectrum", lambda *a, **k: at.append(mon.cycles.n_cycles)
                        or real(*a, **k))
    out = {}
    for phase in (0, 3):
        at.clear()
        mon = StreamMonitor(clock=None)
        mon.cycles.set_estimate_phase(phase)
        events = []
        for s in range(0, len(rec), 250):
            events += [e.to_dict() for e in mon.feed(rec[s:s + 250])]
        out[phase] = (list(at), events)
    w = StreamMonitor(clock=None).config.estimate_window_cycles
    assert out[0][0] == [w * k for k in range(1, 30 // w + 1)]
    assert out[3][0] == [w * k + 3 for k in range(1, (30 - 3) // w + 1)]
    assert out[0][1] and out[0][1] == out[3][1]          # a float event, the same in both


def _run_messages(st: CamshaftStepper, profile, n: int, per_msg: int = 10) -> np.ndarray:
    """As sim_node feeds a crank_readings stream: ``per_msg`` readings a message deferred, then one flush."""
    live = LiveSim(st)
    sig = cp.CrankSignal(profile, [3.0, 6.0], [0.15, 0.05], cp.Imperfections(), seed=0)
    out = []
    for i in range(n):
        s = sig.sample(i * 1e-3)
        r = live.feed(1.7e9 + s.time, s.angle, s.speed, defer=True)
        assert not r.error, r.error
        out.extend(r.before + r.blocks)
        if (i + 1) % per_msg == 0:
            blocks, err = live.flush()
            assert not err, err
            out.extend(blocks)
    blocks, err = live.flush()
    out.extend(blocks)
    return np.concatenate(out)


@pytest.mark.parametrize("path, spacing, profile, n, cache", [
    (PUSHROD, 0.5, cp.constant(2100.0), 300, None),                  # the ripple's bins, sim_node's form
    (QSK, 0.5, cp.ramp(1500.0, 2100.0, 0.4, 0.2), 700, None),        # a new bin at nearly every piece
    (QSK, 0.5, cp.constant(2100.0), 400, 3)])                        # the LRU dropping bins inside a call
def test_a_crank_message_in_one_kernel_call_equals_a_call_a_piece(monkeypatch, path, spacing, profile, n, cache):
    """CamshaftStepper.advance_many (a message's ~20 pieces, each with its speed bin's tables from the
    pool, in one run_coupled_many call) gives the rows and the state of one advance() a piece, to the bit."""
    from valvetrain_twin.camshaft import coupled, kernels

    if cache:
        monkeypatch.setattr(coupled, "FAST_LISTS_CACHE", cache)
    calls = {"many": 0, "one": 0}
    many, one = kernels.run_coupled_many, kernels.run_coupled

    def count_many(*a):
        calls["many"] += 1
        return many(*a)

    def count_one(*a):
        calls["one"] += 1
        return one(*a)

    monkeypatch.setattr(kernels, "run_coupled_many", count_many)
    monkeypatch.setattr(kernels, "run_coupled", count_one)
    new = CamshaftStepper(CamshaftConfig(path, [], spacing, 0).camshaft)
    ref = CamshaftStepper(CamshaftConfig(path, [], spacing, 0).camshaft)
    ref.advance_many = None          # LiveSim steps a piece at a time (its path without advance_many)
    a = _run_messages(new, profile, n)
    n_many, n_one = calls["many"], calls["one"]
    b = _run_messages(ref, profile, n)
    assert n_many > 0 and calls["one"] - n_one > 10 * n_many     # one kernel call a message, not one a piece
    assert a.shape == b.shape and a.shape[0] > n * 4.0 / spacing and np.isfinite(a).all()
    np.testing.assert_array_equal(a, b)
    for s1, s2 in zip(new.cam.steppers, ref.cam.steppers):
        np.testing.assert_array_equal(s1.state, s2.state)
        assert (s1._mode, s1._landed, s1.switches, s1._node, s1._t_prev, s1._omega) == \
            (s2._mode, s2._landed, s2.switches, s2._node, s2._t_prev, s2._omega)
    np.testing.assert_array_equal(new.cam._y, ref.cam._y)
    np.testing.assert_array_equal(new.cam._T, ref.cam._T)
    np.testing.assert_array_equal(new.cam._Tprev, ref.cam._Tprev)
    assert (new._theta_prev, new._t_prev, new._om_prev) == (ref._theta_prev, ref._t_prev, ref._om_prev)
    if cache:
        assert len(new.cam._fl_cache) <= cache and new.cam._free_slots + new.cam._freed_slots   # bins were dropped
        assert len(new.cam._pool[0]) <= cache + 40       # the pool holds at most the cache and one call's bins
