"""The functional core imports no shell: sensors/, flight_modes/ and mpc/ never import
companion/ (or sim/, bench/), and sensors/config/ imports only the standard library."""

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CORE = ("sensors", "flight_modes", "mpc")
SHELL = ("companion", "sim", "bench")


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize(
    "path", [p for pkg in CORE for p in sorted((ROOT / pkg).rglob("*.py"))], ids=str
)
def test_the_core_imports_no_shell(path):
    assert not _imports(path) & set(SHELL)


@pytest.mark.parametrize("path", sorted((ROOT / "sensors" / "config").glob("*.py")), ids=str)
def test_the_config_package_imports_only_the_standard_library(path):
    outside = {n for n in _imports(path) if n not in sys.stdlib_module_names}
    assert outside <= {"sensors"}, outside
    project = [n for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.ImportFrom)]
    assert all(
        n.module.startswith("sensors.config") for n in project if n.module.startswith("sensors")
    )
