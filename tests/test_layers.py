"""The layers depend one way (README, "Layers"): every import of a package names only packages
below it, the scripts import packages (not each other, no ``sys.path`` edits), and the lower
layers import without the libraries of the upper ones."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: package -> the project packages it may import
ALLOWED = {
    "solver": set(),
    "models": {"solver"},
    "calibration": {"solver", "models"},
    "cannula_env": {"solver", "models"},
    "workbench": {"solver", "models", "calibration", "cannula_env"},
}
PROJECT = set(ALLOWED)


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, top-level module) of every absolute import in a file."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name.split(".")[0]) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module.split(".")[0]))
    return out


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_packages_import_only_lower_layers(package):
    bad = [f"{f.relative_to(ROOT)}:{line} imports {mod}"
           for f in sorted((ROOT / package).rglob("*.py"))
           for line, mod in _imports(f)
           if mod in PROJECT and mod != package and mod not in ALLOWED[package]]
    assert not bad, bad


def test_scripts_import_packages_not_each_other():
    scripts = sorted((ROOT / "scripts").glob("*.py"))
    names = {f.stem for f in scripts}
    bad = []
    for f in scripts:
        text = f.read_text()
        bad += [f"{f.name}:{line} imports the script {mod}" for line, mod in _imports(f)
                if mod in names]
        bad += [f"{f.name} edits sys.path" for _ in [0] if "sys.path" in text]
    assert not bad, bad


def test_lower_layers_import_without_the_upper_libraries():
    """solver and calibration without MuJoCo, models without Gymnasium, nothing below the
    scripts' layer with matplotlib or stable-baselines3 (a fresh interpreter; the blocked
    modules raise ImportError when imported)."""
    code = (
        "import sys\n"
        "for m in ('matplotlib', 'stable_baselines3', 'gymnasium', 'mujoco'):\n"
        "    sys.modules[m] = None\n"
        "import solver, calibration\n"
        "del sys.modules['mujoco']\n"
        "import models\n"
        "del sys.modules['gymnasium']\n"
        "import cannula_env\n"
        "print('ok')\n")
    env_path = str(ROOT)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=ROOT, env={"PYTHONPATH": env_path,
                                                      "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]
