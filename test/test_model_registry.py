"""The valvetrain model registry (dynamics.models): the built-in models are registered builders, and a
model registered later runs through the Stepper, the sweep code and sim_node's configuration checks
without touching them (issue 12: adding a model touched ~8 files)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from valvetrain_twin.config import load_config
from valvetrain_twin.dynamics import Stepper, build_model, load_valvetrain
from valvetrain_twin.dynamics.models import MODELS, REGISTRY, ModelSpec, model_names, register_model
from valvetrain_twin.errors import ConfigError, SimulationError
from valvetrain_twin.sim_config import check_model
from valvetrain_twin.units import RPM


@pytest.fixture(scope="module")
def vt():
    data, _ = load_config(None)
    return load_valvetrain(data, valve="exhaust")


@pytest.fixture()
def stiff_1dof():
    """A plug-in: the 1dof model with its spring twice as stiff (registered for one test)."""
    def build(v):
        m = REGISTRY["1dof"].build(v)
        return replace(m, name="1dof_stiff", K=2.0 * m.K)
    spec = register_model(ModelSpec("1dof_stiff", build, False, "test plug-in"))
    yield spec
    del REGISTRY["1dof_stiff"]


def test_builtins_are_registered_in_order_and_reduced_rules_hold(vt):
    assert model_names()[:4] == MODELS == ("1dof", "2dof", "ohc", "pushrod")
    for name in MODELS[:3]:
        m = build_model(vt, name)
        assert m.name == name and m.M.shape == m.K.shape == m.C.shape == (m.n, m.n)
    assert [REGISTRY[n].full_geometry for n in MODELS] == [False, True, True, True]
    with pytest.raises(SimulationError, match="unknown model '3dof'"):
        build_model(vt, "3dof")
    with pytest.raises(ValueError, match="registered already"):
        register_model(ModelSpec("ohc", REGISTRY["ohc"].build, True, "again"))


def test_a_registered_model_runs_everywhere_unchanged(vt, stiff_1dof):
    assert "1dof_stiff" in model_names()
    check_model("1dof_stiff")                       # sim_node's configuration check sees it
    m0, m1 = build_model(vt, "1dof"), build_model(vt, "1dof_stiff")
    w0 = math.sqrt(m0.K[0, 0] / m0.M[0, 0])
    assert math.sqrt(m1.K[0, 0] / m1.M[0, 0]) == pytest.approx(math.sqrt(2.0) * w0)
    w = 1500 * RPM / 2
    blocks = {}
    for name in ("1dof", "1dof_stiff"):
        st = Stepper(vt, name, 1.0)
        st.reset(0.0, w, 0.0)
        blocks[name] = st.advance(2 * math.pi, w)
    a, b = blocks["1dof"], blocks["1dof_stiff"]
    assert a.shape == b.shape and np.isfinite(b).all()
    assert np.abs(a[:, 3] - b[:, 3]).max() > 1e-7         # a different valve motion: its own model ran
    del REGISTRY["1dof_stiff"]
    with pytest.raises(ConfigError, match="unknown"):
        check_model("1dof_stiff")
    REGISTRY["1dof_stiff"] = stiff_1dof                  # for the fixture's teardown
