"""sim_node's configuration rules and block batching, without ROS (valvetrain_twin.sim_config).

The same rules run in sim_node over SetParameters (test_ros_sim_vtparams.py checks them over DDS);
here each one is checked directly, including the refusals and their one-line reasons."""

from __future__ import annotations

import math

import numpy as np
import pytest

from valvetrain_twin.config import config_roots
from valvetrain_twin.errors import ConfigError
from valvetrain_twin.sim_config import BlockBatcher, SimConfig

PRELOAD = "valvetrains.exhaust.springs.0.preload_n"
MASS = "valvetrains.exhaust.valve.mass_kg"


@pytest.fixture()
def conf():
    return SimConfig({"config_file": "", "valve": "exhaust", "model": "ohc", "spacing_deg": 0.5, "set": []})


def test_start_loads_the_shipped_valvetrain_and_its_typed_leaves(conf):
    assert PRELOAD in conf.leaves and MASS in conf.leaves
    assert conf.valvetrain.springs[0].preload == pytest.approx(550.0)
    assert conf.effective(PRELOAD) == 550.0 and conf.typed == {}


def test_typed_values_win_over_yaml_and_set(conf):
    conf.commit(conf.propose({"set": [f"{PRELOAD}=600.0"]}, {}))
    assert conf.valvetrain.springs[0].preload == pytest.approx(600.0)
    p = conf.propose({}, {PRELOAD: 620.0})
    assert p.typed == {PRELOAD: 620.0} and p.leaves is None
    conf.commit(p)
    assert conf.valvetrain.springs[0].preload == pytest.approx(620.0) and conf.effective(PRELOAD) == 620.0


def test_a_later_set_item_wins_over_a_typed_value_at_its_path_only(conf):
    conf.commit(conf.propose({}, {PRELOAD: 620.0, MASS: 0.25}))
    p = conf.propose({"set": [f"{PRELOAD}=640.0"]}, {})
    assert p.typed == {MASS: 0.25}                      # the set item is the later write at its path
    conf.commit(p)
    assert conf.valvetrain.springs[0].preload == pytest.approx(640.0)
    assert conf.valvetrain.valve_mass == pytest.approx(0.25)
    # the same set item again (unchanged) does not drop a typed value given after it
    conf.commit(conf.propose({}, {PRELOAD: 660.0}))
    assert conf.propose({"set": [f"{PRELOAD}=640.0"]}, {}).typed[PRELOAD] == 660.0


def test_a_new_valve_reads_its_section_anew_and_cannot_carry_typed_values(conf):
    conf.commit(conf.propose({}, {PRELOAD: 620.0}))
    with pytest.raises(ConfigError, match="change valve / config_file alone"):
        conf.propose({"valve": "intake"}, {PRELOAD: 630.0})
    p = conf.propose({"valve": "intake"}, {})
    assert p.typed == {} and p.leaves and all(".intake." in leaf.name for leaf in p.leaves)
    conf.commit(p)
    assert PRELOAD not in conf.leaves and conf.cfg["valve"] == "intake"


@pytest.mark.parametrize("changes, typed, needle", [
    ({"model": "3dof"}, {}, "model '3dof' unknown: choose one of 1dof, 2dof, ohc"),
    ({"spacing_deg": math.nan}, {}, "spacing_deg = nan: must be a finite number"),
    ({"spacing_deg": 50.0}, {}, "spacing_deg = 50.0"),
    ({}, {MASS: -0.1}, "mass_kg"),
    ({"set": ["valvetrains.exhaust.springs.0.rate_n_per_mm=-5.0"]}, {}, "rate_n_per_mm"),
    ({"valve": "nonexistent"}, {}, "nonexistent"),
])
def test_bad_changes_are_refused_with_one_line_and_leave_the_config(conf, changes, typed, needle):
    before = (dict(conf.cfg), conf.valvetrain)
    with pytest.raises(ConfigError) as exc:
        conf.propose(changes, typed)
    assert needle in str(exc.value) and "\n" not in str(exc.value)
    assert (dict(conf.cfg), conf.valvetrain) == before


def test_runtime_config_file_only_under_the_allowed_roots(tmp_path, conf):
    outside = tmp_path / "other.yaml"
    outside.write_text("engine: {}\n")
    with pytest.raises(ConfigError, match="allowed"):
        conf.propose({"config_file": str(outside)}, {})
    allowed = SimConfig(dict(conf.cfg), roots=config_roots([tmp_path]))
    with pytest.raises(ConfigError) as exc:          # inside the roots: read, and refused for its content
        allowed.propose({"config_file": str(outside)}, {})
    assert "allowed" not in str(exc.value)


def test_no_change_is_no_proposal(conf):
    assert conf.propose({"block_min_samples": 5}, {"not.a.leaf": 1.0}) is None


def _rows(n, t0=0.0):
    a = np.zeros((n, 14))
    a[:, 0] = t0 + np.arange(n) * 1e-4
    a[:, 1] = np.arange(n) * 1e-3
    return a


def test_batcher_sends_at_min_samples_or_delay_in_bounded_parts():
    b = BlockBatcher(min_samples=100, max_samples=64, max_delay_s=0.005)
    assert b.add(_rows(60), now=0.0) == [] and b.pending == 60
    out = b.add(_rows(60), now=0.001)                  # 120 >= 100: sent, in parts of <= 64
    assert [len(p) for p in out] == [64, 56] and b.pending == 0
    assert b.add(_rows(10), now=1.0) == [] and not b.due(1.004) and b.due(1.0051)
    assert [len(p) for p in b.add(_rows(5), now=1.006)] == [15]   # the first row waited 6 ms
    assert b.flush() == []


def test_batcher_drops_and_counts_non_finite_rows_never_sends_them():
    b = BlockBatcher(min_samples=10, max_samples=100, max_delay_s=1.0)
    r = _rows(12)
    r[3, 5] = math.nan
    r[7, 2] = math.inf
    out = b.add(r, now=0.0)
    assert b.dropped_nonfinite == 2 and [len(p) for p in out] == [10]
    assert all(np.isfinite(p).all() for p in out)
    b.add(_rows(3), now=0.1)
    assert b.pending_span(0) == pytest.approx(2e-4)
    b.clear()
    assert b.pending == 0 and b.flush() == []


def test_batcher_fresh_rows_reach_in_process_consumers_once_in_order_whatever_the_blocks():
    """twin_node: the monitor gets every message's rows at once, the DDS blocks go out less often;
    both see the same rows (finite ones), each exactly once, in order."""
    b = BlockBatcher(min_samples=50, max_samples=30, max_delay_s=10.0, track_fresh=True)
    sent, fed = [], []
    for k in range(7):
        r = _rows(20, t0=k * 20e-4)
        r[:, 1] += k * 20e-3
        if k == 3:
            r[5, 4] = math.nan                        # dropped for both
        sent += b.add(r, now=0.0)
        f = b.take_fresh()
        assert f is not None and len(f) == (19 if k == 3 else 20)
        fed.append(f)
        assert b.take_fresh() is None                 # each row once
    sent += b.flush()
    a_sent, a_fed = np.concatenate(sent), np.concatenate(fed)
    assert len(a_fed) == 139 and np.array_equal(a_sent, a_fed)
    assert np.all(np.diff(a_fed[:, 1]) > 0)
    assert all(len(p) <= 30 for p in sent)
    b.add(_rows(5), now=0.0)
    b.clear()                                         # a failed step: its rows reach nobody
    assert b.take_fresh() is None and b.flush() == []
    assert BlockBatcher(track_fresh=False).take_fresh() is None
