"""The shape of the source tree: no import circles, small simulator modules, no ``hasattr`` probes.

The import graph is read from the source text (every ``import`` statement, at module level or
inside a function), one node per file; ``from . import name`` points at the module ``name`` when
there is one, else at the package.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "slung"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _file_of(name: str) -> Path | None:
    base = SRC.joinpath(*name.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def import_graph() -> dict[str, set[str]]:
    """module -> the slung modules it imports."""
    graph: dict[str, set[str]] = {}
    for path in sorted(PKG.rglob("*.py")):
        name = _module_name(path)
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        out: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - node.level + 1]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [f"{mod}.{a.name}" if _file_of(f"{mod}.{a.name}") else mod for a in node.names]
            else:
                continue
            for t in targets:
                while t and _file_of(t) is None:
                    t = t.rpartition(".")[0]
                if t.startswith("slung") and t != name:
                    out.add(t)
        graph[name] = out
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
                found.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_checker_finds_a_circle():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles():
    """Package faces (``__init__``) re-export their modules; a module that imports its own
    package's face while the face imports it is a circle too."""
    assert circles(import_graph()) == []


def test_no_simulator_module_over_400_lines():
    sizes = {p.name: len(p.read_text().splitlines()) for p in (PKG / "sim").glob("*.py")}
    assert sizes and max(sizes.values()) <= 400, sizes


def test_no_hasattr_probes_in_the_simulator_and_the_controllers():
    p = subprocess.run(["grep", "-rn", "hasattr", str(PKG / "sim"), str(PKG / "control")],
                       capture_output=True, text=True)
    assert p.stdout == "", p.stdout


def test_import_slung_starts_no_jax_backend_and_sets_no_option():
    code = ("import os, sys; before = os.environ.get('XLA_FLAGS'); import slung, jax; "
            "from slung import _jaxsetup as j; "
            "print(os.environ.get('XLA_FLAGS') == before, jax.config.jax_enable_x64, j._backend_started())")
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("JAX_ENABLE_X64",)}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert p.stdout.split() == ["True", "False", "False"], p.stderr[-2000:]


def test_slung_sweep_is_the_package_and_runs_a_sweep_when_called():
    import slung
    import slung.sweep._sweep as S

    assert slung.sweep.__name__ == "slung.sweep" and slung.sweep.program_groups is not None
    assert callable(slung.sweep) and slung.sweep.sweep is S.sweep


def test_one_writer_replaces_files_in_place():
    """Every file that slung rewrites in place goes through ``_output.replace_file``: no other
    module calls ``os.replace`` or ``os.rename`` (``_output`` itself commits staged outputs)."""
    src = Path(__file__).resolve().parents[1] / "src" / "slung"
    offenders = []
    for path in src.rglob("*.py"):
        if path.name == "_output.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and node.attr in {"replace", "rename"}
                    and isinstance(node.value, ast.Name) and node.value.id == "os"):
                offenders.append(f"{path.relative_to(src)}:{node.lineno}")
    assert not offenders, offenders


def test_replace_file_keeps_the_old_file_when_the_writer_fails(tmp_path):
    from slung import _output

    target = tmp_path / "part.parquet"
    target.write_bytes(b"old")

    def broken(tmp):
        tmp.write_bytes(b"half")
        raise OSError("disk full")

    try:
        _output.replace_file(target, broken)
    except OSError as e:
        assert "disk full" in str(e)
    else:
        raise AssertionError("the writer's error was swallowed")
    assert target.read_bytes() == b"old"
    assert _output.stale_temporaries(tmp_path) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["part.parquet"]
    _output.write_bytes(target, b"new")
    assert target.read_bytes() == b"new" and len(list(tmp_path.iterdir())) == 1
    # a killed writer leaves a hidden temporary, which is found by name
    (tmp_path / f"{_output.TMP_PREFIX}part.parquet.123.abcdef").write_bytes(b"x")
    assert [p.name for p in _output.stale_temporaries(tmp_path)] == [f"{_output.TMP_PREFIX}part.parquet.123.abcdef"]


def test_each_concept_has_one_name():
    """No two public classes in slung share a name (a configuration section is ``...Config``, the
    certificate's closed loop a ``TeamModel``, a sweep's planned trial a ``SampledTrial``)."""
    src = Path(__file__).resolve().parents[1] / "src" / "slung"
    seen: dict[str, list[str]] = {}
    for path in sorted(src.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                seen.setdefault(node.name, []).append(f"{path.relative_to(src)}:{node.lineno}")
    twice = {k: v for k, v in seen.items() if len(v) > 1}
    assert not twice, twice
    assert {"Team", "Gains", "Trial", "TeamConfig", "GainsConfig", "TeamModel", "SampledTrial"} <= set(seen)
