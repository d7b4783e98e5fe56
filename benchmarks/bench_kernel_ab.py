"""The Stepper's kernel (``dynamics/integrator.py:run_block``) of this tree against a git revision's, interleaved.

Issue 12: one kernel source for every model with no loss of speed (within 5 % of the hand-kept kernels).
For each model (1dof, 2dof, ohc) and cam output spacing (0.1°, 0.25°; step = spacing) at 2100 rpm, the
arguments of one run_block call over one cam revolution are captured from a Stepper (its ``run_pieces``
call made through :func:`pieces_via`, which makes the same run_block call) and the call is
replayed with the baseline kernel and this tree's kernel in alternating rounds (ABBA order), each round
``--calls`` calls (default about 0.08 s of CPU) timed by ``time.process_time`` (CPU time of this process: the machine is shared).
Printed: ns per sample, median [min-max] over the rounds of each kernel, and the ratio this/baseline
(median of the per-round-pair ratios, min-max).

``--check`` first compares the two kernels bit for bit: every channel, the state, the mode and the switch
count of a Stepper run (3 revolutions in 60 advance calls with a 1 % speed ripple) at 900, 2100 and 2700
rpm, with the scalar 1dof instance and the generic one (``_special`` False), worst relative difference.

The baseline's integrator.py (and the cachedir.py it imports) are taken by ``git show REV:...`` into
``~/.cache/valvetrain_twin/bench_kernel_ab/<hash of the source>/`` (a stable place, so that numba's cache of the
baseline kernels is kept between runs) and imported as a package of their own.

    nice -n 15 .venv/bin/python benchmarks/bench_kernel_ab.py [--baseline main] [--rounds 12] [--check]
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from valvetrain_twin.config import load_config
from valvetrain_twin.dynamics import Stepper, load_valvetrain
from valvetrain_twin.dynamics import stepper as stepper_mod
from valvetrain_twin.dynamics.integrator import run_block as run_block_new
from valvetrain_twin.dynamics.integrator import run_pieces as RUN_PIECES
from valvetrain_twin.units import engine_rpm_to_cam_rad_s

REPO = Path(__file__).resolve().parents[1]
MODELS = ("1dof", "2dof", "ohc")
SPACINGS = (0.1, 0.25)
RPM = 2100.0


def baseline_kernel(rev: str):
    """run_block of git revision ``rev`` (or of the integrator.py file at path ``rev``), imported from a package
    of its own (that integrator.py and this tree's cachedir.py; its imports from the dynamics models, if any,
    are taken from this tree)."""
    def show(name):
        return subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:valvetrain_twin/dynamics/{name}"],
                              check=True, capture_output=True).stdout

    src = Path(rev).read_bytes() if Path(rev).is_file() else show("integrator.py")
    src = src.replace(b"from .models import", b"from valvetrain_twin.dynamics.models import")
    blob = hashlib.sha1(src).hexdigest()[:12]          # the kernel's cache dir: one per integrator source
    top = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "valvetrain_twin" / "bench_kernel_ab"
    pkg = top / blob / f"vt_kernel_{blob}"
    pkg.mkdir(parents=True, exist_ok=True)
    cachedir = (REPO / "valvetrain_twin" / "dynamics" / "cachedir.py").read_bytes()
    for name, data in (("integrator.py", src), ("cachedir.py", cachedir), ("__init__.py", b"")):
        if not (pkg / name).exists() or (pkg / name).read_bytes() != data:
            (pkg / name).write_bytes(data)
    sys.path.insert(0, str(pkg.parent))
    try:
        mod = importlib.import_module(f"vt_kernel_{blob}.integrator")
    finally:
        sys.path.pop(0)
    return mod.run_block, blob


def _stepper(vt, model, spacing, rpm, special=True):
    st = Stepper(vt, model, spacing, max_step_deg=spacing)
    st._special = special
    st.reset(0.0, engine_rpm_to_cam_rad_s(rpm), 0.0)
    return st


def pieces_via(kern):
    """A stand-in for ``integrator.run_pieces`` that makes the one :func:`run_block` call of a Stepper.advance
    target with ``kern`` (this tree's run_block or a baseline's), so that a Stepper runs either kernel."""
    def run_pieces(z, ty, Phis, Hs, E0s, PEs, hs, omqs, tors, slots, MR, CV, ca, outf, tab, cols, out, row, mode, N,
                   n_sub, lmax, dth, cscale, has_tor, landed, t_last, t_last_ok, special, ths, oms, ts, p0, p1, node,
                   th_prev, t_prev, periodic):
        assert p1 - p0 == 1, "Stepper.advance makes one target a call"
        k = int(slots[p0])
        Phi, H, E0, PE, tor, h, omq = Phis[k], Hs[k], E0s[k], PEs[k], tors[k], float(hs[k]), float(omqs[k])
        th1, om, t1 = float(ths[p0]), float(oms[p0]), float(ts[p0])
        k1 = int(math.floor(th1 / dth + 1e-9))
        n_out = k1 // n_sub - node // n_sub
        mode, rows, nsw, landed, tl, tl_ok = kern(
            z, ty, Phi, H, E0, PE, MR, CV, ca, outf, tor, tab, cols, out[row:row + n_out], mode,
            node % N if periodic else 0, N, k1 - node, n_sub, node % n_sub, node, lmax, h, omq, om, dth, t_prev,
            th_prev, (t1 - t_prev) / (th1 - th_prev), cscale, has_tor, landed, t_last if t_last_ok else 0.0,
            t_last_ok, special)
        failed = p0 if (rows < 0 or rows != n_out) else -1
        return mode, row + max(rows, 0), nsw, landed, tl, tl_ok, k1, th1, t1, failed, p0
    return run_pieces


def capture_call(vt, model: str, spacing: float, rpm: float) -> tuple:
    """The arguments of the run_block call of one cam revolution (after one revolution to settle)."""
    st = _stepper(vt, model, spacing, rpm)
    w = engine_rpm_to_cam_rad_s(rpm)
    st.advance(2 * math.pi, w)
    got = []

    def rec(*args):
        got.append(tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args))
        return run_block_new(*args)

    stepper_mod.run_pieces = pieces_via(rec)
    try:
        st.advance(4 * math.pi, w)
    finally:
        stepper_mod.run_pieces = RUN_PIECES
    (args,) = got
    return args


def _timed(kernel, args, calls: int) -> float:
    """CPU ns per sample of ``calls`` replays of one call (z, ty, out fresh each call)."""
    z0, ty0 = args[0], args[1]
    rest = args[2:]
    K = args[17]
    z = z0.copy()
    ty = ty0.copy()
    t0 = time.process_time()
    for _ in range(calls):
        z[:] = z0
        ty[:] = ty0
        kernel(z, ty, *rest)
    return (time.process_time() - t0) / (calls * K) * 1e9


def _stats(v) -> str:
    v = np.asarray(v)
    return f"{np.median(v):6.2f} [{v.min():.2f}-{v.max():.2f}]"


def check(vt, kernel_base) -> float:
    """Worst relative difference (channels, state) of the two kernels over models, speeds and both 1dof paths."""
    worst = 0.0
    for model in MODELS:
        for rpm in (900.0, 2100.0, 2700.0):
            for special in ((True, False) if model == "1dof" else (True,)):
                res = []
                for kern in (kernel_base, run_block_new):
                    stepper_mod.run_pieces = pieces_via(kern)
                    try:
                        st = _stepper(vt, model, 0.25, rpm, special)
                        w = engine_rpm_to_cam_rad_s(rpm)
                        cuts = np.sort(np.random.default_rng(7).uniform(0.0, 6 * math.pi, 60))
                        out = np.concatenate([st.advance(c, w * (1 + 0.01 * math.sin(i)))
                                              for i, c in enumerate(cuts)])
                        res.append((out, st.state.copy(), st._mode, st.switches))
                    finally:
                        stepper_mod.run_pieces = RUN_PIECES
                (a, za, ma, sa), (b, zb, mb, sb) = res
                scale = np.maximum(np.abs(a).max(axis=0), 1e-300)
                d = max(float((np.abs(a - b).max(axis=0) / scale).max()),
                        float(np.abs(za - zb).max() / max(np.abs(za).max(), 1e-300)))
                if ma != mb or sa != sb:
                    d = math.inf
                worst = max(worst, d)
                path = "" if model != "1dof" else (" scalar" if special else " generic")
                print(f"  check {model}{path} {rpm:.0f} rpm: {len(a)} samples, {sa} switches, "
                      f"worst relative difference {d:.3g}")
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="4934008", help="git revision (or integrator.py file) of the baseline "
                    "(default 4934008: the last commit with the hand-kept kernels)")
    ap.add_argument("--new", default="", help="git revision (or integrator.py file) in place of this tree's")
    ap.add_argument("--rounds", type=int, default=12, help="alternating rounds per kernel")
    ap.add_argument("--calls", type=int, default=0, help="calls per round (0: about 0.08 s of CPU)")
    ap.add_argument("--models", nargs="+", default=list(MODELS))
    ap.add_argument("--spacing", nargs="+", type=float, default=list(SPACINGS))
    ap.add_argument("--check", action="store_true", help="bit-identity check first")
    a = ap.parse_args(argv)
    cfg, _ = load_config(None)
    vt = load_valvetrain(cfg, "exhaust")
    global run_block_new
    kb, sha = baseline_kernel(a.baseline)
    if a.new:
        run_block_new, _ = baseline_kernel(a.new)
    print(f"# bench_kernel_ab: run_block of this tree (new) against {a.baseline} (base; integrator.py blob {sha}); DMU exhaust, "
          f"{RPM:g} rpm, step = spacing; CPU ns per sample, median [min-max] of {a.rounds} alternating rounds; "
          f"load average {os.getloadavg()[0]:.2f}")
    if a.check:
        worst = check(vt, kb)
        print(f"# bit identity: worst relative difference {worst:.3g}")
    print(f"{'model':6s} {'spacing':>7s} {'samples':>7s} {'base ns':>22s} {'new ns':>22s} {'new/base':>22s}")
    for model in a.models:
        for sp in a.spacing:
            args = capture_call(vt, model, sp, RPM)
            K = args[17]
            warm = max(_timed(kern, args, 3) for kern in (kb, run_block_new))     # compile/load and warm
            calls = a.calls or max(1, int(0.08e9 / (K * warm)))                  # ~0.08 s CPU a round
            tb, tn, ratio = [], [], []
            for r in range(a.rounds):
                order = (kb, run_block_new) if r % 2 == 0 else (run_block_new, kb)
                t = {id(k): _timed(k, args, calls) for k in order}
                tb.append(t[id(kb)])
                tn.append(t[id(run_block_new)])
                ratio.append(tn[-1] / tb[-1])
            print(f"{model:6s} {sp:7.2f} {K:7d} {_stats(tb):>22s} {_stats(tn):>22s} "
                  f"{np.median(ratio):6.3f} [{min(ratio):.3f}-{max(ratio):.3f}]", flush=True)
    print(f"# load average at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
