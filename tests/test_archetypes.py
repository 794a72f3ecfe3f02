"""``bus.archetypes`` builds what rerun's own archetypes build: the same component descriptors and arrow arrays, so
a recording written without the rerun package reads back as one written with it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pybullet_data
import pytest
import rerun as rr

from bus import archetypes as ra

RNG = np.random.default_rng(3)
POINTS = RNG.random((7, 3))
STRIPS = RNG.random((4, 7, 3)).astype(np.float32)
COLOURS = RNG.integers(0, 256, (4, 3)).astype(np.uint8)
DEPTH = RNG.random((6, 5)).astype(np.float32)
TRIANGLES = [[0, 1, 2], [2, 3, 4]]
CLASSES = RNG.integers(0, 9, (6, 5)).astype(np.uint16)


def _mesh_file() -> Path:
    return Path(pybullet_data.getDataPath()) / "cube.obj"


PAIRS = {
    "points": (ra.Points3D([[0, 0, 0]], radii=[0.03], colors=[(60, 60, 60, 255)], labels=["pr2"]),
               rr.Points3D([[0, 0, 0]], radii=[0.03], colors=[(60, 60, 60, 255)], labels=["pr2"])),
    "cloud": (ra.Points3D(POINTS, radii=0.002), rr.Points3D(POINTS, radii=0.002)),
    "table": (ra.Boxes3D(centers=[(0.1, 0.2, 0.3)], half_sizes=[(1, 2, 3)], colors=[(150, 111, 73, 255)]),
              rr.Boxes3D(centers=[(0.1, 0.2, 0.3)], half_sizes=[(1, 2, 3)], colors=[(150, 111, 73, 255)],
                         fill_mode="solid")),
    "cylinder": (ra.Cylinders3D(lengths=[0.1], radii=[0.03], colors=[(1, 2, 3, 4)]),
                 rr.Cylinders3D(lengths=[0.1], radii=[0.03], colors=[(1, 2, 3, 4)], fill_mode="solid")),
    "sphere": (ra.Ellipsoids3D(half_sizes=[[0.1, 0.2, 0.3]], colors=[(1, 2, 3, 4)]),
               rr.Ellipsoids3D(half_sizes=[[0.1, 0.2, 0.3]], colors=[(1, 2, 3, 4)], fill_mode="solid")),
    "mesh": (ra.Mesh3D(vertex_positions=POINTS, triangle_indices=TRIANGLES, albedo_factor=(9, 8, 7, 6)),
             rr.Mesh3D(vertex_positions=POINTS, triangle_indices=TRIANGLES, albedo_factor=(9, 8, 7, 6))),
    "asset": (ra.Asset3D(path=_mesh_file(), albedo_factor=(9, 8, 7, 6)),
              rr.Asset3D(path=_mesh_file(), albedo_factor=(9, 8, 7, 6))),
    "transform": (ra.Transform3D(translation=[1, 2, 3], quaternion=[0, 0, 0.6, 0.8]),
                  rr.Transform3D(translation=[1, 2, 3], quaternion=rr.Quaternion(xyzw=[0, 0, 0.6, 0.8]))),
    "scaled": (ra.Transform3D(translation=[1, 2, 3], quaternion=[0, 0, 0.6, 0.8], scale=(2, 2, 2)),
               rr.Transform3D(translation=[1, 2, 3], quaternion=rr.Quaternion(xyzw=[0, 0, 0.6, 0.8]), scale=(2, 2, 2))),
    "strips": (ra.LineStrips3D(STRIPS, colors=COLOURS, radii=0.0008),
               rr.LineStrips3D(STRIPS, colors=COLOURS, radii=0.0008)),
    "strip": (ra.LineStrips3D(STRIPS[:1], colors=(40, 120, 255), radii=0.002),
              rr.LineStrips3D(STRIPS[:1], colors=(40, 120, 255), radii=0.002)),
    "depth": (ra.DepthImage(DEPTH, meter=1.0), rr.DepthImage(DEPTH, meter=1.0)),
    "segmentation": (ra.SegmentationImage(CLASSES), rr.SegmentationImage(CLASSES)),
    "labels": (ra.AnnotationContext([(1, "table"), (3, "cup")]), rr.AnnotationContext([(1, "table"), (3, "cup")])),
    "nodes": (ra.GraphNodes(["a", "b"], positions=[(0, 0), (120, 100)], colors=[(1, 2, 3), (4, 5, 6)],
                            labels=["THEN a", "b (pr2)"], show_labels=True),
              rr.GraphNodes(["a", "b"], positions=[(0, 0), (120, 100)], colors=[(1, 2, 3), (4, 5, 6)],
                            labels=["THEN a", "b (pr2)"], show_labels=True)),
    "edges": (ra.GraphEdges([("a", "b"), ("a", "c")]), rr.GraphEdges([("a", "b"), ("a", "c")], graph_type="directed")),
    "text": (ra.TextLog("cup: placed", level="WARN"), rr.TextLog("cup: placed", level="WARN")),
    "document": (ra.TextDocument("# x", media_type="text/markdown"),
                 rr.TextDocument("# x", media_type="text/markdown")),
    "scalar": (ra.Scalars(0.25), rr.Scalars(0.25)),
    "clear": (ra.Clear(), rr.Clear(recursive=False)),
}


def _theirs(archetype: rr.AsComponents) -> dict[str, tuple[Any, Any]]:
    return {b.component_descriptor().component: (b.component_descriptor(), b.as_arrow_array())
            for b in archetype.as_component_batches()}


@pytest.mark.parametrize("case", sorted(PAIRS))
def test_archetype_is_rerun_s(case: str) -> None:
    mine, reference = PAIRS[case]
    theirs = _theirs(reference)
    assert sorted(d.component for d in mine) == sorted(theirs)
    for d, array in mine.items():
        descriptor, expected = theirs[d.component]
        assert (d.archetype, d.component_type) == (descriptor.archetype, descriptor.component_type)
        assert array.type == expected.type, d.component
        assert array.equals(expected), d.component


def test_columns_are_rerun_s() -> None:
    from rerun._send_columns import build_column_args

    sims, walls = [0.05, 0.1, 1.25], [1.7e9, 1.7e9 + 0.5, 1.7e9 + 1.0]
    tr, q = RNG.random((3, 3)), RNG.random((3, 4))
    times, columns = build_column_args(
        [rr.TimeColumn("sim", duration=sims), rr.TimeColumn("wall", timestamp=walls)],
        rr.Transform3D.columns(translation=tr, quaternion=q))
    mine_times = ra.time_columns(sims, walls, "sim", "wall")
    assert set(mine_times) == set(times)
    for name, array in mine_times.items():
        assert array.equals(times[name]), name
    mine = ra.transform_columns(tr, q)
    assert {d.component for d in mine} == {d.component for d in columns}
    for d, array in mine.items():
        expected = next(a for e, a in columns.items() if e.component == d.component)
        assert array.type == expected.type and array.equals(expected), d.component
    _, scalars = build_column_args([rr.TimeColumn("sim", duration=sims)], rr.Scalars.columns(scalars=[1.0, 2.0, 3.0]))
    (d, array), = ra.scalar_columns(np.array([1.0, 2.0, 3.0])).items()
    (expected,) = scalars.values()
    assert array.type == expected.type and array.equals(expected)


def test_float_colours_are_refused() -> None:
    with pytest.raises(TypeError):
        ra.Points3D([[0, 0, 0]], colors=[(0.5, 0.5, 0.5)])
