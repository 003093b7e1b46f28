"""The layers of architecture.md, enforced: what each package may import."""

import ast
import subprocess
import sys

import pytest

FORBIDDEN = {
    # package: modules it must never pull in, directly or indirectly
    "fesapp.control": (
        "serial",
        "can",
        "canopen",
        "sqlalchemy",
        "textual",
        "matplotlib",
        "drivers",
        "protocols",
        "fesapp.store",
        "fesapp.session",
        "fesapp.tui",
    ),
    "protocols": ("serial", "can", "canopen", "fesapp", "drivers", "textual"),
    "drivers": ("fesapp", "textual", "sqlalchemy"),
    "fesapp.session": ("textual", "fesapp.tui"),
}


def imported_after(module: str) -> set[str]:
    code = (
        "import importlib, pkgutil, sys\n"
        f"pkg = importlib.import_module({module!r})\n"
        "for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.'):\n"
        "    importlib.import_module(m.name)\n"
        "print('\\n'.join(sorted(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_stay_in_their_layer(package):
    loaded = imported_after(package)
    bad = sorted(
        m
        for m in loaded
        for f in FORBIDDEN[package]
        if (m == f or m.startswith(f + ".")) and not m.startswith(package)
    )
    assert not bad, f"{package} imports {bad}"


def test_protocols_are_pure_codecs():
    """No IO, threads or clocks in protocols/: checked on the import statements themselves."""
    from pathlib import Path

    banned = {"threading", "time", "socket", "asyncio", "os", "select", "serial", "can"}
    for path in Path("protocols").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            hit = [n for n in names if n.split(".")[0] in banned]
            assert not hit, f"{path} imports {hit}"
