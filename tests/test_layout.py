"""The layout, read from the code: no world imports another world, the CLI dispatches through no
`if system == ...` chain, and no block of six or more lines is repeated between the two studies or
between the worlds. Known failures are strict xfails naming what must move: they flip to failures,
to be unmarked, when it lands (the world kit, sdcp.world, landed: the worlds' xfails are gone)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "sdcp"
BLOCK = 6  # lines


def worlds() -> dict[str, Path]:
    """Each world's package folder: sdcp/mountain_car, sdcp/pendulum, and any sdcp/worlds/NAME (sdcp/world,
    singular, is the kit every world is made of, not a world)."""
    found = {name: PKG / name for name in ("mountain_car", "pendulum") if (PKG / name).is_dir()}
    if (PKG / "worlds").is_dir():
        found.update({p.name: p for p in (PKG / "worlds").iterdir() if p.is_dir() and (p / "__init__.py").exists()})
    return found


def module_name(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(path: Path) -> set[str]:
    """Absolute names of every module `path` imports (relative imports resolved; names from a module too)."""
    package = module_name(path).split(".") if path.name == "__init__.py" else module_name(path).split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            mod = ".".join([*base, *([node.module] if node.module else [])])
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def world_package(world: Path) -> str:
    return module_name(world / "__init__.py")


@pytest.mark.parametrize("name", sorted(worlds()))
def test_no_world_imports_another_world(name: str) -> None:
    others = {world_package(p) for n, p in worlds().items() if n != name}
    bad = sorted(f"{module_name(f)} imports {m}" for f in sorted(worlds()[name].rglob("*.py")) for m in imported(f)
                 if any(m == o or m.startswith(o + ".") for o in others))
    assert not bad, "\n".join(bad)


def cli_modules() -> list[Path]:
    return sorted([PKG / "cli.py", *PKG.rglob("commands.py")])


def system_chains(path: Path) -> list[str]:
    """Comparisons of a name or attribute called *system* with a string: `if args.system == "pendulum"`."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Compare):
            continue
        sides = [node.left, *node.comparators]
        named = any("system" in (s.attr if isinstance(s, ast.Attribute) else s.id if isinstance(s, ast.Name) else "").lower() for s in sides)
        literal = any(isinstance(s, ast.Constant) and isinstance(s.value, str) or
                      isinstance(s, (ast.Tuple, ast.List, ast.Set)) and s.elts and all(isinstance(e, ast.Constant) and isinstance(e.value, str) for e in s.elts)
                      for s in sides)
        if named and literal:
            out.append(f"{path.relative_to(PKG.parent)}:{node.lineno}: {ast.unparse(node)}")
    return out


KNOWN_CHAINS: dict[str, str] = {}


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.xfail(strict=True, reason=KNOWN_CHAINS[str(p.relative_to(PKG.parent))]))
                                  if str(p.relative_to(PKG.parent)) in KNOWN_CHAINS else p for p in cli_modules()],
                         ids=lambda p: str(p.relative_to(PKG.parent)))
def test_cli_has_no_system_chains(path: Path) -> None:
    chains = system_chains(path)
    assert not chains, "\n".join(chains)


def code_lines(path: Path) -> list[tuple[int, str]]:
    """(line number, stripped text) of the lines that carry code or docs: not blank, not only a comment,
    a bracket or a docstring's quotes, not an import (every module starts with much the same ones)."""
    out = []
    for i, line in enumerate(path.read_text().splitlines(), 1):
        text = line.strip()
        if text.strip("()[]{},:\"") and not text.startswith(("#", "import ", "from ")):
            out.append((i, text))
    return out


def repeated_blocks(a: Path, b: Path, root: Path = PKG.parent) -> list[str]:
    """Every run of BLOCK or more consecutive code lines of `a` that also appears, in order, in `b`."""
    la, lb = code_lines(a), code_lines(b)
    windows = {tuple(t for _, t in lb[i:i + BLOCK]) for i in range(len(lb) - BLOCK + 1)}
    hits = [la[i][0] for i in range(len(la) - BLOCK + 1) if tuple(t for _, t in la[i:i + BLOCK]) in windows]
    return [f"{a.relative_to(root)}:{n} also in {b.relative_to(root)}" for n in hits]


def test_the_block_finder_finds_a_copy(tmp_path: Path) -> None:
    body = "\n".join(f"x{i} = f({i})" for i in range(BLOCK))
    (tmp_path / "a.py").write_text(f"import os\n{body}\n")
    (tmp_path / "b.py").write_text(f"y = 1\n\n{body}\n# end\n")
    (tmp_path / "c.py").write_text("\n".join(f"x{i} = f({i})" for i in range(BLOCK - 1)) + "\n")
    assert repeated_blocks(tmp_path / "a.py", tmp_path / "b.py", tmp_path) == ["a.py:2 also in b.py"]
    assert repeated_blocks(tmp_path / "a.py", tmp_path / "c.py", tmp_path) == []


STUDIES = [PKG / "experiments" / "study.py", PKG / "experiments" / "reproduce.py", PKG / "experiments" / "pendulum_study.py",
           PKG / "arch" / "perception.py"]  # the one pipeline, its two configurations and the ARCH-COMP perception study


def study_pairs() -> list[tuple[Path, Path]]:
    assert all(p.exists() for p in STUDIES), [str(p) for p in STUDIES if not p.exists()]  # never compare nothing
    return [(a, b) for i, a in enumerate(STUDIES) for b in STUDIES[i + 1:]]


def world_pairs() -> list[tuple[Path, Path]]:
    ws = sorted(worlds().values())
    return [(f, g) for i, a in enumerate(ws) for b in ws[i + 1:] for f in sorted(a.rglob("*.py")) for g in sorted(b.rglob("*.py"))]


def test_no_block_repeated_between_the_studies() -> None:
    hits = [h for a, b in study_pairs() for h in repeated_blocks(a, b)]
    assert not hits, "\n".join(hits)


def test_no_block_repeated_between_the_worlds() -> None:
    hits = [h for a, b in world_pairs() for h in repeated_blocks(a, b)]
    assert not hits, "\n".join(hits)
