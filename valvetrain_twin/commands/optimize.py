"""``valvetrain-twin optimize``: multi-objective optimisation (NSGA-II) over a study's factors.

    valvetrain-twin optimize STUDY.yaml --out DIR [--scheduler URL | --workers N]
                             [--population P] [--generations G]
"""

from __future__ import annotations

import argparse
import contextlib
import math
from pathlib import Path

from ..errors import InputError
from ._common import save_figure
from ._dyn_common import Progress


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("optimize", help="multi-objective optimisation (NSGA-II) of a study's factors",
                       description="NSGA-II (optuna) over the factors of a study file with an optimize: section "
                                   "(objectives, constraints; docs/studies.md), each generation evaluated as a "
                                   "batch of designs in this process or on Dask. Writes DIR/trials.zarr (every "
                                   "trial, the Pareto set flagged), DIR/pareto.png and DIR/pareto_K.yaml: each "
                                   "Pareto design as a config that simulate and sim_node take.")
    p.add_argument("study", metavar="STUDY.yaml", help="study file with an optimize: section")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (must not hold a trials.zarr)")
    p.add_argument("--scheduler", metavar="URL", default=None, help="a running Dask scheduler (tcp://HOST:8786)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="run on a local Dask cluster of N worker processes (default: in this process)")
    p.add_argument("--population", type=int, default=None, metavar="P", help="override optimize.population")
    p.add_argument("--generations", type=int, default=None, metavar="G", help="override optimize.generations")
    p.add_argument("--progress", action="store_true", help="progress bar on stderr even when not a terminal")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import yaml

    from ..studies import load_study, store
    from ..studies.optimize import pareto_config, run_optimize

    st = load_study(args.study)
    if st.optimize is None:
        raise InputError(f"study {args.study!r} has no optimize: section", "add objectives (docs/studies.md)")
    spec = st.optimize
    if args.population is not None:
        if not 4 <= args.population <= 10000:
            raise InputError(f"--population {args.population}: must be 4..10000")
        spec.population = args.population
    if args.generations is not None:
        if not 1 <= args.generations <= 10000:
            raise InputError(f"--generations {args.generations}: must be 1..10000")
        spec.generations = args.generations
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise InputError(f"--workers {args.workers}: must be 1..256")
    out = Path(args.out)
    if (out / "trials.zarr").exists():
        raise InputError(f"--out {str(out)!r} holds a trials.zarr already", "choose another folder or remove it")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {str(out)!r}: cannot make the folder ({exc.strerror or exc})") from None
    where = (f"scheduler {args.scheduler}" if args.scheduler else
             f"local cluster of {args.workers} workers" if args.workers else "in this process")
    objs = ", ".join(f"{o.goal} {o.response}" for o in spec.objectives)
    print(f"optimize {st.name}: NSGA-II (optuna), population {spec.population} x {spec.generations} generations, "
          f"{len(st.factors)} factors; objectives: {objs}; {where}")
    if args.scheduler or args.workers:
        from ..studies.runner import dask_client

        ctx = dask_client(args.scheduler, args.workers)
    else:
        ctx = contextlib.nullcontext(None)
    with ctx as cl:
        res = run_optimize(st, spec, client=cl, progress=Progress(f"optimize {st.name}",
                                                                   True if args.progress else None))
    trials, pareto, base = res["trials"], res["pareto"], res["base"]
    # every trial as a Dataset (dims design x speed), the Pareto set flagged
    import numpy as np

    designs = [t["values"] for t in trials]
    st.include_base = False
    ds = store.fill(store.empty_dataset(st, designs), [(i, t) for i, t in enumerate(trials)])
    ds["generation"] = ("design", np.array([t["generation"] for t in trials]), {"description": "NSGA-II generation"})
    ds["feasible"] = ("design", np.array([t["feasible"] for t in trials]), {"description": "valid and every "
                                                                              "constraint met"})
    flag = np.zeros(len(trials), dtype=bool)
    flag[pareto] = True
    ds["pareto"] = ("design", flag, {"description": "in the Pareto set (feasible, non-dominated)"})
    ds.attrs["source"] = "valvetrain-twin optimize"
    ds.attrs["objectives"] = objs
    ds.attrs["base_design"] = str({k: v for k, v in res["base_values"].items()})
    for o in spec.objectives:
        ds.attrs[f"base_{o.response}"] = float(base[o.response])
    store.write_whole(ds, out / "trials.zarr")
    # the Pareto designs as configs
    names = [f.name for f in st.factors]
    print(f"{len(trials)} trials, {sum(t['feasible'] for t in trials)} feasible, {len(pareto)} in the Pareto set; "
          f"base design: " + ", ".join(f"{o.response} {base[o.response]:.4g}" for o in spec.objectives))
    hdr = ["k", "trial"] + names + [o.response for o in spec.objectives] + ["beats base on all"]
    rows = []
    order = sorted(pareto, key=lambda i: trials[i]["objectives"][0], reverse=spec.objectives[0].goal == "max")
    for k, i in enumerate(order):
        t = trials[i]
        beats = all((v > base[o.response]) if o.goal == "max" else (v < base[o.response])
                    for v, o in zip(t["objectives"], spec.objectives))
        cfg = pareto_config(st, t["values"])
        path = out / f"pareto_{k}.yaml"
        head = (f"# Pareto design {k} of `valvetrain-twin optimize {args.study}` (trial {i}, generation "
                f"{t['generation']}), base config {st.config_path}\n# factors: "
                + ", ".join(f"{n} = {t['values'][n]}" for n in names) + "\n# objectives: "
                + ", ".join(f"{o.response} = {v:.6g}" for o, v in zip(spec.objectives, t["objectives"])) + "\n")
        try:
            path.write_text(head + yaml.safe_dump(cfg, sort_keys=False, allow_unicode=True))
        except OSError as exc:
            raise InputError(f"--out: cannot write {str(path)!r} ({exc.strerror or exc})") from None
        rows.append([str(k), str(i)] + [f"{t['values'][n]:.4g}" if isinstance(t["values"][n], float)
                                        else str(t["values"][n]) for n in names]
                    + [f"{v:.4g}" for v in t["objectives"]] + ["yes" if beats else "no"])
    w = [max(len(h), *(len(r[j]) for r in rows)) if rows else len(h) for j, h in enumerate(hdr)]
    print(" ".join(h.rjust(w[j]) for j, h in enumerate(hdr)))
    for r in rows:
        print(" ".join(x.rjust(w[j]) for j, x in enumerate(r)))
    if len(spec.objectives) >= 2:
        save_figure(_plot(trials, pareto, base, spec, st.name), out / "pareto.png", "--out")
    print(f"trials: {out / 'trials.zarr'}; Pareto configs: {out}/pareto_K.yaml (K = 0..{max(len(pareto) - 1, 0)})"
          + (f"; plot: {out / 'pareto.png'}" if len(spec.objectives) >= 2 else ""))
    return 0


def _plot(trials, pareto, base, spec, name):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    o1, o2 = spec.objectives[:2]
    fig, ax = plt.subplots(figsize=(7, 5))
    feas = [t for t in trials if t["feasible"]]
    infe = [t for t in trials if t["valid"] and not t["feasible"]]
    if infe:
        ax.scatter([t["objectives"][0] for t in infe], [t["objectives"][1] for t in infe], s=10, c="0.8",
                   label="infeasible (constraints)")
    if feas:
        ax.scatter([t["objectives"][0] for t in feas], [t["objectives"][1] for t in feas], s=12, c="C0",
                   label="feasible trials")
    pts = sorted((trials[i]["objectives"][0], trials[i]["objectives"][1]) for i in pareto)
    if pts:
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", c="C3", label="Pareto set")
    b1, b2 = base[o1.response], base[o2.response]
    if math.isfinite(b1) and math.isfinite(b2):
        ax.plot([b1], [b2], "k*", ms=14, label="base design")
    ax.set_xlabel(f"{o1.response} ({o1.goal})")
    ax.set_ylabel(f"{o2.response} ({o2.goal})")
    ax.legend(fontsize=8)
    ax.set_title(f"{name}: NSGA-II, {len(trials)} trials", fontsize=9)
    fig.tight_layout()
    return fig
