"""Imports point down: every `import` in the package (top-level, inside functions, under TYPE_CHECKING) reads
from its own folder or a lower layer, never a higher one. The layer order is written once, here (docs/design.md).

    python -m pytest -q tests/test_layers.py
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "kinetext"

# lowest first; a module may import its own layer's modules and any lower layer's
LAYERS: tuple[tuple[str, ...], ...] = (
    ("kinetext", "kinetext.atomic", "kinetext.skeleton", "kinetext.config", "kinetext.console"),
    ("kinetext.text",),  # sentences and word features: below the readers, which validate sentences
    ("kinetext.motion",),  # the Motion type, arrays of positions, the representation
    ("kinetext.io",),  # files in and out
    ("kinetext.data",),
    ("kinetext.kernels",),  # fast paths for the model's modules
    ("kinetext.models",),  # the model, its losses, the checkpoint format, the length model
    ("kinetext.training",),
    ("kinetext.generation",),  # sentences -> motions, from a checkpoint
    ("kinetext.evaluation",),  # measures what generation makes
    ("kinetext.render",),
    ("kinetext.demo",),
    ("kinetext.cli", "kinetext.commands", "kinetext.api"),  # the commands and the Python API: on top of everything
)
# The one import that points up on purpose: kinetext/__init__.py hands out the Python API (`kinetext.load`, ...)
# from the top layer's kinetext.api in its module `__getattr__`, on first use only, so importing `kinetext` (which
# every module does) loads nothing above it. test_the_facade_import_is_lazy keeps it inside that function.
FACADE = ("kinetext", "kinetext.api")


def layer_of(module: str) -> int:
    """The layer of a module: its longest listed prefix."""
    best, best_len = None, -1
    for i, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and len(name) > best_len:
                best, best_len = i, len(name)
    if best is None:
        raise AssertionError(f"{module}: in no layer; add it to LAYERS in tests/test_layers.py")
    return best


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, imported module) for every kinetext import in a file; `from kinetext import x` names kinetext.x
    when x is a submodule."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                sub_path = PACKAGE.parent.joinpath(*sub.split("."))
                is_module = sub_path.with_suffix(".py").is_file() or sub_path.is_dir()
                out.append((node.lineno, sub if is_module else node.module))
        elif isinstance(node, ast.ImportFrom) and node.level:
            raise AssertionError(f"{path}:{node.lineno}: relative import (write kinetext.… in full)")
    return [(line, m) for line, m in out if m == "kinetext" or m.startswith("kinetext.")]


def upward_imports() -> list[str]:
    bad: list[str] = []
    for path in sorted(PACKAGE.rglob("*.py")):
        mod = module_name(path)
        here = layer_of(mod)
        for line, target in imports(path):
            if layer_of(target) > here and (mod, target) != FACADE:
                rel = path.relative_to(PACKAGE.parent)
                msg = f"{rel}:{line}: {mod} (layer {here}) imports {target} (layer {layer_of(target)})"
                if msg not in bad:
                    bad.append(msg)
    return bad


def test_no_import_points_up():
    assert upward_imports() == []


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    """The checker itself: a lower layer importing a higher one is reported (so the test above can fail)."""
    fake = tmp_path / "kinetext"
    (fake / "data").mkdir(parents=True)
    (fake / "training").mkdir()
    (fake / "training" / "config.py").write_text("X = 1\n")
    (fake / "data" / "batches.py").write_text("def f():\n    from kinetext.training import config\n")
    (fake / "training" / "trainer.py").write_text("from kinetext.data.batches import f\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", fake)
    assert upward_imports() == [
        "kinetext/data/batches.py:2: kinetext.data.batches (layer 4) imports kinetext.training.config (layer 7)"
    ]


def test_the_facade_import_is_lazy():
    """kinetext/__init__.py imports kinetext.api only inside its module `__getattr__` (FACADE above)."""
    tree = ast.parse((PACKAGE / "__init__.py").read_text())
    lazy = [f for f in tree.body if isinstance(f, ast.FunctionDef) and f.name == "__getattr__"]
    inside = {id(n) for f in lazy for n in ast.walk(f)}
    names = {n: [n.module or ""] if isinstance(n, ast.ImportFrom) else [a.name for a in n.names]
             for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)}  # fmt: skip
    ours = [n for n, mods in names.items() if any(m == "kinetext" or m.startswith("kinetext.") for m in mods)]
    assert ours and all(id(n) in inside for n in ours), "kinetext/__init__.py imports kinetext.* outside __getattr__"
