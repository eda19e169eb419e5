"""The house's rooms (docs/architecture.md): every import of hil/ and firmware_sim/, read with
`ast` (lazy imports inside functions too), runs down the room order, and none closes a circle."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 450


def modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the two packages."""
    out = {}
    for pkg in ("hil", "firmware_sim"):
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


def rooms() -> list[tuple[str, list[str]]]:
    """(room, module prefixes) from the `rooms` block of docs/architecture.md, bottom room first."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    block = re.search(r"```rooms\n(.*?)```", text, re.S)
    assert block, "docs/architecture.md has no ```rooms block"
    rows = [line.split() for line in block.group(1).splitlines() if line.strip()]
    return [(row[0], row[1:]) for row in reversed(rows)]   # the block draws the top room first


def room_of(module: str, order: list[tuple[str, list[str]]]) -> int:
    """Index (0 = bottom) of the room whose longest prefix names `module`."""
    best, index = -1, None
    for i, (_room, prefixes) in enumerate(order):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, index = len(p), i
    assert index is not None, f"{module}: in no room of docs/architecture.md"
    return index


def imports_of(module: str, path: Path, known: set[str]) -> set[str]:
    """The modules of ours that `module` imports anywhere in its file (the module itself left out)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in known else node.module
                     for a in node.names]
        else:
            continue
        out.update(n for n in names if n in known and n != module)
    return out


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    mods = modules()
    return {m: imports_of(m, f, set(mods)) for m, f in mods.items()}


def test_every_module_has_a_room_and_every_room_a_module(graph):
    order = rooms()
    used = {room_of(m, order) for m in graph}
    assert used == set(range(len(order))), \
        f"rooms without a module: {[order[i][0] for i in set(range(len(order))) - used]}"


def test_imports_run_down_the_room_order(graph):
    order = rooms()
    upward = [f"{m} ({order[room_of(m, order)][0]}) imports {t} ({order[room_of(t, order)][0]})"
              for m, targets in graph.items() for t in sorted(targets) if room_of(t, order) > room_of(m, order)]
    assert not upward, "imports from a higher room:\n" + "\n".join(upward)


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of `graph` with two modules or more: its circles."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle(graph):
    assert not circles(graph), f"import circles: {circles(graph)}"


def test_the_host_path_never_reaches_the_emulator(graph):
    """`hil tune` and `hil record` run where firmware_sim is not installed: nothing they import,
    however deep, is firmware_sim (DESIGN.md section 1)."""
    for start in ("hil.commands.tune", "hil.commands.record", "hil.record.replay", "hil.report.plots"):
        seen, todo = set(), [start]
        while todo:
            m = todo.pop()
            if m not in seen:
                seen.add(m)
                todo.extend(graph[m])
        assert not [m for m in seen if m.startswith("firmware_sim")], start


def test_no_module_over_the_line_limit():
    long = {m: n for m, f in modules().items() if (n := len(f.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_the_checks_see_a_breach():
    """The room rule and the circle finder fail on made-up breaches (so the tests above can fail)."""
    order = rooms()
    assert room_of("hil.models.bldc", order) < room_of("hil.tuner.catscg", order)
    assert room_of("hil.host.axis", order) < room_of("firmware_sim.drive", order)
    assert room_of("hil.objectives.dispatch", order) < room_of("hil.optim.de", order)
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []
