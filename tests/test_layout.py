"""The house's layout rules that import-linter does not check (README "Where things are"): no module of
``server/``, ``web/`` or ``controller/`` over ``MAX_MODULE_LINES`` lines, and no private name (``_x``) imported from
another module of the project. The import contracts themselves run in ``make lint`` (``lint-imports``)."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: The size at which a module is split by concern (ARCHITECTURE.md, style rule 12).
MAX_MODULE_LINES = 300
SIZED = ("server", "web", "controller")
FIRST_PARTY = ("controller", "hardware", "server", "web")


def _modules(*folders: str) -> list[Path]:
    return sorted(p for f in folders for p in (REPO / f).rglob("*.py"))


def test_no_module_is_over_the_size_limit() -> None:
    sizes = {str(p.relative_to(REPO)): len(p.read_text().splitlines()) for p in _modules(*SIZED)}
    over = {path: n for path, n in sizes.items() if n > MAX_MODULE_LINES}
    assert len(sizes) > 100, sizes  # the walk found the project
    assert not over, f"modules over {MAX_MODULE_LINES} lines (split them by concern): {over}"


def private_imports(source: str) -> list[str]:
    """``module.name`` of every private name imported from a first-party module in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in FIRST_PARTY:
            found += [f"{node.module}.{a.name}" for a in node.names if a.name.startswith("_")]
    return found


def test_no_private_name_is_imported_across_modules() -> None:
    found = {str(p.relative_to(REPO)): private_imports(p.read_text()) for p in _modules(*FIRST_PARTY)}
    assert not {k: v for k, v in found.items() if v}


def test_the_private_import_check_sees_one() -> None:
    assert private_imports("from server.console.schemas import Body, _vec3\nfrom os import _exit\n") == [
        "server.console.schemas._vec3"
    ]
