"""The package's shape, read from its source (no import): lower layers never import higher
ones (the README's architecture table), and no package reaches into another's private
modules or names; what packages share is declared in each one's `internal` module."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1] / "jaxshape"
LAYERS = {"geometry": 0, "models": 1, "image": 1, "fit": 2, "mesh": 2, "track": 2, "data": 3,
          "eval": 3, "io": 4, "viz": 4, "pipeline": 4, "cli": 4, "commands": 4, "demo": 4}
SHARED = {"_validation", "_atomic", "_reduce", "_names"}  # beneath every layer


def _package(path: pathlib.Path) -> str:
    return path.relative_to(ROOT).parts[0].removesuffix(".py")


def _imports(path: pathlib.Path):
    """`(package, module parts, names)` of every import of another jaxshape module."""
    tree = ast.parse(path.read_text())
    here = path.relative_to(ROOT).with_suffix("").parts
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = list(here[:len(here) - node.level])
            parts = base + (node.module.split(".") if node.module else [])
            if not parts:  # `from .. import x`: x is a package or module of jaxshape
                for alias in node.names:
                    yield alias.name, [alias.name], []
                continue
            yield parts[0], parts, [a.name for a in node.names]


def _modules():
    return [p for p in ROOT.rglob("*.py") if p.name != "__init__.py" or p.parent != ROOT]


def test_lower_layers_never_import_higher_ones():
    wrong = []
    for path in _modules():
        me = _package(path)
        for pkg, parts, _ in _imports(path):
            if pkg in SHARED or pkg == me or me in SHARED or me == "__init__":
                continue
            if LAYERS[pkg] > LAYERS[me]:
                wrong.append(f"{path.relative_to(ROOT)} imports {'.'.join(parts)}")
    assert not wrong, wrong


def test_no_package_imports_another_packages_private_modules_or_names():
    wrong = []
    for path in _modules():
        me = _package(path)
        for pkg, parts, names in _imports(path):
            if pkg in SHARED or pkg == me:
                continue
            private = [p for p in parts[1:] if p.startswith("_")]
            private += [n for n in names if n.startswith("_")]
            if private:
                wrong.append(f"{path.relative_to(ROOT)}: {'.'.join(parts)} {private}")
    assert not wrong, wrong


def test_the_check_sees_imports():
    """The walker finds relative imports (so the two tests above are not vacuous)."""
    found = list(_imports(ROOT / "track" / "_hybrid.py"))
    assert ("fit", ["fit"], ["ASMOptions", "ASMState", "asm_start", "asm_step"]) in found
    found = list(_imports(ROOT / "fit" / "_refine.py"))
    assert any(pkg == "image" and parts == ["image", "internal"] for pkg, parts, _ in found)
