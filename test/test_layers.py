"""The layers of valvetrain_twin hold: the ROS-free part imports no ROS, imports go one way, no cycles.

Layer order (docs/architecture.md; issue 12 "Layers that do not hold")::

    shared     errors, units  <-  config, contract  <-  schema          (used by every layer)
    core       cam -> dynamics -> monitor -> analysis      studies (cam, dynamics)   camshaft (cam, dynamics)
    storage    record (bags; rerun_log, the Rerun view, still lives here and reads cam/monitor)
    bench      bench data: import / compare / calibrate (reads files, writes bags, runs model + analysis)
    edge cores crank_params, crank_profile, crank_input, live_sim, startup, vt_params, sim_config (ROS-free parts of nodes)
    ROS        ros/ (the nodes; the only package that imports rclpy / *_msgs at module level)
    apps       demo (an rclpy client, lazily), demo_hooks (its recorder/Rerun plug-in)
    CLI        commands/ -> cli

A package may import the packages named in ``ALLOWED`` (and itself); nothing else. The scan is static
(``ast``) and sees every import statement of a file, also those inside functions, ``if`` and ``try``
blocks (a lazy import is still a dependency). Each ROS-free module is also imported in a fresh
interpreter in which ``import rclpy`` (and the message packages) fail.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.code_metrics import measure, module_name, scan_imports

PKG = Path(__file__).resolve().parent.parent / "valvetrain_twin"

SHARED = {"errors", "config", "units", "contract", "schema", "memory"}
CORE = {"cam", "dynamics", "monitor", "analysis", "studies", "camshaft"}
EDGE_CORES = {"crank_params", "crank_profile", "crank_input", "live_sim", "live_camshaft", "startup", "vt_params",
              "sim_config"}
BELOW_ROS = SHARED | CORE | EDGE_CORES | {"record", "bench"}

# what each package may import (besides itself). DESIGN: the shared modules form their own small order
# (errors, units and memory import nothing; config and contract only errors; schema the mechanism over config).
ALLOWED: dict[str, set[str]] = {
    # shared
    "errors": set(),
    "units": set(),
    "memory": set(),
    "config": {"errors"},
    "contract": {"errors"},
    "schema": {"config", "errors"},
    # core: cam -> dynamics -> monitor -> analysis
    "cam": SHARED,
    "dynamics": SHARED | {"cam"},
    "monitor": SHARED | {"cam", "dynamics"},
    # analysis may read bags through record (record must not import analysis)
    "analysis": SHARED | {"cam", "dynamics", "monitor", "record"},
    "studies": SHARED | {"cam", "dynamics"},
    # the whole camshaft: every lobe's valvetrain (dynamics) on the torsional chain of the shaft
    "camshaft": SHARED | {"cam", "dynamics"},
    # storage: bag.py; rerun_log.py (presentation, to move beside the analysis) draws the cam lift and the
    # monitor's events: drop cam and monitor here when it has moved
    "record": SHARED | {"cam", "monitor"},
    # bench data: reads files, writes bags (record), runs the model and the analysis
    "bench": SHARED | {"cam", "dynamics", "monitor", "analysis", "record"},
    # ROS-free pieces of the nodes
    "crank_params": SHARED,
    "crank_profile": SHARED | {"crank_params"},
    "crank_input": SHARED,
    "live_sim": SHARED | {"crank_input", "dynamics"},
    # sim_node's camshaft mode: the camshaft with the Stepper interface LiveSim drives
    "live_camshaft": SHARED | {"camshaft", "dynamics", "sim_config"},
    "startup": SHARED,
    # sim_node's typed parameters (schema -> ROS descriptors; rcl_interfaces only inside descriptor()) and
    # its configuration precedence / block batching
    "vt_params": SHARED | {"cam", "dynamics"},
    "sim_config": SHARED | {"dynamics", "vt_params"},
    # the nodes: anything ROS-free below them, never the apps or the CLI
    "ros": BELOW_ROS,
    # the demo orchestration (an rclpy client) and its recorder / Rerun plug-in
    "demo": BELOW_ROS | {"ros"},
    "demo_hooks": BELOW_ROS | {"demo"},
    # the CLI: each command may use any layer; commands import cli's shared argument helpers
    "commands": BELOW_ROS | {"ros", "demo", "demo_hooks", "cli"},
    "cli": {"errors", "commands"},
}
ROS_PACKAGES = {"ros"}   # import rclpy at module level; everything else must import without it

#: module-level import cycles inside one package, known and left for later (studies: lazy imports between
#: study, evaluate, optimize and designs; the dynamics cycles through warmup are gone since the cache-dir
#: set-up the kernel modules import before numba lives in dynamics/cachedir.py). A new cycle fails test_no_new_module_cycles; remove an
#: entry when its cycle is gone. (The dynamics package __init__ is out of it since its kernels load lazily.)
KNOWN_MODULE_CYCLES: list[set[str]] = [
    {"valvetrain_twin.studies.designs", "valvetrain_twin.studies.evaluate", "valvetrain_twin.studies.optimize",
     "valvetrain_twin.studies.study"},
]


def _packages() -> list[str]:
    """Every sub-package and top-level module of valvetrain_twin (what the table must cover)."""
    out = {p.name for p in PKG.iterdir() if p.is_dir() and any(p.glob("*.py"))}
    out |= {p.stem for p in PKG.glob("*.py") if p.stem != "__init__"}
    return sorted(out)


def _files(package: str) -> list[Path]:
    d = PKG / package
    if d.is_dir():
        return sorted(d.glob("*.py"))
    return [PKG / f"{package}.py"] if (PKG / f"{package}.py").exists() else []


def _package_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _imports(path: Path) -> set[tuple[str, int]]:
    """(imported package, line) of each in-package import of ``path``, wherever it sits in the file."""
    modules = {module_name(p, PKG) for p in PKG.rglob("*.py")}
    found, _ = scan_imports(path, PKG, modules)
    return {(_package_of(t), line) for t, line, _ in found if t != "valvetrain_twin"}


def test_every_package_is_in_the_table():
    assert set(_packages()) == set(ALLOWED), "add the new package to ALLOWED (and its place in the docstring)"
    for pkg in ("cam", "dynamics", "monitor", "analysis", "record", "bench", "studies", "ros", "commands",
                "demo", "config"):
        assert pkg in ALLOWED


def test_every_package_directory_is_a_regular_package():
    """setup.py ships find_packages(): a folder of modules without __init__.py would be left out of an install."""
    missing = [p.name for p in PKG.iterdir() if p.is_dir() and any(p.glob("*.py")) and not (p / "__init__.py").exists()]
    assert not missing, f"no __init__.py (not shipped by find_packages): {missing}"


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_go_one_way(package):
    bad = []
    for path in _files(package):
        for target, line in sorted(_imports(path)):
            if target != package and target not in ALLOWED[package]:
                bad.append(f"{path.relative_to(PKG.parent)}:{line} imports {target}")
    assert not bad, "against the layer order:\n" + "\n".join(bad)


def test_no_import_cycles_between_packages():
    m = measure(PKG)
    assert m["package_cycles"] == [], f"packages importing each other (directly or round about): {m['package_cycles']}"


def test_no_new_module_cycles():
    cycles = [set(c) for c in measure(PKG)["module_cycles"]]
    new = [sorted(c) for c in cycles if c not in KNOWN_MODULE_CYCLES]
    assert not new, f"modules importing each other: {new}"


def test_import_scanner_sees_imports_inside_functions(tmp_path):
    """The static check must see lazy imports too (else a function-level upward import would pass)."""
    pkg = tmp_path / "valvetrain_twin"
    (pkg / "record").mkdir(parents=True)
    (pkg / "analysis").mkdir()
    for p in (pkg, pkg / "record", pkg / "analysis"):
        (p / "__init__.py").write_text("")
    (pkg / "analysis" / "report.py").write_text("X = 1\n")
    (pkg / "demo.py").write_text("Y = 1\n")
    (pkg / "errors.py").write_text("class E(Exception):\n    pass\n")
    src = pkg / "record" / "hooks.py"
    src.write_text(
        "from ..errors import E\n"
        "def f():\n"
        "    from ..analysis.report import X\n"
        "    return X\n"
        "class C:\n"
        "    def g(self):\n"
        "        if True:\n"
        "            try:\n"
        "                import valvetrain_twin.demo\n"
        "            except ImportError:\n"
        "                pass\n"
        "    h = lambda self: __import__('os')\n"
    )
    modules = {module_name(p, pkg) for p in pkg.rglob("*.py")}
    found, counts = scan_imports(src, pkg, modules)
    got = {(t, line, inside) for t, line, inside in found}
    assert got == {("valvetrain_twin.errors", 1, False), ("valvetrain_twin.analysis.report", 3, True),
                   ("valvetrain_twin.demo", 9, True)}
    assert counts == {"top": 1, "function": 2}
    # and on the real tree: commands import their layers inside run() (kept lazy for a fast --help)
    real, _ = scan_imports(PKG / "commands" / "sweep.py", PKG, {module_name(p, PKG) for p in PKG.rglob("*.py")})
    assert any(inside and _package_of(t) == "dynamics" for t, _, inside in real)


def _import_without_ros(modules: list[str]):
    code = (
        "import sys\n"
        "for m in ('rclpy', 'std_msgs', 'sensor_msgs', 'diagnostic_msgs', 'rosgraph_msgs'):\n"
        "    sys.modules[m] = None  # any import of these raises ImportError\n"
        "import importlib\n"
        f"for m in {modules!r}:\n"
        "    importlib.import_module(m)\n"
        "print('ok', len(sys.modules))\n"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          cwd=str(PKG.parent))


ROS_FREE_GROUPS = {
    **{p: [module_name(f, PKG) for f in _files(p) if f.stem != "__init__"]
       for p in sorted(CORE | {"record", "bench", "commands"})},
    "top-level modules": sorted(f"valvetrain_twin.{p}" for p in ALLOWED if (PKG / f"{p}.py").exists()),
}


@pytest.mark.parametrize("group", sorted(ROS_FREE_GROUPS))
def test_ros_free_modules_import_without_ros(group):
    """Everything outside ros/ imports without rclpy (demo and the CLI import it lazily, when run)."""
    mods = ROS_FREE_GROUPS[group]
    assert mods, f"{group} has no modules"
    out = _import_without_ros(mods)
    assert out.returncode == 0, f"{group} needs ROS or fails to import:\n{out.stderr[-2000:]}"
    assert out.stdout.startswith("ok")


def test_the_ros_free_groups_cover_every_package_but_ros():
    covered = {_package_of(m) for mods in ROS_FREE_GROUPS.values() for m in mods}
    assert covered == set(ALLOWED) - ROS_PACKAGES
