"""kinetext/data/corpus/ as a layout: its modules import each other without a cycle (imports inside functions
included), never take another corpus module's `_private` name, and read their phrase banks and label tables from
tables/*.json through one loader (tables.py) that names the file and key of anything malformed. The tables it
loads are, value for value, the ones the modules held as Python literals before they moved to JSON.

    python -m pytest -q tests/test_corpus_layout.py
"""

from __future__ import annotations

import ast
import hashlib
import json
import tomllib
from pathlib import Path

import pytest

from kinetext.data.corpus import cmu, extra_phrases, rules, sentences, tables
from kinetext.data.corpus.tables import PATTERN, TEXT, TableError, fields, int_keys, list_of, mapping, pair_of, split

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / "kinetext" / "data" / "corpus"
PACKAGE = "kinetext.data.corpus"


def _modules() -> dict[str, ast.Module]:
    return {p.stem: ast.parse(p.read_text(encoding="utf-8"), str(p)) for p in sorted(CORPUS.glob("*.py"))}


def _imports(tree: ast.Module, names: set[str]) -> list[tuple[ast.stmt, str, list[str]]]:
    """(statement, corpus module imported, names taken from it) for every import of a corpus module, anywhere."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith(PACKAGE + "."):
                    out.append((node, a.name.split(".")[3], []))
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:  # relative: from . import x / from .x import y
                module = f"{PACKAGE}.{module}" if module else PACKAGE
            if module == PACKAGE:
                out += [(node, a.name, []) for a in node.names if a.name in names]
            elif module.startswith(PACKAGE + "."):
                out.append((node, module.split(".")[3], [a.name for a in node.names]))
    return out


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: {dep for _, dep, _ in _imports(tree, set(mods)) if dep != m} for m, tree in mods.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of `graph` as [a, b, ..., a], or None (depth-first search)."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for dep in sorted(graph.get(m, ())):
            if state.get(dep) == 1:
                return [*path[path.index(dep) :], dep]
            if dep not in state and (found := visit(dep)):
                return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_cycle_finder_finds_a_cycle_and_passes_a_dag():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_corpus_modules_import_each_other_without_a_cycle():
    graph = _graph()
    assert {"sentences", "cmu", "bandai", "extra_phrases", "phrases", "tables"} <= set(graph)
    assert "extra_phrases" in graph["sentences"] and "sentences" in graph["cmu"]  # the edges are seen
    cycle = _cycle(graph)
    assert cycle is None, f"import cycle in kinetext/data/corpus: {' -> '.join(cycle)}"


def test_corpus_modules_import_each_other_at_the_top_level_only():
    mods = _modules()
    top = {id(n) for tree in mods.values() for n in tree.body}
    nested = [
        f"{m}.py line {node.lineno} imports {dep}"
        for m, tree in mods.items()
        for node, dep, _ in _imports(tree, set(mods))
        if id(node) not in top
    ]
    assert not nested, nested


def test_no_corpus_module_takes_another_ones_private_names():
    mods = _modules()
    bad = []
    for m, tree in mods.items():
        aliases: dict[str, str] = {}  # local name -> corpus module, for `from kinetext.data.corpus import x`
        for node, dep, taken in _imports(tree, set(mods)):
            bad += [f"{m}.py line {node.lineno}: {dep}.{n}" for n in taken if n.startswith("_") and dep != m]
            if isinstance(node, ast.ImportFrom) and not taken:
                aliases.update({a.asname or a.name: a.name for a in node.names if a.name == dep})
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                bad.append(f"{m}.py line {node.lineno}: {aliases[node.value.id]}.{node.attr}")
    assert not bad, f"private names taken across corpus modules: {bad}"


def test_every_table_file_is_loaded_by_a_module_and_shipped_in_the_package():
    loaded = set()
    for tree in _modules().values():
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "load"
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "tables"
                and node.args
                and isinstance(node.args[0], ast.Constant)
            ):
                loaded.add(node.args[0].value)
    files = {p.stem for p in (CORPUS / "tables").glob("*.json")}
    assert files == loaded == {"bandai_phrases", "cmu_phrases", "cmu_descriptions", "extra_phrases", "labels"}
    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    assert "data/corpus/tables/*.json" in package_data["package-data"]["kinetext"]


# ---- the tables are the ones the modules held as Python literals ---------------------------------------------------
def _canon(x: object) -> str:
    """repr with sets sorted, tuples and lists told apart and dict order kept: equal strings, equal tables."""
    if isinstance(x, set | frozenset):
        return "frozenset(" + repr(sorted(x)) + ")"
    if isinstance(x, dict):
        return "{" + ", ".join(f"{k!r}: {_canon(v)}" for k, v in x.items()) + "}"
    if isinstance(x, tuple):
        return "(" + ", ".join(_canon(v) for v in x) + ("," if len(x) == 1 else "") + ")"
    if isinstance(x, list):
        return "[" + ", ".join(_canon(v) for v in x) + "]"
    return repr(x)


# sha256 (first 16 hex digits) of `_canon` of each table and of what the held-out filters derive from them, computed
# with the tables as Python literals (commit d67e603), before they moved to tables/*.json.
BEFORE = {
    "sentences.SUBJECTS_PLAIN": "56fdeffe00ec9e29",
    "sentences.SUBJECT_NOUNS": "32c94ba86201abb5",
    "sentences.STYLES": "b4cc3530ce06bff0",
    "sentences.TRAVEL_WORDS": "18062b01ae3c7639",
    "sentences.VERB_PHRASES": "8488ac7a575eb8b6",
    "sentences.FRAMES": "a5fe0b3082d2a181",
    "sentences.SEQ_CONNECTORS": "82df05289fea71d8",
    "sentences.SUPER_FRAMES": "72e89c8048f15c82",
    "cmu.WALK_REFINEMENTS": "169772d16a50a72e",
    "cmu.SAYS_NOTHING": "f5cb071026d12338",
    "cmu.EXCLUDE": "ab022f8f044897c6",
    "cmu.COMPOUNDS": "2227bb49c74e21cb",
    "cmu.CLAUSE_RULES": "5f3f135261b7c176",
    "cmu.CMU_VERBS": "e287d6282ef0cb43",
    "cmu.IRREGULAR": "179664f8bbb877cc",
    "cmu.FREE_VERBS": "1f689b638cbe08de",
    "cmu.CONNECTORS": "456932356ab9967f",
    "extra_phrases.EXTRA_VERB_PHRASES": "d31f02597b5751f4",
    "extra_phrases.EXTRA_CMU_VERBS": "d036bf69b6d2b071",
    "rules.LOCOMOTION": "8d46c8f844e56228",
    "rules.HAND_ACTIONS": "ba5e83e829a78818",
    "rules.OTHER_ACTIONS": "aa234594b931c289",
    "rules.KNOWN_CONTENTS": "9805f8ac3363c355",
    "rules.CMU_CONTENTS": "3fa21e80f7d31443",
    "rules.RULED_CMU_CONTENTS": "74929409b638422a",
    "rules.ALL_CONTENTS": "28811562cd5d037d",
    "rules.SUPERIMPOSABLE_HANDS": "8719dfeaf6017177",
    "sentences.bank_words('train')": "bc9307d18f0ea53f",
    "cmu.bank_words('train')": "684ab52728c08ccf",
    "sentences.bank_words('test')": "247009b338abfd4d",
    "cmu.bank_words('test')": "dd3c7af9c68e74ea",
    "held_out_words": "d3351c269bc2c05c",
    "held_out_phrases": "0e0b4df1d4487d7a",
    "held_out_bigrams": "92a2f8b824b39011",
    "extra_bank": "9437c570bb4aacbe",
    "extra_cmu_bank": "96c35ba043eb033d",
}


def _now() -> dict[str, object]:
    modules = {"sentences": sentences, "cmu": cmu, "extra_phrases": extra_phrases, "rules": rules}
    out: dict[str, object] = {}
    for key in BEFORE:
        mod, _, name = key.partition(".")
        if mod in modules and "(" not in name:
            out[key] = getattr(modules[mod], name)
    for part in ("train", "test"):
        out[f"sentences.bank_words({part!r})"] = sentences.bank_words(part)
        out[f"cmu.bank_words({part!r})"] = cmu.bank_words(part)
    out["held_out_words"] = extra_phrases.held_out_words()
    out["held_out_phrases"] = extra_phrases.held_out_phrases()
    out["held_out_bigrams"] = extra_phrases.held_out_bigrams()
    out["extra_bank"] = {c: sentences.extra_bank(c) for c in sentences.VERB_PHRASES}
    out["extra_cmu_bank"] = {c: cmu.extra_cmu_bank(c) for c in cmu.CMU_VERBS}
    return out


def test_the_loaded_tables_equal_the_literals_they_replaced():
    now = {k: hashlib.sha256(_canon(v).encode()).hexdigest()[:16] for k, v in _now().items()}
    changed = sorted(k for k in BEFORE if now.get(k) != BEFORE[k])
    assert not changed, f"tables differ from the Python literals they replaced: {changed}"


def test_the_modules_keep_their_public_names_and_types():
    assert sentences.VERB_PHRASES["walk"]["train"][0] == ("walks {dir}", "walking {dir}")
    assert sentences.VERB_PHRASES["walk-right"] is sentences.VERB_PHRASES["walk-left"]  # an alias shares its bank
    assert sentences.SEQ_CONNECTORS["test"][3] == ["{a}, next {b}, and lastly {c}"]
    assert isinstance(rules.LOCOMOTION, tuple) and rules.HAND_ACTIONS[:6] == rules.SUPERIMPOSABLE_HANDS
    assert cmu.EXCLUDE[0] == (r"^(clean|unknown|none|misc|test)?$", cmu.SAYS_NOTHING)
    assert "wash" in cmu.FREE_VERBS and cmu.IRREGULAR["go"] == "goes"


# ---- the loader: one-line errors naming the file and the key -------------------------------------------------------
SCHEMA = {
    "BANK": mapping(split(list_of(pair_of(TEXT)))),
    "RULES": list_of(pair_of(PATTERN, TEXT)),
    "STYLE": fields(adj=list_of(TEXT), adv=list_of(TEXT)),
    "BY_COUNT": int_keys(list_of(TEXT)),
}
GOOD = {
    "about": "a test table",
    "BANK": {"walk": {"train": [["walks", "walking"]], "test": [["ambles", "ambling"]]}},
    "RULES": [["walk\\w*", "walk"]],
    "STYLE": {"adj": ["happy"], "adv": ["happily"]},
    "BY_COUNT": {"2": ["{a}, then {b}"]},
}


def _load(tmp_path: Path, data: object | str) -> dict[str, object]:
    text = data if isinstance(data, str) else json.dumps(data)
    (tmp_path / "t.json").write_text(text, encoding="utf-8")
    return tables.load("t", SCHEMA, folder=tmp_path)


def test_the_loader_converts_a_good_file(tmp_path):
    got = _load(tmp_path, GOOD)
    assert got["BANK"] == {"walk": {"train": [("walks", "walking")], "test": [("ambles", "ambling")]}}
    assert got["RULES"] == [("walk\\w*", "walk")] and got["BY_COUNT"] == {2: ["{a}, then {b}"]}
    assert list(got) == list(SCHEMA)  # "about" is no table


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda d: d["BANK"]["walk"]["test"].append(["one"]),
            r"t\.json: BANK\['walk'\]\['test'\]\[1\]: expected a pair",
        ),
        (lambda d: d["BANK"]["walk"].pop("test"), r"t\.json: BANK\['walk'\]: expected the keys \['test', 'train'\]"),
        (lambda d: d["BANK"]["walk"]["train"][0].__setitem__(1, 3), r"\['train'\]\[0\]\[1\]: expected a string, got 3"),
        (lambda d: d["RULES"][0].__setitem__(0, "walk("), r"t\.json: RULES\[0\]\[0\]: not a regular expression"),
        (
            lambda d: d["STYLE"].__setitem__("adv", "happily"),
            r"t\.json: STYLE\['adv'\]: expected a list, got \"happily\"",
        ),
        (lambda d: d["BY_COUNT"].__setitem__("two", []), r"t\.json: BY_COUNT: expected integer keys, got 'two'"),
        (lambda d: d.pop("RULES"), r"t\.json: table 'RULES' missing"),
        (lambda d: d.__setitem__("RULEZ", []), r"t\.json: unknown table 'RULEZ'"),
    ],
)
def test_the_loader_names_the_file_and_key_of_a_bad_value(tmp_path, change, message):
    data = json.loads(json.dumps(GOOD))
    change(data)
    with pytest.raises(TableError, match=message) as e:
        _load(tmp_path, data)
    assert "\n" not in str(e.value)


def test_the_loader_refuses_a_missing_file_broken_json_and_a_repeated_key(tmp_path):
    with pytest.raises(TableError, match=r"t\.json: cannot read the table file"):
        tables.load("t", SCHEMA, folder=tmp_path)
    broken, repeated = tmp_path / "broken", tmp_path / "repeated"
    broken.mkdir()
    repeated.mkdir()
    with pytest.raises(TableError, match=r"t\.json: not JSON"):
        _load(broken, '{"BANK": ')
    with pytest.raises(TableError, match=r"t\.json: 'walk': key appears twice"):
        _load(repeated, '{"BANK": {"walk": {}, "walk": {}}}')
