"""Paths into nested JSON/YAML documents (dicts and lists), for the fuzzers that mutate one value at a time."""

from __future__ import annotations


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
        doc = doc[part]  # type: ignore[index]
    return doc


def put(doc: object, path: tuple, value: object) -> object:
    """``doc`` with the value at ``path`` replaced (in place; the empty path replaces the whole document)."""
    if not path:
        return value
    at(doc, path[:-1])[path[-1]] = value  # type: ignore[index]
    return doc
