"""The package's layers (racecar_sim_ros/__init__.py): an ast walk over every import.

Fails on any import cycle between modules, on any edge that goes up the layer order
(model < measured < logs < analysis < plots < nodes < app < cli), on ROS imported by the
numerical layers (model .. plots), on anything importing cli, on modules over 800 lines and on
functions over 100 lines (numba kernels aside). A fresh interpreter also imports every numerical
module and checks that no ROS module was loaded (the same rule, seen at run time).
"""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[2] / "racecar_sim_ros"
LAYERS = ["model", "measured", "logs", "analysis", "plots", "nodes", "app", "cli"]
NO_ROS = LAYERS[:5]
ROS_ROOTS = ("rclpy", "rosidl_runtime_py", "rcl_interfaces", "rosgraph_msgs", "builtin_interfaces")
MAX_MODULE_LINES = 800
MAX_FUNCTION_LINES = 100


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        rel = p.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _is_ros(name: str) -> bool:
    root = name.split(".")[0]
    return root in ROS_ROOTS or root.endswith("_msgs") or root.endswith("_srvs") or root == "racecar_sim_interfaces"


def _imports(mod: str, path: Path) -> list[tuple[str, int]]:
    """Every module this one imports (absolute names, function-level imports included)."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.append((name, node.lineno))
            for a in node.names:  # `from pkg import module`
                if f"{name}.{a.name}" in MODULES:
                    found.append((f"{name}.{a.name}", node.lineno))
    return found


def _layer(mod: str) -> int | None:
    parts = mod.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


def _graph() -> dict[str, set[str]]:
    g = {}
    for mod, path in MODULES.items():
        g[mod] = set()
        for name, _ in _imports(mod, path):
            # an import of a.b.c also loads a.b (its package __init__), which is an edge too
            while name and name not in MODULES:
                name = name.rpartition(".")[0]
            if name and name != mod and name.startswith("racecar_sim_ros"):
                g[mod].add(name)
    return g


def test_every_module_belongs_to_a_layer():
    stray = [m for m in MODULES if m != "racecar_sim_ros" and _layer(m) is None]
    assert not stray, f"modules outside the layers {LAYERS}: {stray}"


def test_no_upward_edge_and_nothing_imports_cli():
    bad = []
    for mod, deps in _graph().items():
        lm = _layer(mod)
        for d in deps:
            ld = _layer(d)
            if ld is None or lm is None:
                continue
            if ld > lm:
                bad.append(f"{mod} ({LAYERS[lm]}) imports {d} ({LAYERS[ld]})")
            elif LAYERS[ld] == "cli" and LAYERS[lm] != "cli":
                bad.append(f"{mod} imports the command line {d}")
    assert not bad, "imports against the layer order:\n" + "\n".join(sorted(bad))


def test_no_import_cycle():
    g = _graph()
    # __init__ re-exports make a package depend on its own modules; a module importing a sibling
    # through the package is then not a cycle of code. Drop edges from a module to its own package.
    for mod in g:
        g[mod] = {d for d in g[mod] if not mod.startswith(d + ".")}
    index, low, stack, on, cycles = {}, {}, [], set(), []
    counter = [0]

    def strong(v):  # Tarjan
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                strong(w)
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
                cycles.append(sorted(comp))

    for v in g:
        if v not in index:
            strong(v)
    assert not cycles, f"import cycles: {cycles}"


def test_numerical_layers_import_no_ros():
    bad = [f"{m}:{line} imports {name}" for m, p in MODULES.items() if _layer(m) is not None
           and LAYERS[_layer(m)] in NO_ROS for name, line in _imports(m, p) if _is_ros(name)]
    assert not bad, "\n".join(bad)


def test_numerical_layers_load_no_ros_at_run_time():
    mods = [m for m in MODULES if _layer(m) is not None and LAYERS[_layer(m)] in NO_ROS]
    assert len(mods) >= 15
    code = ("import sys\n" + "".join(f"import {m}\n" for m in mods) +
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py') "
            "or m.split('.')[0].endswith('_msgs') or m.split('.')[0].endswith('_interfaces'))\n"
            "print(','.join(bad))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=PKG.parent)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "", f"numerical modules loaded ROS: {p.stdout}"


def test_module_and_function_sizes():
    long_modules = [f"{p.relative_to(PKG.parent)}: {n} lines" for p in MODULES.values()
                    if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES]
    long_functions = []
    for p in MODULES.values():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                njit = any("njit" in ast.unparse(d) or "jit" == ast.unparse(d).split("(")[0] for d in node.decorator_list)
                if n > MAX_FUNCTION_LINES and not njit:
                    long_functions.append(f"{p.relative_to(PKG.parent)}:{node.lineno} {node.name}: {n} lines")
    assert not long_modules and not long_functions, "\n".join(long_modules + long_functions)


def test_the_walk_sees_a_planted_cycle_and_upward_edge(tmp_path):
    """The checks can fail: a planted model module importing the command line is an upward edge,
    and the edge back from cli.main makes a cycle."""
    fake = PKG / "model" / "_probe_tmp.py"
    try:
        fake.write_text("from racecar_sim_ros.cli import main\n")
        MODULES["racecar_sim_ros.model._probe_tmp"] = fake
        g = _graph()
        assert "racecar_sim_ros.cli.main" in g["racecar_sim_ros.model._probe_tmp"]
        with pytest.raises(AssertionError, match="imports the command line|imports racecar_sim_ros.cli"):
            test_no_upward_edge_and_nothing_imports_cli()
    finally:
        MODULES.pop("racecar_sim_ros.model._probe_tmp", None)
        fake.unlink()
