"""The shape of the house: dependencies point one way (edubiped -> curriculum -> physics), only
edubiped imports torch, pyvista or click, and no two modules import each other, even inside a
function. Read from the source with ``ast``, so nothing is imported to check it."""
import ast
import fnmatch
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("physics", "curriculum", "edubiped")


def _module_name(path):
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path):
    """Every module ``path`` imports, anywhere in the file (top level or inside a function)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative import
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1] + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)  # `from pkg import module`
    return found


MODULES = {_module_name(path): _imports(path) for package in PACKAGES for path in (ROOT / package).rglob("*.py")}


def _top(name):
    return name.split(".")[0]


@pytest.mark.parametrize("package, allowed", [
    ("physics", {"physics", "numpy", "numba"}),
    ("curriculum", {"curriculum", "physics", "numpy", "numba"}),
])
def test_lower_packages_import_only_what_they_may(package, allowed):
    for module, imports in MODULES.items():
        if _top(module) != package:
            continue
        foreign = {name for name in imports if _top(name) not in allowed and _top(name) not in sys.stdlib_module_names}
        assert not foreign, f"{module} imports {sorted(foreign)}; {package}/ may import only {sorted(allowed)}"


def test_only_edubiped_imports_torch_pyvista_click():
    for module, imports in MODULES.items():
        heavy = {name for name in imports if _top(name) in ("torch", "pyvista", "click")}
        assert _top(module) == "edubiped" or not heavy, f"{module} imports {sorted(heavy)}"


def test_no_import_circles():
    """A cycle in the graph of imports between our own modules (a package imported by one of its
    own modules does not count: ``edubiped.envs.vector`` may import ``edubiped.envs.config``)."""
    graph = {module: {name for name in imports if name in MODULES and name != module
                      and not module.startswith(name + ".")}
             for module, imports in MODULES.items()}
    state = {}

    def visit(module, path):
        state[module] = "open"
        for target in graph[module]:
            if target.startswith(module + "."):
                continue  # a package's __init__ re-exporting its own modules
            if state.get(target) == "open":
                cycle = path[path.index(target):] + [target]
                raise AssertionError("import circle: " + " -> ".join(cycle))
            if target not in state:
                visit(target, path + [target])
        state[module] = "done"

    for module in graph:
        if module not in state:
            visit(module, [module])


def test_the_checks_see_the_modules():
    assert {"physics.simulate", "edubiped.envs.vector", "edubiped.cli.train", "edubiped.rl.ppo"} <= set(MODULES)
    assert "physics.dynamics" in MODULES["physics.simulate"]
    assert "edubiped.rl.metrics" in MODULES["edubiped.rl.plots"]


# -- the layers inside edubiped, as docs/architecture.md writes them ----------------------------------
ARCHITECTURE = ROOT / "docs" / "architecture.md"


def _layers():
    """{part: layer} from the table of docs/architecture.md, "Layers inside `edubiped`" (a part is a
    subpackage or a top-level module of edubiped)."""
    text = ARCHITECTURE.read_text(encoding="utf-8").split("## Layers inside `edubiped`", 1)[1].split("\n## ", 1)[0]
    layers = {}
    for line in text.splitlines():
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if len(cells) >= 2 and cells[0].isdigit():
            for part in re.findall(r"`([\w.]+)`", cells[1]):
                layers[part] = int(cells[0])
    return layers


def _part(module):
    """The part of edubiped a module belongs to: ``edubiped.rl.ppo`` -> ``rl``, ``edubiped.config`` ->
    ``config``, ``edubiped`` -> ``__init__``; None outside edubiped."""
    parts = module.split(".")
    if parts[0] != "edubiped":
        return None
    return parts[1] if len(parts) > 1 else "__init__"


def test_architecture_names_every_part_of_edubiped_once():
    layers = _layers()
    parts = {_part(module) for module in MODULES if _top(module) == "edubiped"}
    assert parts == set(layers), f"in the tree, not in docs/architecture.md: {sorted(parts - set(layers))}; " \
                                 f"named there, not in the tree: {sorted(set(layers) - parts)}"


def test_no_part_of_edubiped_imports_one_above_it():
    layers = _layers()
    upward = []
    for module, imports in MODULES.items():
        here = _part(module)
        if here is None:
            continue
        for name in imports:
            there = _part(name)
            if there in layers and layers[there] > layers[here]:
                upward.append(f"{module} (layer {layers[here]}) imports {name} (layer {layers[there]})")
    assert not upward, "\n".join(sorted(set(upward)))


def _private_uses(path):
    """``from ours import _name`` and ``ours_module._name``, where ``ours`` is one of our modules."""
    tree = ast.parse(path.read_text(), filename=str(path))
    ours, found = {}, []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.level or _top(node.module or "") in PACKAGES):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {alias.name} from {node.module}")
                ours[alias.asname or alias.name] = node.module
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if _top(alias.name) in PACKAGES:
                    ours[(alias.asname or alias.name).split(".")[0]] = alias.name
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id in ours:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} reads {base.id}.{node.attr}")
    return found


def test_no_private_name_crosses_a_module():
    found = [use for package in (*PACKAGES, "examples") for path in (ROOT / package).rglob("*.py")
             for use in _private_uses(path)]
    assert not found, "a private name used outside its module (make it public or keep it home):\n" + "\n".join(found)


def test_ppo_knows_no_biped():
    """rl/ppo.py imports the standard library, numpy and torch only: the biped's parts (its mirror
    maps, its observation) are handed to it."""
    foreign = {name for name in MODULES["edubiped.rl.ppo"]
               if _top(name) not in ("numpy", "torch") and _top(name) not in sys.stdlib_module_names}
    assert not foreign, f"edubiped.rl.ppo imports {sorted(foreign)}"


# -- README's "What is inside": every package and module, none invented -------------------------------
def _inside_table():
    """{folder: set of file patterns named in its row} from README.md's "What is inside" table."""
    text = (ROOT / "README.md").read_text(encoding="utf-8").split("## What is inside", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in text.splitlines():
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        folder = re.fullmatch(r"`([\w/]+/)`", cells[0]) if len(cells) >= 3 else None
        if folder:
            rows[folder[1]] = set(re.findall(r"`([\w*]+\.py)`", cells[1]))
    return rows


def test_readme_lists_every_package_and_module_and_invents_none():
    rows = _inside_table()
    packages = {str(path.parent.relative_to(ROOT)) + "/" for package in PACKAGES
                for path in (ROOT / package).rglob("__init__.py")}
    assert packages <= set(rows), f"packages missing from README's table: {sorted(packages - set(rows))}"
    for folder, named in rows.items():
        assert (ROOT / folder).is_dir(), f"README names {folder}, which does not exist"
        if folder not in packages:
            continue
        modules = {path.name for path in (ROOT / folder).glob("*.py") if path.name != "__init__.py"}
        covered = {module for module in modules if any(fnmatch.fnmatch(module, pattern) for pattern in named)}
        invented = {pattern for pattern in named if not fnmatch.filter(modules, pattern)}
        assert covered == modules and not invented, \
            f"README's row for {folder}: missing {sorted(modules - covered)}, invented {sorted(invented)}"
