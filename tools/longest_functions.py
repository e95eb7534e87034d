"""The longest functions of a package (ast-based): name, file, line count.

    python tools/longest_functions.py [--rev REV] [-n 15] [PACKAGE_OR_FILE ...]

Without ``--rev`` the working tree is read; with it, the files of that git revision
(``git ls-tree`` / ``git show``), so a before/after comparison needs no checkout. A function's
line count spans its ``def`` (decorators excluded) to its last line; nested functions and
methods count on their own too.
"""

from __future__ import annotations

import argparse
import ast
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def sources(packages: list[str], rev: str | None) -> Iterator[tuple[str, str]]:
    """(path, text) of every ``.py`` file under ``packages`` (at ``rev``, or on disk)."""
    if rev is None:
        for pkg in packages:
            root = REPO / pkg
            paths = [root] if root.is_file() else sorted(root.rglob("*.py"))
            for path in paths:
                yield str(path.relative_to(REPO)), path.read_text()
        return
    listing = subprocess.run(
        ["git", "ls-tree", "-r", "--name-only", rev, "--", *packages],
        cwd=REPO, check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    for name in listing.split():
        if name.endswith(".py"):
            text = subprocess.run(
                ["git", "show", f"{rev}:{name}"],
                cwd=REPO, check=True, capture_output=True, text=True,
            ).stdout  # fmt: skip
            yield name, text


def functions(path: str, text: str) -> Iterator[tuple[int, str, str, int]]:
    """(line count, qualified name, file, first line) of every function in one file."""
    tree = ast.parse(text, filename=path)

    def walk(node: ast.AST, prefix: str) -> Iterator[tuple[int, str, str, int]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                name = f"{prefix}{child.name}"
                end = child.end_lineno or child.lineno
                yield end - child.lineno + 1, name, path, child.lineno
                yield from walk(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                yield from walk(child, f"{prefix}{child.name}.")

    yield from walk(tree, "")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("packages", nargs="*", default=["ecu"])
    p.add_argument("--rev", default=None, help="a git revision (default: the working tree)")
    p.add_argument("-n", type=int, default=15, help="how many (default: %(default)s)")
    args = p.parse_args(argv)
    found = [f for path, text in sources(args.packages, args.rev) for f in functions(path, text)]
    found.sort(key=lambda f: (-f[0], f[2], f[3]))
    for lines, name, path, line in found[: args.n]:
        print(f"{lines:4d}  {name}  {path}:{line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
