"""The library's layers: nothing below the commands imports them.

``safe_skills.cli`` (with ``__main__``) starts the commands, the commands (``safe_skills/commands/``) call the
library; envs, algorithms, runners, evaluation, skills, tasks, models and the top-level helpers never import a
command or the CLI, at module level or inside a function.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "safe_skills"
UPPER = ("safe_skills.commands", "safe_skills.cli")
"""Modules only the entry points may import."""
ENTRY_POINTS = ("commands", "cli.py", "__main__.py")
"""What may import them: the commands themselves and the entry points above them."""


def _module_name(path: Path, source_root: Path) -> str:
    parts = list(path.relative_to(source_root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path, source_root: Path = PACKAGE.parent) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file at ``path`` (a module under ``source_root``);
    ``from X import y`` counts as both ``X`` and ``X.y`` (``y`` may be a module), relative imports are resolved
    against the file's package, and ``importlib.import_module("...")`` of a literal name counts too."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    name = _module_name(path, source_root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            found.append((node.lineno, base))
            found += [(node.lineno, f"{base}.{alias.name}") for alias in node.names]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module":
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                found.append((node.lineno, node.args[0].value))
    return found


def _reaches_up(module: str) -> bool:
    return any(module == upper or module.startswith(upper + ".") for upper in UPPER)


def test_no_module_below_the_commands_imports_a_command_or_the_cli():
    below = [p for p in sorted(PACKAGE.rglob("*.py")) if p.relative_to(PACKAGE).parts[0] not in ENTRY_POINTS]
    assert len(below) > 40, f"found only {len(below)} modules under {PACKAGE}"
    offences = [f"{path.relative_to(PACKAGE.parent)}:{line} imports {module}"
                for path in below for line, module in imported_modules(path) if _reaches_up(module)]
    assert not offences, "imports that run back up to the commands or the CLI:\n" + "\n".join(offences)


def test_the_import_parser_sees_every_kind_of_import(tmp_path):
    """The check above can fail: each way of writing an import of a command is found."""
    fake = tmp_path / "safe_skills" / "evaluation"
    fake.mkdir(parents=True)
    module = fake / "probe.py"
    module.write_text(
        "import safe_skills.commands.common\n"
        "from safe_skills.commands import report\n"
        "from safe_skills import cli\n"
        "def late():\n"
        "    from ..commands.common import make_env\n"
        "    import importlib\n"
        "    importlib.import_module('safe_skills.commands.train')\n"
        "from safe_skills.envs.factory import make_env\n")
    found = imported_modules(module, source_root=tmp_path)
    upward = sorted({line for line, name in found if _reaches_up(name)})
    assert upward == [1, 2, 3, 5, 7], found
    assert (8, "safe_skills.envs.factory") in found and not _reaches_up("safe_skills.envs.factory")
