"""Multi-objective optimisation over a study's factors (``valvetrain-twin optimize``).

Optimiser: optuna's NSGA-II sampler (Deb et al. 2002, "A fast and elitist multiobjective genetic
algorithm: NSGA-II", IEEE TEC 6(2)), with Deb's constraint domination (constrained NSGA-II). Chosen
over pymoo's NSGA2 because a study's factors mix continuous ranges with categorical levels (law
names): optuna samples and recombines categorical parameters natively, pymoo needs a
mixed-variable mating set-up; optuna's ask/tell interface lets a whole generation be evaluated as
one batch of designs on the same Dask cluster as ``explore``; it is seeded.

Each generation: ``population`` trials are asked, their factor values evaluated as designs
(:func:`valvetrain_twin.studies.evaluate.run_batch`, serial or on Dask), and told with the
objective values; constraints (e.g. lift area >= the base design's) are told as violations
(<= 0: satisfied). The base design is enqueued as one of the first generation when its values lie
within the factors' ranges and levels, so the Pareto set is never worse than it. An invalid design is told as infeasible (violation 1e9, worst objectives), so
every generation stays full. A separation speed that does not occur within the study speeds counts
as the highest study speed (a lower bound: widen the speeds when the Pareto set sits there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from ..config import brepr, check_keys, check_number
from ..errors import ConfigError
from .evaluate import RESPONSES, run_batch

_OPT_KEYS = ("objectives", "constraints", "population", "generations", "seed")
INFEASIBLE = 1.0e9


@dataclass
class Objective:
    response: str
    goal: str          # "max" | "min"


@dataclass
class Constraint:
    response: str
    lo: float | str | None = None     # a number or "base"
    hi: float | str | None = None


@dataclass
class OptimizeSpec:
    objectives: list[Objective]
    constraints: list[Constraint] = field(default_factory=list)
    population: int = 16
    generations: int = 8
    seed: int = 0


def parse_optimize(sec: Any, where: str) -> OptimizeSpec:
    """Check the study's ``optimize:`` section (docs/studies.md)."""
    def err(msg, key=None, hint=None):
        return ConfigError(f"{where}: {msg}", hint, path=key)

    try:
        check_keys(sec, _OPT_KEYS, "optimize", required=("objectives",))
    except ConfigError as exc:
        raise err(str(exc), exc.path) from None
    objs = sec["objectives"]
    if not isinstance(objs, list) or not 1 <= len(objs) <= 4:
        raise err(f"optimize.objectives = {brepr(objs)}: expected a list of 1 to 4 {{response: NAME, goal: max|min}}",
                  "optimize.objectives")
    out = []
    for i, o in enumerate(objs):
        key = f"optimize.objectives[{i}]"
        try:
            check_keys(o, ("response", "goal"), key, required=("response", "goal"))
        except ConfigError as exc:
            raise err(str(exc), key) from None
        if o["response"] not in RESPONSES:
            raise err(f"{key}.response = {brepr(o['response'])}: not a response", key,
                      f"choose one of: {', '.join(RESPONSES)}")
        if o["goal"] not in ("max", "min"):
            raise err(f"{key}.goal = {brepr(o['goal'])}: expected max or min", key)
        out.append(Objective(o["response"], o["goal"]))
    cons = []
    for i, c in enumerate(sec.get("constraints") or []):
        key = f"optimize.constraints[{i}]"
        try:
            check_keys(c, ("response", "min", "max"), key, required=("response",))
        except ConfigError as exc:
            raise err(str(exc), key) from None
        if c["response"] not in RESPONSES:
            raise err(f"{key}.response = {brepr(c['response'])}: not a response", key,
                      f"choose one of: {', '.join(RESPONSES)}")
        if "min" not in c and "max" not in c:
            raise err(f"{key}: give min and/or max (a number, or base = the base design's value)", key)
        bounds = []
        for b in ("min", "max"):
            v = c.get(b)
            if v is None or v == "base":
                bounds.append(v)
            else:
                try:
                    bounds.append(check_number(v, f"{key}.{b}"))
                except ConfigError as exc:
                    raise err(str(exc), key) from None
        cons.append(Constraint(c["response"], bounds[0], bounds[1]))
    try:
        pop = int(check_number(sec.get("population", 16), "optimize.population", lo=4, hi=10000, integer=True))
        gen = int(check_number(sec.get("generations", 8), "optimize.generations", lo=1, hi=10000, integer=True))
        seed = int(check_number(sec.get("seed", 0), "optimize.seed", lo=0, hi=2 ** 32 - 1, integer=True))
    except ConfigError as exc:
        raise err(str(exc), exc.path) from None
    return OptimizeSpec(out, cons, pop, gen, seed)


def _suggest(trial, f) -> Any:
    if f.levels is not None:
        return trial.suggest_categorical(f.name, list(f.levels))
    lo, hi = f.range
    if f.integer:
        return trial.suggest_int(f.name, int(math.ceil(lo)), int(math.floor(hi)))
    return trial.suggest_float(f.name, lo, hi)


def _inside(f, v) -> bool:
    if v is None:
        return False
    if f.levels is not None:
        return v in f.levels
    return isinstance(v, (int, float)) and f.range[0] <= v <= f.range[1]


def objective_values(spec: OptimizeSpec, scal: Mapping, top_rpm: float) -> list[float]:
    vals = []
    for o in spec.objectives:
        v = float(scal[o.response])
        if o.response == "separation_speed_rpm" and not scal.get("separation_found", 1.0) > 0.5:
            v = top_rpm
        vals.append(v)
    return vals


def violations(spec: OptimizeSpec, scal: Mapping, base: Mapping) -> list[float]:
    """Constraint violations (<= 0 satisfied), relative to the bound's size."""
    out = []
    for c in spec.constraints:
        v = float(scal[c.response])
        for bound, sign in ((c.lo, -1.0), (c.hi, +1.0)):
            if bound is None:
                continue
            b = float(base[c.response]) if bound == "base" else float(bound)
            scale = max(abs(b), 1e-12)
            out.append(INFEASIBLE if not math.isfinite(v) else sign * (v - b) / scale)
    return out


def run_optimize(st, spec: OptimizeSpec, *, client=None, serial: bool = True,
                 progress: Callable[[int, int], None] | None = None) -> dict:
    """Run NSGA-II; returns {"trials": list of dicts, "pareto": indices, "base": base scalars, "directions"}.

    ``client`` a ``distributed.Client`` (a generation = one task per trial batch), else in-process.
    """
    import optuna

    from .designs import base_values

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    job = st.job()
    paths = {f.name: f.path for f in st.factors}
    top = float(max(job["speeds_rpm"]))
    base_vals = base_values(st)
    base = run_batch(job, [(0, base_vals)], paths)[0][1]
    if not base["valid"]:
        raise ConfigError(f"optimize: the base design does not run ({base['reason']})")
    base_s = base["scalars"]

    sampler = optuna.samplers.NSGAIISampler(population_size=spec.population, seed=spec.seed)
    directions = ["maximize" if o.goal == "max" else "minimize" for o in spec.objectives]
    study = optuna.create_study(directions=directions, sampler=sampler)
    # the base design is one of the first generation (when its values lie in the factors' ranges/levels)
    if all(_inside(f, base_vals.get(f.name)) for f in st.factors):
        study.enqueue_trial({f.name: base_vals[f.name] for f in st.factors})
    worst = [-INFEASIBLE if d == "maximize" else INFEASIBLE for d in directions]
    trials: list[dict] = []
    job_f = client.scatter(job, broadcast=True) if client is not None else job
    from .batching import batch_size_for, n_workers

    bs = batch_size_for(st, spec.population, 1 if client is None else n_workers(client))
    total = spec.population * spec.generations
    for g in range(spec.generations):
        asked = [study.ask() for _ in range(spec.population)]
        designs = [{f.name: _suggest(t, f) for f in st.factors} for t in asked]
        pairs = list(enumerate(designs))
        chunks = [pairs[i:i + bs] for i in range(0, len(pairs), bs)]
        if client is None:
            results = [r for ch in chunks for r in run_batch(job, ch, paths)]
        else:
            futs = [client.submit(run_batch, job_f, ch, paths, pure=False, retries=2) for ch in chunks]
            results = [r for f in futs for r in f.result()]
        results.sort(key=lambda r: r[0])
        for (i, r), t in zip(results, asked):
            if r["valid"]:
                vals = objective_values(spec, r["scalars"], top)
                viol = violations(spec, r["scalars"], base_s)
                ok = all(math.isfinite(v) for v in vals)
            else:
                ok = False
            if not ok:
                vals, viol = worst, [INFEASIBLE] * max(1, len(spec.constraints) * 2)
            for j, v in enumerate(viol if spec.constraints else []):
                t.set_constraint(f"c{j}", v)      # constrained NSGA-II: <= 0 satisfied
            study.tell(t, vals)
            trials.append({"generation": g, "values": designs[i], "valid": bool(r["valid"]), "reason": r["reason"],
                           "scalars": r["scalars"], "per_speed": r["per_speed"], "objectives": vals,
                           "violations": viol if spec.constraints else [],
                           "feasible": ok and all(v <= 0 for v in viol)})
        if progress:
            progress(len(trials), total)
    pareto = pareto_front(trials, directions)
    return {"trials": trials, "pareto": pareto, "base": base_s, "base_values": base_vals, "directions": directions,
            "top_rpm": top}


def pareto_front(trials: list[dict], directions: list[str]) -> list[int]:
    """Indices of the feasible, non-dominated trials (objectives with their directions)."""
    idx = [i for i, t in enumerate(trials) if t["feasible"]]
    if not idx:
        return []
    sgn = np.array([1.0 if d == "minimize" else -1.0 for d in directions])
    f = np.array([trials[i]["objectives"] for i in idx]) * sgn
    keep = []
    for a in range(len(idx)):
        dominated = np.any(np.all(f <= f[a], axis=1) & np.any(f < f[a], axis=1))
        if not dominated:
            keep.append(idx[a])
    # one entry per distinct design
    seen, out = set(), []
    for i in keep:
        key = tuple(sorted((k, repr(v)) for k, v in trials[i]["values"].items()))
        if key not in seen:
            seen.add(key)
            out.append(i)
    return out


def pareto_config(st, values: Mapping) -> dict:
    """The base config with a design's factor values applied: a config ``simulate`` and ``sim_node`` take."""
    from ..config import apply_overrides
    from .study import override_item

    paths = {f.name: f.path for f in st.factors}
    return apply_overrides(st.base_config, [override_item(paths[k], v) for k, v in values.items()])
