"""The arrows of core's import graph run one way (docs/DESIGN.md, "Layout"):
body → ingest / formats → knowledge → solve → evaluation → commands → cli; retarget needs only
body; the foundation (checks, errors, outputs, parallel, presets) imports no sub-package; nothing
imports pose_from_video.

Read from the sources with ``ast`` (function-level imports included), so it also holds for
imports that run only on some paths.
"""

import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[2] / "core"

FOUNDATION = {"checks", "errors", "outputs", "parallel", "presets"}
"""Top-level modules of core that every sub-package may import."""

ALLOWED: dict[str, set[str]] = {
    "foundation": set(),
    "body": set(),
    "ingest": {"body"},
    "formats": {"body"},
    "knowledge": {"body", "ingest", "formats"},
    "detect": {"body", "formats"},
    "solve": {"body", "ingest", "formats", "knowledge", "detect"},
    "retarget": {"body"},
    "tracking": {"body", "formats", "knowledge", "solve"},
    "quadruped": {"body", "ingest", "formats", "knowledge", "solve", "retarget"},
    "evaluation": {
        "body",
        "ingest",
        "formats",
        "knowledge",
        "solve",
        "retarget",
        "tracking",
        "quadruped",
        "detect",
    },
    "commands": {
        "body",
        "ingest",
        "formats",
        "knowledge",
        "solve",
        "retarget",
        "tracking",
        "evaluation",
        "quadruped",
        "detect",
    },
    "cli": {"commands"},
    "__main__": {"cli"},
}
"""Sub-package → the other sub-packages it may import (itself and the foundation always)."""


def _module_name(path: Path) -> str:
    parts = path.relative_to(CORE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _group(module: str) -> str:
    """The layer of a ``core...`` module name: its sub-package, 'foundation', 'cli', ..."""
    parts = module.split(".")
    if len(parts) == 1:
        return "core"
    return "foundation" if parts[1] in FOUNDATION else parts[1]


def imported_modules(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``source`` of module ``module``."""
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if node.module is None:  # from . import a, b: each name is a module
                found += [(node.lineno, f"{target}.{alias.name}") for alias in node.names]
            else:
                found.append((node.lineno, target))
    return found


def violations(source: str, module: str, is_package: bool) -> list[str]:
    """One line per import of ``module`` that breaks the layering."""
    own = _group(module)
    bad = []
    for line, target in imported_modules(source, module, is_package):
        top = target.split(".")[0]
        if top == "pose_from_video" or top == "bpy":
            bad.append(f"{module}:{line} imports {target}")
            continue
        if top != "core" or own == "core":
            continue
        other = _group(target)
        if other in (own, "foundation", "core") and not (own == "foundation" and other != own):
            continue
        if other not in ALLOWED.get(own, set()):
            bad.append(f"{module}:{line} ({own}) imports {target} ({other})")
    return bad


def test_the_checker_catches_an_upward_arrow_and_the_blender_layer():
    src = "from ..solve.video import solve_motion\nfrom pose_from_video import bridge\n"
    assert violations(src, "core.knowledge.retrieval", False) == [
        "core.knowledge.retrieval:1 (knowledge) imports core.solve.video (solve)",
        "core.knowledge.retrieval:2 imports pose_from_video",
    ]
    inside = "def f():\n    from ..evaluation import metrics\n"
    assert violations(inside, "core.solve.image", False) == [
        "core.solve.image:2 (solve) imports core.evaluation (evaluation)"
    ]
    assert violations("from .body import skeleton\n", "core.errors", False) == [
        "core.errors:1 (foundation) imports core.body (body)"
    ]
    assert violations("from ..body import quaternion as quat\n", "core.ingest.bvh", False) == []


def test_core_imports_run_one_way():
    modules = sorted(p for p in CORE.rglob("*.py") if "__pycache__" not in p.parts)
    assert len(modules) > 30, f"expected core's modules under {CORE}, got {len(modules)}"
    groups = {_group(_module_name(p)) for p in modules}
    assert groups - {"core"} <= set(ALLOWED), f"a sub-package with no rule: {groups}"
    bad = []
    for path in modules:
        bad += violations(
            path.read_text(encoding="utf-8"), _module_name(path), path.name == "__init__.py"
        )
    assert not bad, "imports against the layering:\n" + "\n".join(bad)
