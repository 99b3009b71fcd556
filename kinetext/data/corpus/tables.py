"""The corpus's phrase banks and label tables, read from the JSON files in kinetext/data/corpus/tables/.

`load(name, schema)` reads tables/<name>.json once (cached), checks that it holds exactly the schema's keys (plus a
free-text "about") and that each value has the schema's shape, and returns the values converted to the Python
types the corpus modules use (pairs as tuples, tuples of labels, int keys). A file that does not fit raises
TableError, one line naming the file and the key ("tables/cmu_phrases.json: CMU_VERBS['jump']['test'][1]: expected
a string, got 3"). A shape is a `Shape`: `TEXT`, `PATTERN` (a string that compiles as a regex), `list_of(s)`,
`tuple_of(s)`, `pair_of(a, b)`, `mapping(s)` (an object with any keys), `split(s)` (exactly "train" and "test"),
`fields(k=s, ...)` (exactly these keys) and `int_keys(s)` (an object whose keys are integers).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

TABLES_DIR = Path(__file__).with_name("tables")
ABOUT = "about"  # every file's free-text description of its tables

# A shape checks a JSON value found at `where` and returns it converted; it raises TableError otherwise.
Shape = Callable[[Any, str], Any]


class TableError(ValueError):
    """A table file that is missing, not JSON, or not of the shape its module reads."""


class _Bad(Exception):
    """A value that does not fit its shape: `where` (its key path) and what was expected."""

    def __init__(self, where: str, message: str) -> None:
        super().__init__(f"{where}: {message}")


def _got(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def TEXT(value: Any, where: str) -> str:  # noqa: N802 - a shape constant, named like one
    if not isinstance(value, str):
        raise _Bad(where, f"expected a string, got {_got(value)}")
    return value


def PATTERN(value: Any, where: str) -> str:  # noqa: N802
    text = TEXT(value, where)
    try:
        re.compile(text)
    except re.error as e:
        raise _Bad(where, f"not a regular expression ({e}): {_got(value)}") from None
    return text


def list_of(item: Shape) -> Shape:
    def check(value: Any, where: str) -> list[Any]:
        if not isinstance(value, list):
            raise _Bad(where, f"expected a list, got {_got(value)}")
        return [item(v, f"{where}[{i}]") for i, v in enumerate(value)]

    return check


def tuple_of(item: Shape) -> Shape:
    """A list, returned as a tuple."""
    items = list_of(item)
    return lambda value, where: tuple(items(value, where))


def pair_of(first: Shape, second: Shape | None = None) -> Shape:
    """A list of exactly two (of shapes `first` and `second`, default `first`), returned as a tuple."""
    second = second or first

    def check(value: Any, where: str) -> tuple[Any, Any]:
        if not isinstance(value, list) or len(value) != 2:
            raise _Bad(where, f"expected a pair [a, b], got {_got(value)}")
        return first(value[0], f"{where}[0]"), second(value[1], f"{where}[1]")

    return check


def mapping(item: Shape) -> Shape:
    def check(value: Any, where: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise _Bad(where, f"expected an object, got {_got(value)}")
        return {k: item(v, f"{where}[{k!r}]") for k, v in value.items()}

    return check


def fields(**shapes: Shape) -> Shape:
    """An object with exactly these keys, in any order; returned in the order given here."""

    def check(value: Any, where: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise _Bad(where, f"expected an object with keys {sorted(shapes)}, got {_got(value)}")
        if set(value) != set(shapes):
            raise _Bad(where, f"expected the keys {sorted(shapes)}, got {sorted(value)}")
        return {k: s(value[k], f"{where}[{k!r}]") for k, s in shapes.items()}

    return check


def split(item: Shape) -> Shape:
    """{"train": ..., "test": ...}: a bank's training phrasings and its held-out ones."""
    return fields(train=item, test=item)


def int_keys(item: Shape) -> Shape:
    def check(value: Any, where: str) -> dict[int, Any]:
        out = mapping(item)(value, where)
        bad = [k for k in out if not re.fullmatch(r"[0-9]+", k)]
        if bad:
            raise _Bad(where, f"expected integer keys, got {bad[0]!r}")
        return {int(k): v for k, v in out.items()}

    return check


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _Bad(repr(k), "key appears twice")
        out[k] = v
    return out


@cache
def _read(path: Path) -> dict[str, Any]:
    name = f"{path.parent.name}/{path.name}"
    try:
        data = json.loads(path.read_text(encoding="utf-8"), object_pairs_hook=_unique_keys)
    except OSError as e:
        raise TableError(f"{name}: cannot read the table file ({e.strerror})") from None
    except json.JSONDecodeError as e:
        raise TableError(f"{name}: not JSON ({e})") from None
    except _Bad as e:
        raise TableError(f"{name}: {e}") from None
    if not isinstance(data, dict):
        raise TableError(f"{name}: expected an object of tables, got {_got(data)}")
    return data


def load(name: str, schema: dict[str, Shape], folder: Path = TABLES_DIR) -> dict[str, Any]:
    """The tables of `folder`/`name`.json, each checked against `schema` and converted; TableError (one line,
    naming the file and the key) if the file lacks a table, has one the schema does not know, or one does not fit."""
    path = folder / f"{name}.json"
    data = _read(path)
    where = f"{path.parent.name}/{path.name}"
    extra = sorted(set(data) - set(schema) - {ABOUT})
    missing = [k for k in schema if k not in data]
    if missing:
        raise TableError(f"{where}: table {missing[0]!r} missing")
    if extra:
        raise TableError(f"{where}: unknown table {extra[0]!r} (known: {', '.join(schema)})")
    try:
        return {k: shape(data[k], k) for k, shape in schema.items()}
    except _Bad as e:
        raise TableError(f"{where}: {e}") from None
