"""The package's shape: no function (or method, nested ones too) longer than 100 lines, counted
from its `def` line to its last line, docstring and comments included; docs/reference/layout.md
names every file of the package, one line each."""

from __future__ import annotations

import ast
from pathlib import Path

import vorl_trl

ROOT = Path(vorl_trl.__file__).resolve().parent
MAX_LINES = 100
LAYOUT = Path(__file__).resolve().parents[1] / "docs" / "reference" / "layout.md"


def long_functions(root: Path = ROOT, limit: int = MAX_LINES) -> dict[str, int]:
    """"module.qualname" -> lines, of every function in the .py files below `root` longer than
    `limit` lines (module names relative to `root`, qualname with its classes and outer
    functions: "env.world.World.step")."""
    found: dict[str, int] = {}
    for path in sorted(root.rglob("*.py")):
        module = ".".join(path.relative_to(root).with_suffix("").parts)
        _visit(ast.parse(path.read_text(), str(path)), f"{module}.", limit, found)
    return found


def _visit(node: ast.AST, prefix: str, limit: int, found: dict[str, int]) -> None:
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
            lines = child.end_lineno - child.lineno + 1
            if lines > limit:
                found[prefix + child.name] = lines
            _visit(child, f"{prefix}{child.name}.", limit, found)
        elif isinstance(child, ast.ClassDef):
            _visit(child, f"{prefix}{child.name}.", limit, found)
        else:
            _visit(child, prefix, limit, found)


def test_no_function_over_100_lines():
    found = long_functions()
    assert not found, f"functions over {MAX_LINES} lines (split them into named helpers): {found}"


def test_long_functions__finds_functions_methods_and_nested_ones(tmp_path):
    body = "".join(f"    x{i} = {i}\n" for i in range(100))  # def line + 100 = 101 lines
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mod.py").write_text(
        f"def long():\n{body}\n"
        f"def short():\n    return 1\n\n"
        f"class C:\n    @staticmethod\n    def method():\n{body.replace('    ', '        ')}\n"
        f"def outer():\n    def inner():\n{body.replace('    ', '        ')}\n    return inner\n"
    )  # fmt: skip
    found = long_functions(tmp_path)
    assert found == {"sub.mod.long": 101, "sub.mod.C.method": 101, "sub.mod.outer": 104,
                     "sub.mod.outer.inner": 101}  # fmt: skip
    assert long_functions(tmp_path, limit=101) == {"sub.mod.outer": 104}


def package_files(root: Path = ROOT) -> list[str]:
    """Every file below `root` as "vorl_trl/<path>", caches (__pycache__, dot files) and links
    left out."""
    return sorted(
        "/".join(("vorl_trl", *path.relative_to(root).parts))
        for path in root.rglob("*")
        if path.is_file() and not path.is_symlink()
        and not any(part == "__pycache__" or part.startswith(".") for part in path.relative_to(root).parts)
    )  # fmt: skip


def layout_entries(text: str) -> list[str]:
    """The file names of docs/reference/layout.md: the first word of each line that starts with
    vorl_trl/."""
    return [line.split()[0] for line in text.splitlines() if line.startswith("vorl_trl/")]


def test_layout__names_every_file_of_the_package_once():
    listed = layout_entries(LAYOUT.read_text())
    twice = sorted({name for name in listed if listed.count(name) > 1})
    files = package_files()
    missing, gone = sorted(set(files) - set(listed)), sorted(set(listed) - set(files))
    assert not (twice or missing or gone), f"docs/reference/layout.md: listed twice {twice}, not listed {missing}, no such file {gone}"
