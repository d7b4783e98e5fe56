"""The package installs the ROS way and the README's commands are the ones CI runs.

`ros2 run valvetrain_twin <exe>` (ros2cli) is not available on a PyPI-only machine, so this test runs
a real ``colcon build`` (colcon-core + colcon-ros from PyPI) of a copy of the package and checks what
``ros2 run`` relies on: the ament index marker under ``share/ament_index/resource_index/packages``,
``share/valvetrain_twin`` (package.xml, config, launch) and executables under ``lib/valvetrain_twin``.
It then resolves and starts an executable the way ros2 run does (prefix from the ament index).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
EXECUTABLES = ("crank_publisher", "sim_node", "monitor_node", "recorder", "twin_node", "valvetrain-twin")


def _readme_commands():
    text = (REPO / "README.md").read_text()
    return re.findall(r"```bash\n(.*?)\n```", text, flags=re.S)


def test_ci_runs_the_readme_test_command():
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    ci_cmds = [ln for ln in ci if ln.strip() and not ln.lstrip().startswith("#")]
    readme = _readme_commands()
    test_cmd = [c for c in readme if "pytest" in c]
    assert test_cmd, "README has no test command"
    assert test_cmd[0].strip() in [c.strip() for c in ci_cmds], "the README's test command is not in .ci/run"
    demo_cmd = [c for c in readme if "valvetrain-twin demo" in c]
    assert demo_cmd, "README has no main-job command"
    for cmd in (test_cmd[0], demo_cmd[0]):  # both start from nothing but python3 and pip
        assert cmd.startswith("python3 -m venv .venv && .venv/bin/pip install")
        assert "-c constraints.txt" in cmd


def test_constraints_pin_every_direct_dependency():
    pins = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, ver = line.partition("==")
            assert ver, f"constraints.txt line {line!r} is not an exact pin"
            pins[name.split(";")[0].strip().lower().replace("_", "-")] = ver
    setup_text = (REPO / "setup.py").read_text()
    direct = re.findall(r'"([A-Za-z0-9_.-]+)(?:[<>=!~][^"]*)?"', setup_text.split("install_requires=")[1])
    names = {d.lower().replace("_", "-") for d in direct if re.match(r"^[a-z]", d, re.I)}
    names -= {"ros", "test"}
    missing = sorted(n for n in names if n not in pins and n.startswith(("ros-", "numpy", "scipy", "pyyaml",
                                                                       "matplotlib", "numba", "rosbags",
                                                                       "rerun", "psutil", "pytest", "mcap",
                                                                       "colcon", "catkin", "dask",
                                                                       "distributed", "xarray", "zarr", "optuna")))
    assert not missing, f"not pinned in constraints.txt: {missing}"


def test_package_xml_is_format3_with_exec_depends():
    catkin_pkg = pytest.importorskip("catkin_pkg.package")
    pkg = catkin_pkg.parse_package(str(REPO / "package.xml"))
    assert pkg.package_format == 3
    assert pkg.name == "valvetrain_twin"
    assert pkg.get_build_type() == "ament_python"
    execs = {d.name for d in pkg.exec_depends}
    for dep in ("rclpy", "std_msgs", "sensor_msgs", "diagnostic_msgs", "rosgraph_msgs", "python3-numpy",
                "python3-scipy", "python3-yaml"):
        assert dep in execs, f"package.xml lacks <exec_depend>{dep}</exec_depend>"
    assert {d.name for d in pkg.test_depends} >= {"python3-pytest"}


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory):
    colcon = Path(sys.executable).parent / "colcon"
    if not colcon.exists():
        pytest.skip("colcon not installed (the [test] extra installs it)")
    ws = tmp_path_factory.mktemp("ws")
    src = ws / "src" / "valvetrain_twin"
    ignore = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "out", "__pycache__",
                                    "*.egg-info", ".pytest_cache", "bags")
    shutil.copytree(REPO, src, ignore=ignore)
    (src / "bags").mkdir()
    env = dict(os.environ)
    env.pop("AMENT_PREFIX_PATH", None)
    proc = subprocess.run([str(colcon), "build"], cwd=ws, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"colcon build failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return ws / "install" / "valvetrain_twin"


def test_colcon_build_installs_what_ros2_run_needs(colcon_install):
    prefix = colcon_install
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / "valvetrain_twin"
    assert marker.is_file(), "ament index marker missing: ros2 run / ros2 pkg would not find the package"
    share = prefix / "share" / "valvetrain_twin"
    assert (share / "package.xml").is_file()
    assert (share / "launch" / "twin.launch.py").is_file() or not list((REPO / "launch").glob("*.py"))
    shipped = sorted(p.name for p in (REPO / "config").glob("*.yaml"))
    assert shipped, "no config files shipped"
    assert sorted(p.name for p in (share / "config").glob("*.yaml")) == shipped
    assert (share / "config" / "fastdds_profile.xml").is_file(), "the nodes' Fast DDS profile is not installed"
    studies = sorted(p.name for p in (REPO / "config" / "studies").glob("*.yaml"))
    assert studies and sorted(p.name for p in (share / "config" / "studies").glob("*.yaml")) == studies
    assert (share / "config" / "foxglove" / "valvetrain_twin.json").is_file(), "the Foxglove layout is not installed"
    site = next((prefix / "lib").glob("python3*/site-packages"))
    # twin_node --record starts its bag writer from the installed package (record/writer_proc.py)
    assert (site / "valvetrain_twin" / "record" / "writer_proc.py").is_file()
    for exe in EXECUTABLES:
        path = prefix / "lib" / "valvetrain_twin" / exe
        assert path.is_file(), f"{path} missing: `ros2 run valvetrain_twin {exe}` would fail"
        assert os.access(path, os.X_OK), f"{path} is not executable"


def test_installed_executable_resolves_like_ros2_run(colcon_install):
    """ros2 run: prefix = ament index lookup of the package, then <prefix>/lib/<pkg>/<exe>."""
    from importlib import import_module

    prefix = colcon_install
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = str(prefix)
    site = next((prefix / "lib").glob("python3*/site-packages"))
    # -S: skip site.py so that the source tree's editable-install hook (a .pth file) cannot shadow the
    # installed copy; the venv's site-packages (rclpy, numpy...) is put on PYTHONPATH after it instead.
    import sysconfig

    env["PYTHONPATH"] = os.pathsep.join([str(site), sysconfig.get_paths()["purelib"]])
    code = ("from ament_index_python.packages import get_package_prefix;"
            "import valvetrain_twin, sys;"
            "print(get_package_prefix('valvetrain_twin')); print(valvetrain_twin.__file__)")
    try:
        import_module("ament_index_python")
    except ImportError:
        pytest.skip("ament_index_python not installed")
    out = subprocess.run([sys.executable, "-S", "-c", code], env=env, cwd=str(prefix), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    found_prefix, module_file = out.stdout.split()
    assert Path(found_prefix) == prefix
    assert Path(module_file).is_relative_to(site), "the installed package, not the source tree, must be imported"
    exe = Path(found_prefix) / "lib" / "valvetrain_twin" / "valvetrain-twin"
    run = subprocess.run([sys.executable, "-S", str(exe), "--version"], env=env, cwd=str(prefix), capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert "valvetrain-twin" in run.stdout


def test_setup_requirements_are_valid_specifiers():
    """Every install_requires / extras entry parses as a PEP 508 requirement (a missing comma between two
    string literals concatenates them silently and only a fresh install notices)."""
    import ast

    from packaging.requirements import Requirement

    tree = ast.parse((REPO / "setup.py").read_text())
    lists = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg in ("install_requires", "extras_require"):
            lists[node.arg] = node.value
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "ROS_WHEELS" for t in node.targets):
            lists["ROS_WHEELS"] = node.value
    assert {"install_requires", "extras_require", "ROS_WHEELS"} <= set(lists)
    reqs = []
    for value in lists.values():
        for sub in ast.walk(value):
            if isinstance(sub, ast.Constant) and isinstance(sub.value, str) and sub.value not in ("ros", "test"):
                reqs.append(sub.value)
    assert len(reqs) >= 15
    for r in reqs:
        req = Requirement(r)  # raises InvalidRequirement on "a>=1b>=2"
        assert str(req.specifier) == "" or all(s.version[0].isdigit() for s in req.specifier), r


@pytest.mark.ros
def test_installed_sim_node_starts_from_the_colcon_prefix(colcon_install, ros_env):
    """`ros2 run valvetrain_twin sim_node` = exec <prefix>/lib/valvetrain_twin/sim_node: it must start from the
    installed copy, find its config in <prefix>/share/valvetrain_twin/config via the ament index, and stop
    cleanly on SIGINT."""
    import signal
    import sysconfig
    import time

    prefix = colcon_install
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = dict(ros_env)
    env["AMENT_PREFIX_PATH"] = str(prefix)
    env["PYTHONPATH"] = os.pathsep.join([str(site), sysconfig.get_paths()["purelib"]])
    exe = prefix / "lib" / "valvetrain_twin" / "sim_node"
    proc = subprocess.Popen([sys.executable, "-S", str(exe), "--ros-args", "--disable-external-lib-logs"],
                            env=env, cwd=str(prefix), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "loading the dynamics kernels" in line:
                # the installed copy compiles its own numba cache on a first start (15-45 s idle, minutes
                # on a loaded machine): the node says so, and the wait is for that progress, not a clock
                deadline = max(deadline, time.monotonic() + 900)
            if "spacing" in line and "config" in line:
                break
        started = "".join(lines)
        assert "exhaust valve" in started, started
        assert str(prefix / "share" / "valvetrain_twin" / "config" / "dmu_engine.yaml") in started, started
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, started + rest
        assert "Traceback" not in started + rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_readme_topic_table_is_the_contract():
    """Every topic of contract.TOPICS is a row of the README's topic table with its type (and no row
    names a topic the contract does not have, /clock apart)."""
    import re

    from valvetrain_twin.contract import TOPICS

    text = (REPO / "README.md").read_text()
    table = text[text.index("## Topic contract"):]
    table = table[:table.index("\n\n", table.index("| topic |"))]
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| `([^`]+)` \| `([^`]+)`", table, re.M)}
    for t in TOPICS:
        assert t.name in rows, f"topic {t.name} missing from the README's topic table"
        pkg, _, name = t.type.split("/")
        assert rows[t.name] == f"{pkg}/{name}", (t.name, rows[t.name], t.type)
    assert set(rows) - {t.name for t in TOPICS} == {"/clock"}, set(rows)
