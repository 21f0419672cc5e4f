"""The layering of docs/architecture.md, checked on the sources.

Every ``import`` is read with :mod:`ast`, those inside functions included: a lazy import
is still a dependency. The rules: ``control`` imports nothing of ours; ``drivers`` only
``control``; ``sim_backend`` only ``control``, the hardware-neutral interfaces, the
register table and the host's scheduling requests of ``drivers``; nothing outside
``daemon`` imports ``daemon``; and there is no import cycle between modules.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("control", "drivers", "sim_backend", "daemon")
#: What each package may import of ours, besides itself (prefixes of module names).
ALLOWED = {
    "control": (),
    "drivers": ("foveate.control",),
    "sim_backend": (
        "foveate.control",
        "foveate.drivers.interfaces",
        "foveate.drivers.control_tables",
        "foveate.drivers.scheduling",
    ),
    "daemon": ("foveate.control", "foveate.drivers", "foveate.sim_backend"),
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(["foveate", *parts])


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[_module_name(path)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Our modules imported by ``name``, anywhere in the file (TYPE_CHECKING aside)."""
    tree = ast.parse(path.read_text(), str(path))
    type_only: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            type_only.update(id(n) for b in node.body for n in ast.walk(b))
    found: set[str] = set()
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(tree):
        if id(node) in type_only:
            continue
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".")
                anchor = anchor if is_pkg else anchor[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            subs = [f"{base}.{a.name}" for a in node.names]
            # ``from package import module`` depends on the module, not on the package
            targets = subs if any(s in MODULES for s in subs) else [base, *subs]
        else:
            continue
        for t in targets:
            if t.startswith("foveate."):
                # the longest prefix that is one of our modules
                parts = t.split(".")
                for k in range(len(parts), 1, -1):
                    cand = ".".join(parts[:k])
                    if cand in MODULES:
                        if cand != name:
                            found.add(cand)
                        break
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_the_tree_is_read() -> None:
    assert "foveate.daemon.core.loop" in MODULES and "foveate.control.pan_tilt" in MODULES
    assert "foveate.control.kinematics" in GRAPH["foveate.daemon.core.loop"]


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_point_inward(package: str) -> None:
    own = f"foveate.{package}"
    bad = []
    for name, deps in GRAPH.items():
        if not (name == own or name.startswith(own + ".")):
            continue
        for dep in deps:
            if dep == own or dep.startswith(own + "."):
                continue
            if not any(dep == a or dep.startswith(a + ".") for a in ALLOWED[package]):
                bad.append(f"{name} imports {dep}")
    assert not bad, "\n".join(sorted(bad))


#: Inside ``daemon/``: what each subpackage may import of the others.
DAEMON_ALLOWED = {
    "core": (),
    "config": ("core",),
    "io": ("config", "core"),
    "app": ("config", "core", "io"),
    "bench": ("app", "config", "core", "io"),
    "dashboard": ("config", "io"),
    "cli": ("app", "bench", "config", "core", "dashboard", "io"),
}


def test_daemon_subpackages_import_inward() -> None:
    bad = []
    for name, deps in GRAPH.items():
        parts = name.split(".")
        if parts[:2] != ["foveate", "daemon"] or len(parts) < 4:
            continue
        sub = parts[2]
        for dep in deps:
            d = dep.split(".")
            inner = d[:2] == ["foveate", "daemon"] and len(d) > 2 and d[2] != sub
            if inner and d[2] not in DAEMON_ALLOWED[sub]:
                bad.append(f"{name} imports {dep}")
    assert not bad, "\n".join(sorted(bad))


def test_no_import_cycles() -> None:
    state: dict[str, int] = {}  # 1 = on the stack, 2 = done
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for d in sorted(GRAPH[n]):
            if state.get(d) == 1:
                cycles.append([*stack[stack.index(d) :], d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[n] = 2

    for n in sorted(GRAPH):
        if n not in state:
            visit(n)
    # A package's __init__ importing its own submodule is no cycle of ours to fear, but
    # the packages here keep their __init__ files free of imports anyway.
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def test_exception_names_are_unique_and_rooted() -> None:
    seen: dict[str, str] = {}
    dupes, unrooted = [], []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ClassDef):
                continue
            bases = [ast.unparse(b) for b in node.bases]
            if not any(b.endswith(("Error", "Exception")) for b in bases) and not (
                node.name.endswith("Error")
            ):
                continue
            if node.name in seen:
                dupes.append(f"{node.name}: {seen[node.name]} and {name}")
            seen[node.name] = name
            if node.name != "FoveateError" and not any(
                b == "FoveateError" or b in seen or b.endswith("Error") and b in _ours()
                for b in bases
            ):
                unrooted.append(f"{name}.{node.name}({', '.join(bases)})")
    assert not dupes, "\n".join(dupes)
    assert not unrooted, "\n".join(unrooted)


def _ours() -> set[str]:
    names = set()
    for path in MODULES.values():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and node.name.endswith("Error"):
                names.add(node.name)
    return names


def test_every_exception_is_a_foveate_error_and_a_builtin() -> None:
    import importlib

    from foveate.control.errors import FoveateError

    missing = []
    for name in MODULES:
        if name.endswith("__main__"):
            continue
        mod = importlib.import_module(name)
        for obj in vars(mod).values():
            if (
                isinstance(obj, type)
                and issubclass(obj, BaseException)
                and obj.__module__ == name
                and obj is not FoveateError
            ):
                builtin = [b for b in obj.__mro__ if b.__module__ == "builtins" and b is not object]
                if not issubclass(obj, FoveateError) or builtin[0] in (Exception, BaseException):
                    missing.append(f"{name}.{obj.__name__}")
    assert not missing, "\n".join(missing)
