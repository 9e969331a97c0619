"""The training package's shape (issue 14): imports go one way, none hides in a function body
unless a heavy optional dependency needs it, and no file grows past a reader's screenful."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "reemc_train"
MAX_LINES = 450
# (file, imported module): imports in a function body, each for a reason said at the import
ALLOWED_LOCAL = {
    ("train.py", "reemc_train.backend_mjx"),  # MJX + Brax's trainer: only the GPU route
    ("run_folder.py", "matplotlib"),  # only where a picture is drawn
    ("run_folder.py", "matplotlib.pyplot"),
    ("evaluate/box_sweep.py", "matplotlib"),
    ("evaluate/box_sweep.py", "matplotlib.pyplot"),
}


def _modules() -> list[Path]:
    return sorted(p for p in PKG.rglob("*.py"))


def _imports(tree: ast.AST) -> list[tuple[ast.AST, str]]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.append((node, node.module))
    return out


def test_nothing_imports_the_training_cli() -> None:
    for p in _modules():
        for _, mod in _imports(ast.parse(p.read_text())):
            assert mod != "reemc_train.train", f"{p.relative_to(PKG)} imports the training CLI"


def test_imports_are_at_the_top_of_their_files() -> None:
    for p in _modules():
        tree = ast.parse(p.read_text())
        top = {id(n) for n in tree.body}
        for node, mod in _imports(tree):
            if id(node) in top:
                continue
            rel = p.relative_to(PKG).as_posix()
            assert (rel, mod) in ALLOWED_LOCAL, f"{rel}: `{mod}` imported inside a function"


def test_no_module_is_over_450_lines() -> None:
    for p in _modules():
        n = len(p.read_text().splitlines())
        assert n <= MAX_LINES, f"{p.relative_to(PKG)}: {n} lines"


def test_the_exporter_reads_a_run_without_a_physics_backend() -> None:
    """config and run folder are leaves: exporting a run loads neither MuJoCo's rollout nor a
    backend nor the CLI (a fresh interpreter, so earlier tests' imports do not count; Brax itself
    imports MJX)."""
    import subprocess
    import sys

    code = (
        "import sys, reemc_train.config, reemc_train.run_folder, reemc_train.export;"
        "bad = [m for m in ('mujoco.rollout', 'reemc_train.backend_mjx',"
        " 'reemc_train.backend_native', 'reemc_train.train') if m in sys.modules];"
        "print(bad); sys.exit(bool(bad))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
