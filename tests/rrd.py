"""A recording read back, for the tests: every entity's rows (path without the leading /), each a dict of its
columns, the timelines as integer nanoseconds (pyarrow cannot turn a nanosecond timestamp into a datetime)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any


def _values(column: Any) -> list[Any]:
    import pyarrow as pa

    if pa.types.is_timestamp(column.type) or pa.types.is_duration(column.type):
        column = column.cast(pa.int64())
    return column.to_pylist()


def entity_rows(path: Path) -> dict[str, list[dict[str, Any]]]:
    from rerun.chunk import RrdReader

    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        columns = {f.name: _values(batch.column(i)) for i, f in enumerate(batch.schema)}
        for i in range(chunk.num_rows):
            rows[chunk.entity_path.lstrip("/")].append({k: v[i] for k, v in columns.items()})
    return rows
