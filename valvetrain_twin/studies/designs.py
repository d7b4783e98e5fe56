"""Design generation: full factorial, Latin hypercube and Sobol (``scipy.stats.qmc``, seeded), Monte
Carlo tolerances around a nominal.

A design is a mapping factor name -> value (a number in the factor's config unit, or a level name).
Design 0 is the base design (the config's own values) when ``include_base`` is set; its factor
values are the config's. Space-filling designs map the unit hypercube to the factors: a ``range``
linearly (McKay, Beckman & Conover 1979 for the Latin hypercube; Sobol 1967 / Owen scrambling for
Sobol), ``levels`` by equal-width bins of [0, 1) (a categorical or discrete factor).
Monte Carlo draws each factor independently: ``normal`` with the tolerance as ±3σ (the usual
process-capability reading of a drawing tolerance), or ``uniform`` over ±tolerance.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from .study import Factor, Study, config_value


def design_count(st: Study) -> int:
    """Number of designs the study makes (base design included); 0 for an optimize-only study."""
    if st.design_type == "optimize":
        return 0
    if st.design_type == "full-factorial":
        n = 1
        for f in st.factors:
            n *= len(_levels(f))
    else:
        n = int(st.samples)
    return n + (1 if st.include_base else 0)


def _levels(f: Factor) -> list:
    if f.levels is not None:
        return list(f.levels)
    lo, hi = f.range
    v = np.linspace(lo, hi, f.n_levels).tolist()
    return [round(x) for x in v] if f.integer else v


def _from_unit(f: Factor, u: np.ndarray) -> list:
    """Map samples in [0, 1) to factor values."""
    if f.levels is not None:
        idx = np.minimum((u * len(f.levels)).astype(int), len(f.levels) - 1)
        return [f.levels[i] for i in idx]
    lo, hi = f.range
    x = lo + u * (hi - lo)
    return [int(round(v)) for v in x] if f.integer else x.tolist()


def base_values(st: Study) -> dict:
    """Factor values of the base design (the base config's values; a Monte Carlo factor's nominal)."""
    out = {}
    for f in st.factors:
        if f.nominal is not None:
            out[f.name] = f.nominal
        else:
            try:
                out[f.name] = config_value(st.base_config, f.path)
            except (KeyError, IndexError, ValueError):
                out[f.name] = None
    return out


def generate(st: Study) -> list[dict]:
    """All designs of the study, in order: list of {factor name: value}. Deterministic for a seed."""
    designs: list[dict] = []
    if st.design_type == "optimize":  # an optimize-only study: its designs come from the optimiser
        return designs
    names = [f.name for f in st.factors]
    k = len(st.factors)
    if st.design_type == "full-factorial":
        for combo in itertools.product(*[_levels(f) for f in st.factors]):
            designs.append(dict(zip(names, combo)))
    elif st.design_type in ("latin-hypercube", "sobol"):
        from scipy.stats import qmc

        if st.design_type == "latin-hypercube":
            u = qmc.LatinHypercube(d=k, seed=np.random.default_rng(st.seed)).random(st.samples)
        else:
            m = int(round(math.log2(st.samples)))
            u = qmc.Sobol(d=k, scramble=True, seed=np.random.default_rng(st.seed)).random_base2(m)
        cols = [_from_unit(f, u[:, j]) for j, f in enumerate(st.factors)]
        designs = [dict(zip(names, row)) for row in zip(*cols)]
    elif st.design_type == "monte-carlo":
        rng = np.random.default_rng(st.seed)
        cols = []
        for f in st.factors:
            nom = float(f.nominal)
            (tk, tv), = f.tolerance.items()
            tol = tv if tk == "plus_minus" else abs(nom) * tv / 100.0
            if f.distribution == "normal":
                x = rng.normal(nom, tol / 3.0, st.samples)
            else:
                x = rng.uniform(nom - tol, nom + tol, st.samples)
            cols.append([int(round(v)) for v in x] if f.integer else x.tolist())
        designs = [dict(zip(names, row)) for row in zip(*cols)]
    else:  # pragma: no cover - parse_study checks the type
        raise ValueError(st.design_type)
    if st.include_base:
        designs.insert(0, base_values(st))
    return designs
