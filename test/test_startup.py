"""Start-up (issue 10 §4): the numba kernels are compiled once before the nodes need them, their cache
works for a read-only installed package, and the demo waits for its nodes as long as they progress."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from valvetrain_twin.dynamics import cachedir, warmup
from valvetrain_twin.startup import BusyWatch, wait_ready

REPO = Path(__file__).resolve().parent.parent


# ----------------------------------------------------------------------------- progress-based wait

class FakeClock:
    def __init__(self, dt: float = 0.2):
        self.t = 1000.0
        self.dt = dt

    def __call__(self) -> float:
        return self.t

    def step(self) -> None:
        self.t += self.dt

    @property
    def elapsed(self) -> float:
        return self.t - 1000.0


def test_wait_times_out_after_the_no_progress_span_and_names_what_is_missing():
    clk = FakeClock()
    reports = []
    r = wait_ready(lambda: ["sim_node -> crank_angle"], lambda: False, timeout_without_progress=60.0,
                   step=clk.step, clock=clk, report=lambda m, w, i: reports.append((m, w, i)), report_every=10.0)
    assert r.timed_out and not r.ready and not r.stopped
    assert 60.0 <= r.waited < 60.5 and r.idle == r.waited
    assert r.missing == ["sim_node -> crank_angle"]
    # a report every ~10 s, each naming the missing item
    assert len(reports) == 5 and all(m == ["sim_node -> crank_angle"] for m, _, _ in reports)
    assert [round(w) for _, w, _ in reports] == [10, 20, 30, 40, 50]


def test_wait_does_not_time_out_while_there_is_progress():
    clk = FakeClock()
    # a log grows for the first 150 s (a slow start), then nothing: the timeout counts from then
    r = wait_ready(lambda: ["monitor_node -> valvetrain/samples"], lambda: clk.elapsed < 150.0,
                   timeout_without_progress=60.0, step=clk.step, clock=clk)
    assert r.timed_out and 209.5 <= r.waited < 210.5 and 60.0 <= r.idle < 60.5


def test_a_new_subscriber_counts_as_progress_and_ready_returns_at_once():
    clk = FakeClock()

    def missing():
        if clk.elapsed < 50.0:
            return ["sim_node -> crank_angle", "monitor_node -> crank_angle"]
        if clk.elapsed < 100.0:
            return ["monitor_node -> crank_angle"]
        return []

    r = wait_ready(missing, timeout_without_progress=60.0, step=clk.step, clock=clk)
    assert r.ready and not r.timed_out and 100.0 <= r.waited < 100.5
    # one subscriber appears at 50 s, the other never: the timeout counts from 50 s
    clk = FakeClock()
    r = wait_ready(lambda: (["a", "b"] if clk.elapsed < 50.0 else ["b"]), timeout_without_progress=60.0,
                   step=clk.step, clock=clk)
    assert r.timed_out and r.missing == ["b"] and 110.0 <= r.waited < 110.5


def test_wait_grace_max_wait_stop_and_step_errors():
    clk = FakeClock()
    r = wait_ready(lambda: ["x"], timeout_without_progress=10.0, grace=30.0, step=clk.step, clock=clk)
    assert r.timed_out and 30.0 <= r.waited < 30.5               # never before the grace period
    clk = FakeClock()
    r = wait_ready(lambda: ["x"], lambda: True, timeout_without_progress=10.0, max_wait=100.0,
                   step=clk.step, clock=clk)
    assert r.timed_out and 100.0 <= r.waited < 100.5 and r.idle == 0.0   # endless progress has a limit
    clk = FakeClock()
    r = wait_ready(lambda: ["x"], stop=lambda: clk.elapsed >= 5.0, step=clk.step, clock=clk)
    assert r.stopped and not r.timed_out and r.missing == ["x"]

    def died():
        raise RuntimeError("sim_node exited")

    with pytest.raises(RuntimeError, match="sim_node exited"):
        wait_ready(lambda: ["x"], step=died, clock=FakeClock())


def test_busy_watch_sees_a_computing_process_but_not_an_idle_one():
    clk = FakeClock()
    cpu = {1: 0.0, 2: 0.0}
    watch = BusyWatch(window=5.0, min_share=0.2, clock=clk, cpu=lambda pid: cpu.get(pid))
    seen = {1: [], 2: []}
    for _ in range(100):                     # 20 s
        clk.step()
        cpu[1] += 0.2 * 0.5                  # compiling at half a core (a busy machine)
        cpu[2] += 0.2 * 0.02                 # an idle node: timers, 2 % of a core
        for pid in (1, 2):
            seen[pid].append(watch(pid))
    assert all(seen[1][15:]) and not any(seen[2])
    assert watch(3) is False                  # gone / unknown process
    if sys.platform.startswith("linux"):
        assert busy_cpu() > 0


def busy_cpu() -> float:
    from valvetrain_twin.startup import cpu_seconds

    sum(i * i for i in range(200_000))
    return cpu_seconds(os.getpid()) or 0.0


# ----------------------------------------------------------------------------- warm-up

def test_warm_up_runs_a_stepper_of_each_model_and_reports_its_time():
    r = warmup.warm_up(models=("1dof", "ohc", "1dof"))
    assert r["models"] == ["1dof", "ohc"]
    assert r["seconds"] > 0 and r["compiled"] >= 0 and r["loaded"] >= 0
    from valvetrain_twin.dynamics import integrator

    for name in warmup.ENTRY_KERNELS:                       # compiled (or loaded) in this process
        assert getattr(integrator, name).signatures, name
    assert Path(r["cache_dir"]) == Path(integrator.run_block.stats.cache_path)
    assert warmup.kernels_cached()                          # and on disk for the next process


def test_cache_dir_choice(monkeypatch, tmp_path):
    # the user's own NUMBA_CACHE_DIR is kept
    env = {"NUMBA_CACHE_DIR": "/somewhere", "HOME": str(tmp_path)}
    assert warmup.ensure_cache_dir(env) is None and env["NUMBA_CACHE_DIR"] == "/somewhere"
    # a writable package directory: numba's default (next to the source), nothing set
    env = {"HOME": str(tmp_path)}
    assert warmup.ensure_cache_dir(env) is None and "NUMBA_CACHE_DIR" not in env
    # not writable: the twin's per-user dir, XDG_CACHE_HOME first
    pkg_cache = cachedir.PACKAGE_DIR / "__pycache__"
    monkeypatch.setattr(cachedir, "_writable_dir", lambda p, real=cachedir._writable_dir: p != pkg_cache and real(p))
    env = {"HOME": str(tmp_path / "home"), "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    assert warmup.ensure_cache_dir(env) == str(tmp_path / "xdg" / "valvetrain_twin" / "numba")
    env = {"HOME": str(tmp_path / "home")}
    assert warmup.ensure_cache_dir(env) == str(tmp_path / "home" / ".cache" / "valvetrain_twin" / "numba")
    assert env["NUMBA_CACHE_DIR"] == str(tmp_path / "home" / ".cache" / "valvetrain_twin" / "numba")


# ----------------------------------------------------------------------------- read-only package

_PROBE = r"""
import json, os, sys
from pathlib import Path
pkg = Path(sys.argv[1])
try:   # the copy must be read-only for this process
    (pkg / "valvetrain_twin" / "dynamics" / "__pycache__").mkdir(exist_ok=True)
    (pkg / "valvetrain_twin" / "dynamics" / "__pycache__" / "probe").write_text("x")
    writable = True
except OSError:
    writable = False
from valvetrain_twin.dynamics import integrator, warmup
out = {"writable": writable, "file": integrator.__file__, "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR"),
       "cache_path": integrator.run_pieces.stats.cache_path}
if sys.argv[2] == "run":
    out.update(warmup.warm_up(models=("1dof",)))
    out["hits"] = sum(integrator.run_pieces.stats.cache_hits.values())
print(json.dumps(out))
"""


def _set_writable(root: Path, writable: bool) -> None:
    for p in [root, *root.rglob("*")]:
        if p.is_symlink():
            continue
        m = p.stat().st_mode
        p.chmod(m | stat.S_IWUSR if writable else m & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


@pytest.fixture(scope="module")
def readonly_copy(tmp_path_factory):
    """A read-only copy of the package (and its config, as in an install), and how to run Python
    against it: root ignores file modes, so as root the child runs without CAP_DAC_OVERRIDE."""
    base = tmp_path_factory.mktemp("ro")
    pkg = base / "pkg"
    shutil.copytree(REPO / "valvetrain_twin", pkg / "valvetrain_twin",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copytree(REPO / "config", pkg / "config")
    (base / "rohome").mkdir()
    for d in (pkg, base / "rohome"):
        _set_writable(d, False)
    prefix: list[str] = []
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if not setpriv:
            pytest.skip("running as root without setpriv: cannot make a copy read-only for a child")
        prefix = [setpriv, "--bounding-set=-dac_override,-fowner,-dac_read_search"]
    yield base, pkg, prefix
    for d in (pkg, base / "rohome"):
        _set_writable(d, True)


def _probe(readonly_copy, what: str, **env_over) -> dict:
    base, pkg, prefix = readonly_copy
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "PYTHONPATH", "HOME", "TMPDIR")}
    (base / "tmp").mkdir(exist_ok=True)
    env.update(PYTHONPATH=str(pkg), TMPDIR=str(base / "tmp"), **env_over)
    p = subprocess.run([*prefix, sys.executable, "-c", _PROBE, str(pkg), what], env=env, cwd=str(base),
                       capture_output=True, text=True, timeout=900)
    if p.returncode != 0 and prefix and "setpriv" in p.stderr:
        pytest.skip(f"setpriv cannot drop capabilities here: {p.stderr.strip()[-200:]}")
    assert p.returncode == 0, p.stderr[-3000:]
    r = json.loads(p.stdout.strip().splitlines()[-1])
    if r["writable"]:
        pytest.skip("the copy is still writable for the child (cannot test a read-only package here)")
    assert Path(r["file"]).is_relative_to(pkg), "the child must import the read-only copy"
    return r


def test_read_only_package_caches_in_a_per_user_dir_and_a_second_process_loads_it(readonly_copy):
    base, _, _ = readonly_copy
    home, xdg = base / "home", base / "xdg"
    home.mkdir(exist_ok=True)
    want = xdg / "valvetrain_twin" / "numba"
    first = _probe(readonly_copy, "run", HOME=str(home), XDG_CACHE_HOME=str(xdg))
    assert first["NUMBA_CACHE_DIR"] == str(want) and Path(first["cache_path"]).is_relative_to(want)
    assert first["compiled"] > 0 and first["loaded"] == 0, first          # cold: compiled here
    index = sorted(p.name for p in want.rglob("*.nbi"))
    assert any(n.startswith("integrator.run_pieces-") for n in index), index
    second = _probe(readonly_copy, "run", HOME=str(home), XDG_CACHE_HOME=str(xdg))
    assert second["compiled"] == 0 and second["loaded"] >= len(warmup.ENTRY_KERNELS) and second["hits"] >= 1, second
    print(f"read-only package: cold {first['seconds']:.1f} s ({first['compiled']} kernels compiled), "
          f"warm {second['seconds']:.2f} s ({second['loaded']} loaded)")


def test_read_only_package_and_home_fall_back_to_a_private_temp_dir(readonly_copy):
    """numba alone fails here at import ("cannot cache function ...: no locator available")."""
    base, _, _ = readonly_copy
    r = _probe(readonly_copy, "import", HOME=str(base / "rohome"))
    want = base / "tmp" / f"valvetrain_twin-{os.getuid()}" / "numba"
    assert r["NUMBA_CACHE_DIR"] == str(want) and Path(r["cache_path"]).is_relative_to(want)
    assert stat.S_IMODE((base / "tmp" / f"valvetrain_twin-{os.getuid()}").stat().st_mode) == 0o700


# ----------------------------------------------------------------------------- the demo's start-up

@pytest.mark.ros
def test_demo_waits_with_progress_and_names_the_process_not_up(tmp_path, ros_env, monkeypatch):
    """An extra process that never subscribes what it waits for: the demo reports what it waits for
    and gives up after the no-progress span, naming that process and its (empty) log."""
    from valvetrain_twin import demo
    from valvetrain_twin.errors import TwinError

    script = tmp_path / "silent.py"
    script.write_text("import time\nwhile True: time.sleep(0.05)\n")
    monkeypatch.setattr(demo, "EXTRA_PROCESSES", [lambda ctx: [demo.ProcessSpec(
        "silent", [sys.executable, str(script)], waits_for=("valvetrain/never",))]])
    monkeypatch.setattr(demo, "POST_RUN_HOOKS", [])
    monkeypatch.setattr(demo, "STARTUP_NO_PROGRESS_S", 4.0)
    monkeypatch.setattr(demo, "STARTUP_REPORT_S", 1.0)
    lines: list[str] = []
    with pytest.raises(TwinError) as ei:
        demo.run_demo(duration=2.0, out_dir=tmp_path / "run", domain_id=int(ros_env["ROS_DOMAIN_ID"]),
                      printer=lines.append, with_monitor=False)
    msg = str(ei.value)
    assert msg.startswith("demo: silent not up after") and "without progress" in msg, msg
    assert not any(ln.startswith("demo: nodes up") for ln in lines), "the crank must not start"
    assert "silent -> valvetrain/never" in msg and f"{tmp_path / 'run' / 'silent.log'} is empty" in msg, msg
    assert "sim_node" not in msg.splitlines()[0], "sim_node came up: it must not be named"
    assert any(ln.startswith("demo: dynamics kernels ") for ln in lines), lines
    assert any("waiting for subscribers: silent -> valvetrain/never" in ln for ln in lines), lines
