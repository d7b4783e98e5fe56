"""Defaults that keep the twin to itself (issue 6 §4).

* DDS: the demo's children (and the demo process itself) run with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
  no ROS_STATIC_PEERS / ROS_LOCALHOST_ONLY inherited, ROS_DOMAIN_ID = --domain-id or a random one in
  1..100; the tests' ``ros_env`` fixture does the same and every test module that starts ROS uses it.
* Files: each command run with cwd = a fresh folder and HOME = a fresh folder writes only its chosen
  output; HOME may receive only the caches named in ALLOWED_HOME (matplotlib's font cache), the repo
  nothing but numba's JIT cache (``__pycache__/*.nbi|*.nbc`` next to the sources).
* Network: every command runs (1) with a ``sitecustomize`` that blocks and logs any Python socket
  connect/sendto/getaddrinfo to a non-loopback address, and (2) when strace is available, under
  ``strace -f`` of connect/sendto/sendmsg/sendmmsg (native code too: DDS, Rerun, numba), and no
  destination other than 127.0.0.0/8 or ::1 may appear. The whole demo (DDS, recorder, Rerun file,
  analysis) is run under both, on a fixed domain id whose DDS ports (7400 + 250·id) are checked.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DMU = REPO / "config" / "dmu_engine.yaml"
#: what a run may leave in a fresh HOME: matplotlib's font cache and its (empty) config folder
ALLOWED_HOME = ("/.cache/matplotlib", "/.config/matplotlib")
#: what a run may leave in the repo: numba's cache of compiled functions (cache=True)
ALLOWED_REPO = re.compile(r"(^|/)__pycache__/[^/]+\.(nbi|nbc|pyc)$")
STRACE = shutil.which("strace")

GUARD = textwrap.dedent('''
    """Test guard (test_isolation.py): block and log every non-loopback network use from Python."""
    import os, socket
    _LOG = os.environ.get("VT_NET_LOG", "")

    def _local(host):
        return isinstance(host, str) and (host in ("", "localhost", "::1") or host.startswith("127.")
                                          or host.startswith("::ffff:127."))

    def _deny(what, addr):
        with open(_LOG, "a") as f:
            f.write(f"{os.getpid()} {what} {addr!r}\\n")
        raise OSError(f"network use blocked by test_isolation: {what} {addr!r}")

    def _wrap(name):
        orig = getattr(socket.socket, name)
        def f(self, *a):
            addr = a[-1] if name == "sendto" else a[0]
            if self.family in (socket.AF_INET, socket.AF_INET6) and isinstance(addr, tuple) and not _local(addr[0]):
                _deny(name, addr)
            return orig(self, *a)
        setattr(socket.socket, name, f)

    if _LOG:
        for _n in ("connect", "connect_ex", "sendto"):
            _wrap(_n)
        _gai = socket.getaddrinfo
        def getaddrinfo(host, *a, **k):
            h = host.decode() if isinstance(host, bytes) else host
            if h is not None and not _local(h):
                _deny("getaddrinfo", h)
            return _gai(host, *a, **k)
        socket.getaddrinfo = getaddrinfo
''')


# ------------------------------------------------------------------------------------------ helpers
def _snapshot(root: Path, skip=(".git", ".venv", ".pytest_cache")) -> set[str]:
    out = set()
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d not in skip]
        rel = os.path.relpath(dirpath, root)
        for f in filenames:
            out.add(os.path.normpath(os.path.join(rel, f)))
    return out


def _sandbox(tmp_path: Path) -> dict:
    home, work, guard = tmp_path / "home", tmp_path / "work", tmp_path / "guard"
    for d in (home, work, guard):
        d.mkdir()
    (guard / "sitecustomize.py").write_text(GUARD)
    env = dict(os.environ)
    for k in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "MPLCONFIGDIR", "ROS_LOG_DIR", "ROS_HOME",
              "NUMBA_CACHE_DIR"):
        env.pop(k, None)
    env.update(HOME=str(home), VT_NET_LOG=str(tmp_path / "net.log"),
               PYTHONPATH=os.pathsep.join([str(guard), env.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    return {"home": home, "work": work, "env": env, "netlog": tmp_path / "net.log", "strace": tmp_path / "strace"}


_ADDR = re.compile(r'inet_addr\("([0-9.]+)"\)|inet_pton\(AF_INET6, "([^"]+)"\)')


def _foreign_destinations(strace_prefix: Path) -> list[str]:
    """Non-loopback destinations in the strace logs (one file per process: -ff)."""
    bad = []
    for f in strace_prefix.parent.glob(strace_prefix.name + "*"):
        for line in f.read_text(errors="replace").splitlines():
            for v4, v6 in _ADDR.findall(line):
                a = v4 or v6
                if not (a.startswith("127.") or a == "::1" or a.startswith("::ffff:127.")):
                    bad.append(line.strip()[:200])
    return bad


def _run(sb: dict, args: list, timeout=300, use_strace=True) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "valvetrain_twin.cli", *map(str, args)]
    if use_strace and STRACE:
        cmd = [STRACE, "-f", "-ff", "-qq", "--seccomp-bpf", "-e", "trace=connect,sendto,sendmsg,sendmmsg",
               "-o", str(sb["strace"]), *cmd]
    return subprocess.run(cmd, cwd=sb["work"], env=sb["env"], capture_output=True, text=True, timeout=timeout)


def _check_isolated(sb: dict, r, repo_before: set[str], outputs: list[str]) -> None:
    assert r.returncode == 0, f"exit {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    # network
    assert not sb["netlog"].exists(), f"Python network use: {sb['netlog'].read_text()}"
    if STRACE:
        assert not _foreign_destinations(sb["strace"]), _foreign_destinations(sb["strace"])[:10]
    # files: the cwd holds only the chosen outputs
    left = sorted(p.name for p in sb["work"].iterdir())
    assert left == sorted(outputs), f"cwd holds {left}, expected only {sorted(outputs)}"
    home = sorted("/" + str(p.relative_to(sb["home"])) for p in sb["home"].rglob("*"))
    stray = [p for p in home if not any(p == a or p.startswith(a + "/") or a.startswith(p + "/") for a in ALLOWED_HOME)]
    assert not stray, f"written to HOME: {stray}"
    new = sorted(p for p in _snapshot(REPO) - repo_before
                 if not ALLOWED_REPO.search(p) and not p.endswith((".py", ".md")) and not p.startswith(("test/", "docs/")))
    assert not new, f"written into the repo: {new}"


def _bag(path: Path) -> Path:
    from benchmarks._synthetic_bags import twin_messages, write_synthetic_bag

    write_synthetic_bag(path, twin_messages(rpm_start=1800, duration=0.5))
    return path


# ----------------------------------------------------------------------------------- guard works
def test_the_network_guard_blocks_and_logs(tmp_path):
    """Positive control: the guard and the strace parser do see a connection attempt to the outside."""
    sb = _sandbox(tmp_path)
    code = ("import socket\ntry:\n    socket.create_connection(('192.0.2.1', 9), timeout=0.5)\nexcept OSError as e:\n"
            "    print('blocked', e)\n")
    r = subprocess.run([sys.executable, "-c", code], env=sb["env"], capture_output=True, text=True, timeout=30)
    assert "blocked" in r.stdout and "192.0.2.1" in sb["netlog"].read_text()
    if STRACE:
        env = {k: v for k, v in sb["env"].items() if k != "VT_NET_LOG"}
        subprocess.run([STRACE, "-f", "-ff", "-qq", "-e", "trace=connect", "-o", str(sb["strace"]), sys.executable,
                        "-c", code], env=env, capture_output=True, timeout=30)
        assert any("192.0.2.1" in x for x in _foreign_destinations(sb["strace"]))


# ------------------------------------------------------------------------ commands: files, network
def _commands(tmp_path: Path):
    bag = tmp_path / "in_bag"
    yield "profile", ["profile", "--config", DMU, "--event", "exhaust", "--plot", "p.png"], ["p.png"]
    yield "figures", ["figures", "--out", "out"], ["out"]
    yield "simulate", ["simulate", "--config", DMU, "--rpm", "1800", "--csv", "out.csv", "--plot", "out.png"], \
        ["out.csv", "out.png"]
    yield "sweep", ["sweep", "--config", DMU, "--rpm-from", "1500", "--rpm-to", "1700", "--rpm-step", "100",
                    "--plot", "sweep.png"], ["sweep.png"]
    yield "float-speed", ["float-speed", "--config", DMU, "--rpm-from", "2400", "--rpm-to", "2600",
                          "--rpm-step", "100", "--resolution", "50", "--processes", "1"], []
    yield "analyze", ["analyze", _bag(bag), "--out", "out"], ["out"]
    yield "repair", ["record", "--repair", _bag(tmp_path / "cut_bag"), "--out", "fixed"], ["fixed"]
    yield "explore", ["explore", _study(tmp_path / "study.yaml"), "--out", "r.zarr", "--workers", "1", "--csv", "r.csv",
                      "--plots", "plots"], ["r.zarr", "r.csv", "plots"]


def _study(path: Path) -> Path:
    """A tiny design study (2 designs + the base, 1dof, 3 speeds) for explore on a local Dask cluster."""
    path.write_text(f"config: {DMU}\nmodel: 1dof\nspeeds: [2100, 2300, 2500]\nbatch_size: 1\n"
                    "design: {type: latin-hypercube, samples: 2, seed: 1}\n"
                    "factors: {rate: {path: valvetrains.exhaust.springs.0.rate_n_per_mm, range: [26, 32]}}\n")
    return path


@pytest.mark.parametrize("name", ["profile", "figures", "simulate", "sweep", "float-speed", "analyze", "repair",
                                  "explore"])
def test_command_keeps_to_its_output(name, tmp_path):
    sb = _sandbox(tmp_path)
    _, args, outputs = next(c for c in _commands(tmp_path) if c[0] == name)
    if name == "analyze":
        assert (tmp_path / "in_bag").exists()
    before = _snapshot(REPO)
    r = _run(sb, args)
    _check_isolated(sb, r, before, outputs)


# ------------------------------------------------------------------------------------- DDS, demo
class _Stop(Exception):
    pass


def _demo_context(monkeypatch, tmp_path, domain_id):
    """run_demo up to the point where its processes would start: the context (env) it would use."""
    from valvetrain_twin import demo

    seen = {}

    def hook(ctx):
        seen["ctx"] = ctx
        from valvetrain_twin import demo_hooks

        seen["recorder"] = demo_hooks._recorder_process(ctx) if demo_hooks._installed.get("record") else []
        seen["specs"] = [demo.node_spec("sim_node", "sim_node", ctx.params_file)]
        raise _Stop

    monkeypatch.setattr(demo, "EXTRA_PROCESSES", [hook])
    with pytest.raises(_Stop):
        demo.run_demo(duration=2.0, out_dir=tmp_path / "run", domain_id=domain_id, printer=lambda s: None)
    return seen


def test_demo_environment_is_localhost_only_with_the_given_domain(monkeypatch, tmp_path):
    from valvetrain_twin import demo_hooks

    demo_hooks._installed.update(record=True, rerun="off", analyze=True, compression="zstd")
    # a hostile environment: another domain, static peers abroad, the old localhost switch
    monkeypatch.setenv("ROS_DOMAIN_ID", "5")
    monkeypatch.setenv("ROS_STATIC_PEERS", "192.0.2.10;192.0.2.11")
    monkeypatch.setenv("ROS_LOCALHOST_ONLY", "0")
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    monkeypatch.delenv("ROS_LOG_DIR", raising=False)
    seen = _demo_context(monkeypatch, tmp_path, 37)
    env = seen["ctx"].env
    assert env["ROS_DOMAIN_ID"] == "37" and seen["ctx"].domain_id == 37
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_STATIC_PEERS" not in env and "ROS_LOCALHOST_ONLY" not in env
    assert Path(env["ROS_LOG_DIR"]).resolve().is_relative_to((tmp_path / "run").resolve())
    # no child overrides the isolation (the child env is {**ctx.env, **spec.env})
    for spec in seen["specs"] + seen["recorder"]:
        assert not any(k.startswith(("ROS_", "RMW_", "FASTRTPS", "FASTDDS", "CYCLONEDDS")) for k in spec.env), spec
    # this process is left as it was
    assert os.environ["ROS_DOMAIN_ID"] == "5" and os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    # default: a random domain in 1..100 (not the inherited one, most of the time)
    ids = {_demo_context(monkeypatch, tmp_path / f"r{i}", None)["ctx"].domain_id for i in range(6)}
    assert all(1 <= i <= 100 for i in ids) and len(ids) >= 2


def test_tests_use_an_isolated_dds(ros_env):
    assert ros_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 1 <= int(ros_env["ROS_DOMAIN_ID"]) <= 100 and "ROS_LOCALHOST_ONLY" not in ros_env
    assert os.environ["ROS_DOMAIN_ID"] == ros_env["ROS_DOMAIN_ID"]  # in-process rclpy too
    starts_ros = re.compile(r"rclpy\.init|\bspawn\(|valvetrain_twin\.ros\.|recorder_node\.main|replay_node\.main")
    offenders = []
    for f in sorted((REPO / "test").glob("test_*.py")):
        text = f.read_text()
        if f.name != Path(__file__).name and starts_ros.search(text) and "ros_env" not in text:
            offenders.append(f.name)
    assert not offenders, f"test modules that start ROS without the isolated ros_env fixture: {offenders}"


@pytest.mark.ros
def test_demo_run_keeps_to_itself(tmp_path):
    """The whole twin (crank, sim, monitor, recorder, analysis, demo.rrd) on domain 57: only loopback
    traffic, DDS ports of domain 57, files only in --out (ROS logs included), HOME only caches."""
    pytest.importorskip("rclpy")
    sb = _sandbox(tmp_path)
    sb["env"].pop("ROS_DOMAIN_ID", None)
    before = _snapshot(REPO)
    r = _run(sb, ["demo", "--duration", "2", "--domain-id", "57", "--out", "run"], timeout=240)
    _check_isolated(sb, r, before, ["run"])
    run = sb["work"] / "run"
    assert (run / "summary.json").exists() and (run / "ros_log").is_dir()
    assert "demo: domain 57" in r.stdout
    if STRACE:
        ports = set()
        for f in tmp_path.glob("strace*"):
            ports.update(int(p) for p in re.findall(r"sin_port=htons\((\d+)\)", f.read_text(errors="replace")))
        dds = {p for p in ports if 7400 <= p < 7400 + 250 * 102}  # domains 0..101, below the ephemeral ports
        assert dds and all(7400 + 250 * 57 <= p < 7400 + 250 * 58 for p in dds), sorted(dds)[:20]
