"""The import graph, parsed with `ast` like tests/test_layers.py (imports inside functions and under TYPE_CHECKING
count): no cycle between subpackages, no command leaning on another command, and no module taking another module's
private names.

- Nodes of the graph are the package's subpackages and top-level modules (`kinetext.generation`, `kinetext.atomic`,
  ...); the commands (kinetext/commands/, `kinetext.cli`, `kinetext.api`) are one node, `kinetext.commands`, the
  top layer of tests/test_layers.py, so a cycle between folders is a cycle here. The one edge left out is the lazy
  facade `kinetext -> kinetext.api` (FACADE there).
- Every command module (`*_cmd.py`) lives in kinetext/commands/ and imports no other command module: what two
  commands share lives below them (kinetext.console).
- In kinetext/, experiments/ and benchmarks/, no `from m import _x`, `m._x` or `getattr(m, "_x")` where m is a
  module (or anything) the file imported: a name with one leading underscore belongs to its module. tests/ may use
  the private names of what they test. experiments/phrasings/ holds no code and is not read.

    python -m pytest -q tests/test_imports.py
"""

from __future__ import annotations

import ast
import os
from pathlib import Path

import test_layers as layers

REPO = Path(__file__).resolve().parents[1]
SCRIPT_DIRS = ("kinetext", "experiments", "benchmarks")
NOT_CODE = (REPO / "experiments" / "phrasings",)  # blind test sets: never opened

# Private names still taken across modules in files outside issue 30's command/experiment part; each is a one-line
# fix in that file (make the name public there). Remove an entry when it is fixed: a stale entry fails the test.
KNOWN_PRIVATE: tuple[str, ...] = ()


def node(module: str) -> str:
    """The graph node of a module: kinetext.<first part> (kinetext.cli and kinetext.api: kinetext.commands)."""
    if module in ("kinetext.cli", "kinetext.api"):
        return "kinetext.commands"
    return ".".join(module.split(".")[:2])


def subpackage_edges() -> dict[tuple[str, str], list[str]]:
    """(from node, to node) -> the imports that make the edge, as 'file:line module -> module'."""
    edges: dict[tuple[str, str], list[str]] = {}
    for path in sorted(layers.PACKAGE.rglob("*.py")):
        mod = layers.module_name(path)
        for line, target in layers.imports(path):
            a, b = node(mod), node(target)
            if a != b and (mod, target) != layers.FACADE:
                rel = path.relative_to(layers.PACKAGE.parent)
                edges.setdefault((a, b), []).append(f"{rel}:{line} {mod} -> {target}")
    return edges


def cycles(edges: dict[tuple[str, str], list[str]]) -> list[str]:
    """Each set of nodes that reach each other (a strongly connected component of 2 or more), with its edges."""
    succ: dict[str, set[str]] = {}
    for a, b in edges:
        succ.setdefault(a, set()).add(b)
        succ.setdefault(b, set())

    def reach(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for n in succ[todo.pop()] - seen:
                seen.add(n)
                todo.append(n)
        return seen

    reachable = {n: reach(n) for n in succ}
    out, placed = [], set()
    for n in sorted(succ):
        group = sorted({n} | {m for m in reachable[n] if n in reachable[m]})
        if len(group) > 1 and n not in placed:
            placed |= set(group)
            inner = [e for (a, b), where in sorted(edges.items()) if a in group and b in group for e in where[:2]]
            out.append(" <-> ".join(group) + ": " + "; ".join(inner))
    return out


def test_no_import_cycle_between_subpackages():
    assert cycles(subpackage_edges()) == []


def test_the_cycle_check_sees_a_cycle_through_a_function_import(tmp_path, monkeypatch):
    fake = tmp_path / "kinetext"
    for sub in ("generation", "render", "commands"):
        (fake / sub).mkdir(parents=True)
        (fake / sub / "__init__.py").write_text("")
    (fake / "__init__.py").write_text("")
    (fake / "render" / "export.py").write_text("X = 1\n")
    (fake / "render" / "stick.py").write_text("def f():\n    from kinetext.generation.generate import g\n")
    (fake / "generation" / "generate.py").write_text("from kinetext.render import export\n\ndef g():\n    pass\n")
    (fake / "commands" / "other_cmd.py").write_text("from kinetext.render.stick import f\n")  # the top: no cycle
    monkeypatch.setattr(layers, "PACKAGE", fake)
    assert cycles(subpackage_edges()) == [
        "kinetext.generation <-> kinetext.render: kinetext/generation/generate.py:1 kinetext.generation.generate -> "
        "kinetext.render.export; kinetext/render/stick.py:2 kinetext.render.stick -> kinetext.generation.generate"
    ]


def command_imports() -> list[str]:
    """Imports of one command module by another (cli.py, which dispatches to them by name, imports none)."""
    bad = []
    for path in sorted(layers.PACKAGE.rglob("*_cmd.py")):
        for line, target in layers.imports(path):
            if target.rsplit(".", 1)[-1].endswith("_cmd"):
                bad.append(f"{path.relative_to(layers.PACKAGE.parent)}:{line}: imports {target}")
    return bad


def test_no_command_imports_another_command():
    assert command_imports() == []


def test_every_command_lives_in_the_commands_folder():
    stray = [p for p in layers.PACKAGE.rglob("*_cmd.py") if p.parent != layers.PACKAGE / "commands"]
    assert stray == [], f"commands outside kinetext/commands/: {stray}"


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_uses(path: Path) -> list[tuple[int, str]]:
    """(line, 'module._name' or 'bound.name._name') for every private name a file takes from something it
    imported: `from m import _x`, `m._x` (also `a.b._x` after `import a.b`), `getattr(m, "_x")`."""
    tree = ast.parse(path.read_text(), str(path))
    bound: set[str] = set()
    out: list[tuple[int, str]] = []
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom):
            for a in n.names:
                bound.add(a.asname or a.name)
                if _private(a.name):
                    out.append((n.lineno, f"{'.' * n.level}{n.module or ''}.{a.name}"))
        elif isinstance(n, ast.Import):
            bound |= {a.asname or a.name.split(".")[0] for a in n.names}
    for n in ast.walk(tree):
        if isinstance(n, ast.Attribute):
            chain, v = [n.attr], n.value
            while isinstance(v, ast.Attribute):
                chain.append(v.attr)
                v = v.value
            if isinstance(v, ast.Name) and v.id in bound and _private(n.attr):
                out.append((n.lineno, ".".join([v.id, *reversed(chain)])))
        elif isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in ("getattr", "hasattr"):
            obj, arg = (n.args + [None, None])[:2]
            name = arg.value if isinstance(arg, ast.Constant) and isinstance(arg.value, str) else ""
            if isinstance(obj, ast.Name) and obj.id in bound and _private(name):
                out.append((n.lineno, f"{obj.id}.{name}"))
    return sorted(set(out))


def python_files(root: Path = REPO) -> list[Path]:
    """The .py files of kinetext/, experiments/ and benchmarks/; NOT_CODE folders are not entered."""
    out = []
    for d in SCRIPT_DIRS:
        for folder, subs, files in os.walk(root / d):
            subs[:] = sorted(s for s in subs if Path(folder, s) not in NOT_CODE and s != "__pycache__")
            out += [Path(folder, f) for f in sorted(files) if f.endswith(".py")]
    return out


def private_imports(root: Path = REPO) -> list[str]:
    """'file: name' for each private name taken across modules in kinetext/, experiments/ and benchmarks/."""
    found = []
    for path in python_files(root):
        rel = path.relative_to(root).as_posix()
        found += [f"{rel}: {name}" for _, name in private_uses(path)]
    return list(dict.fromkeys(found))


def test_no_module_takes_another_modules_private_names():
    found = private_imports()
    new = [f for f in found if f not in KNOWN_PRIVATE]
    stale = [k for k in KNOWN_PRIVATE if k not in found]
    assert new == [], "private names taken across modules (make the name public where it is a real API)"
    assert stale == [], "fixed: remove these from KNOWN_PRIVATE in tests/test_imports.py"


def test_the_private_check_sees_each_form(tmp_path):
    f = tmp_path / "script.py"
    f.write_text(
        "import os\nimport kinetext.generation.generate\nimport kinetext.text.words as w\n"
        "from kinetext.evaluation import metrics\nfrom kinetext.generation.generate import _encoder_fn, Generator\n"
        "\n\nclass A:\n    _own = 1\n\n    def f(self):\n        return self._own, A._own, os.__name__, os.path.join\n"
        "\n\ndef g():\n    from kinetext.training.trainer import _prefetch\n"
        "    return (metrics._codes, w._PUNCT, kinetext.generation.generate._seed, getattr(metrics, '_x'),\n"
        "            Generator._pad)\n"
    )
    assert private_uses(f) == [
        (5, "kinetext.generation.generate._encoder_fn"),
        (16, "kinetext.training.trainer._prefetch"),
        (17, "kinetext.generation.generate._seed"),
        (17, "metrics._codes"),
        (17, "metrics._x"),
        (17, "w._PUNCT"),
        (18, "Generator._pad"),
    ]
