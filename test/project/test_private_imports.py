"""Private names stay in their module: an ast walk over the package, test/, bench/ and scripts/.

A name with a leading underscore is one module's own. Another module that imports it (``from
racecar_sim_ros.x import _name``, multi-line and relative imports included) or reaches it through
an imported module (``x._name``) ties itself to code that may change without notice. Such a name
is made public where it is a shared rule, or the code moves to where it is used. None is shared
this way (ALLOWED is empty): a new one fails.
"""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "racecar_sim_ros"
SCANNED = ("racecar_sim_ros", "test", "bench", "scripts")

#: (importing file, imported module, name) allowed to share a private name: none. The model's kernel
#: internals that the lanes, the lap kernel and their white-box tests share (rhs.eval_rhs,
#: switching.switch_g, kernel.in_step ...) are public names (issue 27).
ALLOWED: set[tuple[str, str, str]] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p) for p in PKG.rglob("*.py")}


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_uses(path: Path, me: str | None = None) -> list[tuple[int, str, str]]:
    """(line, module, name) of every private name of another package module used in ``path``
    (``me``: its module name; default from its place in the package, '' outside it)."""
    tree = ast.parse(path.read_text(), str(path))
    if me is None:
        me = _module_name(path) if path.is_relative_to(PKG) else ""
    aliases: dict[str, str] = {}  # local name -> a package module it is bound to
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            aliases.update({a.asname or a.name: a.name for a in node.names if a.name in MODULES})
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = (me if path.name == "__init__.py" else me.rpartition(".")[0]).split(".")
                module = ".".join(base[:len(base) - node.level + 1] + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if module not in MODULES:
                continue
            for a in node.names:
                if f"{module}.{a.name}" in MODULES:
                    aliases[a.asname or a.name] = f"{module}.{a.name}"
                elif _private(a.name) and module != me:
                    found.append((node.lineno, module, a.name))
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr) and isinstance(node.value, ast.Name):
            module = aliases.get(node.value.id)
            if module is not None and module != me:
                found.append((node.lineno, module, node.attr))
    return found


def _all_uses() -> set[tuple[str, int, str, str]]:
    out = set()
    for top in SCANNED:
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            out |= {(rel, line, module, name) for line, module, name in private_uses(path)}
    return out


def test_no_private_name_is_used_across_modules_but_the_listed_model_internals():
    new = sorted(f"{rel}:{line}: {module}.{name}" for rel, line, module, name in _all_uses()
                 if (rel, module, name) not in ALLOWED)
    assert not new, ("private names of another module (make the name public where it is shared, or move the "
                     "code to where it is used):\n" + "\n".join(new))


def test_the_scan_sees_every_form_of_a_private_use(tmp_path):
    """The walk itself: a multi-line and a relative import, and an attribute of an imported module."""
    probe = tmp_path / "probe.py"
    probe.write_text("from racecar_sim_ros.logs.logimport.csv_reader import (\n    read_csv,\n    _rows,\n)\n"
                     "from .infra import delivery\nfrom ..model import sim as s\nfrom . import replay\n"
                     "x = delivery._reports, s._balance_of, replay.main\n")
    uses = sorted(private_uses(probe, "racecar_sim_ros.nodes.probe"))
    assert uses == [(1, "racecar_sim_ros.logs.logimport.csv_reader", "_rows"),
                    (8, "racecar_sim_ros.model.sim", "_balance_of"),
                    (8, "racecar_sim_ros.nodes.infra.delivery", "_reports")]
