"""Paths into nested JSON/YAML documents (dicts and lists), for the fuzzers that mutate one value at a time."""

from __future__ import annotations

from typing import Any

# The containers a path walks through; their items are whatever the document holds.
Container = dict[Any, Any] | list[Any]


def paths(doc: object, prefix: tuple = ()) -> list[tuple]:
    """Every path in ``doc``, the empty one (the whole document) first."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += paths(v, (*prefix, i))
    return out


def at(doc: object, path: tuple) -> object:
    """The value at ``path``."""
    for part in path:
        assert isinstance(doc, (dict, list)), f"{path}: {part!r} is inside a {type(doc).__name__}"
        doc = doc[part]
    return doc


def container_at(doc: object, path: tuple) -> Container:
    """The dict or list at ``path``: what a path's parent always is."""
    node = at(doc, path)
    assert isinstance(node, (dict, list)), f"{path}: a {type(node).__name__}, not a container"
    return node


def put(doc: object, path: tuple, value: object) -> object:
    """``doc`` with the value at ``path`` replaced (in place; the empty path replaces the whole document)."""
    if not path:
        return value
    container_at(doc, path[:-1])[path[-1]] = value
    return doc
