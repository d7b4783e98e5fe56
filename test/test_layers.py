"""The core is free of ROS and imports go one way (DESIGN.md: cam -> dynamics -> monitor -> analysis).

Each core module is imported in a fresh interpreter in which ``import rclpy`` (and the message
packages) fail, so a stray ROS import anywhere in the core fails this test. The import direction is
checked statically from each module's own import statements.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "valvetrain_twin"
CORE = ("cam", "dynamics", "monitor", "analysis", "bench", "studies")
# what each layer may import from the package (besides its own modules and the shared edge modules)
SHARED = {"errors", "config", "units", "contract", "schema"}
ALLOWED = {
    "cam": set(),
    "dynamics": {"cam"},
    "monitor": {"cam", "dynamics"},
    "analysis": {"cam", "dynamics", "monitor", "record"},
    # bench data (import / compare / calibrate): reads files, writes bags, runs the model and the analysis
    "bench": {"cam", "dynamics", "monitor", "analysis", "record"},
    "studies": {"cam", "dynamics"},
}


def _modules(layer):
    return sorted(f"valvetrain_twin.{layer}." + p.stem for p in (PKG / layer).glob("*.py") if p.stem != "__init__")


@pytest.mark.parametrize("layer", CORE)
def test_core_layer_imports_without_ros(layer):
    mods = _modules(layer)
    assert mods, f"layer {layer} has no modules"
    code = (
        "import sys\n"
        "for m in ('rclpy', 'std_msgs', 'sensor_msgs', 'diagnostic_msgs', 'rosgraph_msgs'):\n"
        "    sys.modules[m] = None  # any import of these raises ImportError\n"
        "import importlib\n"
        f"for m in {mods!r}:\n"
        "    importlib.import_module(m)\n"
        "print('ok', len(sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=str(PKG.parent))
    assert out.returncode == 0, f"{layer} needs ROS or fails to import:\n{out.stderr[-2000:]}"
    assert out.stdout.startswith("ok")


def _package_imports(path: Path):
    tree = ast.parse(path.read_text())
    layer = path.parent.name
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.startswith("valvetrain_twin."):
                found.add(node.module.split(".")[1])
            elif node.level == 2 and node.module:
                found.add(node.module.split(".")[0])
            elif node.level == 2 and not node.module:
                found.update(a.name for a in node.names)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("valvetrain_twin."):
                    found.add(a.name.split(".")[1])
    return found - {layer}


@pytest.mark.parametrize("layer", CORE)
def test_imports_go_one_way(layer):
    for path in (PKG / layer).glob("*.py"):
        bad = _package_imports(path) - SHARED - ALLOWED[layer]
        assert not bad, f"{path.relative_to(PKG.parent)} imports {sorted(bad)}: against the layer order"


def test_import_scanner_sees_cross_layer_imports():
    """The static check above must actually see imports (else it would pass on anything)."""
    found = set()
    for path in (PKG / "dynamics").glob("*.py"):
        found |= _package_imports(path)
    assert "cam" in found and "errors" in found


@pytest.mark.parametrize("module", ["crank_input", "live_sim"])
def test_edge_cores_import_without_ros(module):
    """sim_node's guard and live simulation are ROS-free (tested offline, run over bags)."""
    code = (
        "import sys\n"
        "for m in ('rclpy', 'std_msgs', 'sensor_msgs', 'diagnostic_msgs', 'rosgraph_msgs'):\n"
        "    sys.modules[m] = None\n"
        f"import valvetrain_twin.{module}\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=str(PKG.parent))
    assert out.returncode == 0 and out.stdout.startswith("ok"), out.stderr[-2000:]


def test_the_shared_schema_module_imports_no_layer():
    """valvetrain_twin/schema.py is shared by every layer (the mechanism; the tables live in cam/ and
    dynamics/): it may import only the other shared modules."""
    tree = ast.parse((PKG / "schema.py").read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
            found.add(node.module.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("valvetrain_twin."):
            found.add(node.module.split(".")[1])
    assert found and found <= SHARED - {"schema"}, f"schema.py imports {sorted(found - SHARED)}"
