"""The rerun archetypes hrteam logs, built as rerun's native layer takes them (a component descriptor and an arrow
array per component) without importing the ``rerun`` package: its Python layer costs every process 0.35-0.5 s of
CPU to import (its blueprint API alone 0.25 s) and 0.05-0.15 ms a logged entry, where this module and ``pyarrow``
cost 0.05 s and 0.03 ms; six processes log into every run's recording.

Each function takes the arguments of the rerun archetype of its name (the subset hrteam uses) and returns its
components; ``tests/test_archetypes.py`` checks every one equal, descriptor and arrow array, to what rerun's own
archetype makes, so a rerun release that changes a component fails there rather than in a viewer. Colours are
0-255 integers, RGB or RGBA.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from rerun_bindings import ComponentDescriptor

from bus.recording import MESH_MEDIA_TYPES

Components = dict[ComponentDescriptor, pa.Array]

FILL_SOLID = 3  # rerun.components.FillMode.Solid
GRAPH_DIRECTED = 2  # rerun.components.GraphType.Directed
CHANNEL_U16, CHANNEL_F32 = 8, 34  # rerun.datatypes.ChannelDatatype

_F32 = pa.float32()
_U8_ITEMS = pa.list_(pa.field("item", pa.uint8(), nullable=False))
_IMAGE_FORMAT = pa.struct([
    pa.field("width", pa.uint32(), nullable=False), pa.field("height", pa.uint32(), nullable=False),
    pa.field("pixel_format", pa.uint8()), pa.field("color_model", pa.uint8()),
    pa.field("channel_datatype", pa.uint8())])
_EDGE = pa.struct([pa.field("first", pa.utf8(), nullable=False), pa.field("second", pa.utf8(), nullable=False)])
_ANNOTATION_INFO = pa.struct([pa.field("id", pa.uint16(), nullable=False), pa.field("label", pa.utf8()),
                              pa.field("color", pa.uint32())])
_KEYPOINT_PAIR = pa.struct([pa.field("keypoint0", pa.uint16(), nullable=False),
                            pa.field("keypoint1", pa.uint16(), nullable=False)])
_ANNOTATION_CONTEXT = pa.list_(pa.field("item", pa.struct([
    pa.field("class_id", pa.uint16(), nullable=False),
    pa.field("class_description", pa.struct([
        pa.field("info", _ANNOTATION_INFO, nullable=False),
        pa.field("keypoint_annotations", pa.list_(pa.field("item", _ANNOTATION_INFO, nullable=False)),
                 nullable=False),
        pa.field("keypoint_connections", pa.list_(pa.field("item", _KEYPOINT_PAIR, nullable=False)),
                 nullable=False)]), nullable=False)]), nullable=False))


def _vec_type(n: int, item: pa.DataType = _F32) -> pa.DataType:
    return pa.list_(pa.field("item", item, nullable=False), n)


def _descriptor(archetype: str, field: str, component_type: str) -> ComponentDescriptor:
    return ComponentDescriptor(f"{archetype}:{field}", archetype=f"rerun.archetypes.{archetype}",
                               component_type=f"rerun.components.{component_type}")


def _vectors(values: Any, n: int, dtype: type = np.float32) -> pa.Array:
    flat: np.ndarray = np.ascontiguousarray(np.asarray(values, dtype=dtype).reshape(-1, n)).ravel()
    return pa.FixedSizeListArray.from_arrays(pa.array(flat), type=_vec_type(n, pa.from_numpy_dtype(dtype)))


def _floats(values: Any) -> pa.Array:
    return pa.array(np.atleast_1d(np.asarray(values, dtype=np.float32)).ravel())


def _colors(colors: Any) -> pa.Array:
    """RGB(A) 0-255 rows packed as rerun's RGBA u32 (red in the top byte; alpha 255 when not given)."""
    c = np.atleast_2d(np.asarray(colors))
    if c.dtype.kind == "f":
        raise TypeError("colours are 0-255 integers")
    c = c.astype(np.uint32)
    alpha = c[:, 3] if c.shape[1] == 4 else np.full(len(c), 255, np.uint32)
    return pa.array((c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | alpha, pa.uint32())


def _texts(values: Iterable[str]) -> pa.Array:
    return pa.array(list(values), pa.utf8())


def _one(value: Any, type_: pa.DataType) -> pa.Array:
    return pa.array([value], type_)


def _solid(archetype: str) -> Components:
    return {_descriptor(archetype, "fill_mode", "FillMode"): _one(FILL_SOLID, pa.uint8())}


def Points3D(positions: Any, *, radii: Any = None, colors: Any = None, labels: Sequence[str] | None = None
             ) -> Components:
    out = {_descriptor("Points3D", "positions", "Position3D"): _vectors(positions, 3)}
    if radii is not None:
        out[_descriptor("Points3D", "radii", "Radius")] = _floats(radii)
    if colors is not None:
        out[_descriptor("Points3D", "colors", "Color")] = _colors(colors)
    if labels is not None:
        out[_descriptor("Points3D", "labels", "Text")] = _texts(labels)
    return out


def Boxes3D(*, half_sizes: Any, centers: Any = None, colors: Any = None) -> Components:
    """Solid boxes."""
    out = {_descriptor("Boxes3D", "half_sizes", "HalfSize3D"): _vectors(half_sizes, 3)}
    if centers is not None:
        out[_descriptor("Boxes3D", "centers", "Translation3D")] = _vectors(centers, 3)
    if colors is not None:
        out[_descriptor("Boxes3D", "colors", "Color")] = _colors(colors)
    return out | _solid("Boxes3D")


def Cylinders3D(*, lengths: Any, radii: Any, colors: Any = None) -> Components:
    """Solid cylinders along z."""
    out = {_descriptor("Cylinders3D", "lengths", "Length"): _floats(lengths),
           _descriptor("Cylinders3D", "radii", "Radius"): _floats(radii)}
    if colors is not None:
        out[_descriptor("Cylinders3D", "colors", "Color")] = _colors(colors)
    return out | _solid("Cylinders3D")


def Ellipsoids3D(*, half_sizes: Any, colors: Any = None) -> Components:
    """Solid ellipsoids."""
    out = {_descriptor("Ellipsoids3D", "half_sizes", "HalfSize3D"): _vectors(half_sizes, 3)}
    if colors is not None:
        out[_descriptor("Ellipsoids3D", "colors", "Color")] = _colors(colors)
    return out | _solid("Ellipsoids3D")


def Mesh3D(*, vertex_positions: Any, triangle_indices: Any, albedo_factor: Any) -> Components:
    return {_descriptor("Mesh3D", "vertex_positions", "Position3D"): _vectors(vertex_positions, 3),
            _descriptor("Mesh3D", "triangle_indices", "TriangleIndices"): _vectors(triangle_indices, 3, np.uint32),
            _descriptor("Mesh3D", "albedo_factor", "AlbedoFactor"): _colors(albedo_factor)}


def Asset3D(*, path: str | Path, albedo_factor: Any) -> Components:
    """A mesh file's contents, its media type from its suffix (``MESH_MEDIA_TYPES``)."""
    f = Path(path)
    blob = np.frombuffer(f.read_bytes(), np.uint8)
    return {_descriptor("Asset3D", "blob", "Blob"): pa.ListArray.from_arrays(
                pa.array([0, len(blob)], pa.int32()), pa.array(blob), type=_U8_ITEMS),
            _descriptor("Asset3D", "media_type", "MediaType"): _one(MESH_MEDIA_TYPES[f.suffix.lower()], pa.utf8()),
            _descriptor("Asset3D", "albedo_factor", "AlbedoFactor"): _colors(albedo_factor)}


def Transform3D(*, translation: Any, quaternion: Any, scale: Any = None) -> Components:
    """Quaternions x, y, z, w."""
    out = {_descriptor("Transform3D", "translation", "Translation3D"): _vectors(translation, 3),
           _descriptor("Transform3D", "quaternion", "RotationQuat"): _vectors(quaternion, 4)}
    if scale is not None:
        out[_descriptor("Transform3D", "scale", "Scale3D")] = _vectors(scale, 3)
    return out


def LineStrips3D(strips: Any, *, colors: Any, radii: float) -> Components:
    """``strips``: K x P x 3, K strips of P points each."""
    s = np.asarray(strips, dtype=np.float32)
    offsets = pa.array(np.arange(0, s.shape[0] * s.shape[1] + 1, s.shape[1], dtype=np.int32))
    points = _vectors(s, 3)
    return {_descriptor("LineStrips3D", "strips", "LineStrip3D"): pa.ListArray.from_arrays(
                offsets, points, type=pa.list_(pa.field("item", points.type, nullable=False))),
            _descriptor("LineStrips3D", "radii", "Radius"): _floats(radii),
            _descriptor("LineStrips3D", "colors", "Color"): _colors(colors)}


def _image(archetype: str, pixels: np.ndarray, channel: int) -> Components:
    height, width = pixels.shape
    data = np.frombuffer(np.ascontiguousarray(pixels).tobytes(), np.uint8)
    fmt = {"width": width, "height": height, "pixel_format": None, "color_model": None, "channel_datatype": channel}
    return {_descriptor(archetype, "buffer", "ImageBuffer"): pa.ListArray.from_arrays(
                pa.array([0, len(data)], pa.int32()), pa.array(data), type=_U8_ITEMS),
            _descriptor(archetype, "format", "ImageFormat"): pa.array([fmt], _IMAGE_FORMAT)}


def DepthImage(depth: np.ndarray, *, meter: float) -> Components:
    """A float32 depth image."""
    return _image("DepthImage", np.asarray(depth, dtype=np.float32), CHANNEL_F32) | {
        _descriptor("DepthImage", "meter", "DepthMeter"): _one(meter, _F32)}


def SegmentationImage(classes: np.ndarray) -> Components:
    """A uint16 class-id image."""
    return _image("SegmentationImage", np.asarray(classes, dtype=np.uint16), CHANNEL_U16)


def AnnotationContext(labels: Iterable[tuple[int, str]]) -> Components:
    """Class ids and their labels (no colours, no keypoints)."""
    classes = [{"class_id": i, "class_description": {"info": {"id": i, "label": label, "color": None},
                                                     "keypoint_annotations": [], "keypoint_connections": []}}
               for i, label in labels]
    return {_descriptor("AnnotationContext", "context", "AnnotationContext"): pa.array([classes],
                                                                                        _ANNOTATION_CONTEXT)}


def GraphNodes(node_ids: Sequence[str], *, positions: Any, colors: Any, labels: Sequence[str],
               show_labels: bool) -> Components:
    return {_descriptor("GraphNodes", "node_ids", "GraphNode"): _texts(node_ids),
            _descriptor("GraphNodes", "positions", "Position2D"): _vectors(positions, 2),
            _descriptor("GraphNodes", "colors", "Color"): _colors(colors),
            _descriptor("GraphNodes", "labels", "Text"): _texts(labels),
            _descriptor("GraphNodes", "show_labels", "ShowLabels"): _one(show_labels, pa.bool_())}


def GraphEdges(edges: Sequence[tuple[str, str]]) -> Components:
    """Directed edges, parent to child."""
    return {_descriptor("GraphEdges", "edges", "GraphEdge"): pa.array(
                [{"first": a, "second": b} for a, b in edges], _EDGE),
            _descriptor("GraphEdges", "graph_type", "GraphType"): _one(GRAPH_DIRECTED, pa.uint8())}


def TextLog(text: str, *, level: str) -> Components:
    return {_descriptor("TextLog", "text", "Text"): _one(text, pa.utf8()),
            _descriptor("TextLog", "level", "TextLogLevel"): _one(level, pa.utf8())}


def TextDocument(text: str, *, media_type: str) -> Components:
    return {_descriptor("TextDocument", "text", "Text"): _one(text, pa.utf8()),
            _descriptor("TextDocument", "media_type", "MediaType"): _one(media_type, pa.utf8())}


def Scalars(value: float) -> Components:
    return {_descriptor("Scalars", "scalars", "Scalar"): pa.array([float(value)], pa.float64())}


def Clear() -> Components:
    """Clears the entity's own components (not its children's)."""
    return {_descriptor("Clear", "is_recursive", "ClearIsRecursive"): _one(False, pa.bool_())}


def _rows(array: pa.Array) -> pa.Array:
    """One row per element: a column of a columnar send."""
    return pa.ListArray.from_arrays(pa.array(np.arange(len(array) + 1, dtype=np.int32)), array)


def transform_columns(translations: np.ndarray, quaternions: np.ndarray) -> Components:
    """``Transform3D`` rows (N x 3, N x 4) as columns for ``send_columns``."""
    return {d: _rows(a) for d, a in Transform3D(translation=translations, quaternion=quaternions).items()}


def scalar_columns(values: np.ndarray) -> Components:
    """``Scalars`` rows (N) as a column for ``send_columns``."""
    return {_descriptor("Scalars", "scalars", "Scalar"): _rows(pa.array(np.asarray(values, dtype=np.float64)))}


def time_columns(sim_s: Sequence[float], wall_s: Sequence[float], sim: str, wall: str) -> dict[str, pa.Array]:
    """The two timelines of a columnar send: simulated seconds as a duration, the wall clock as a timestamp."""
    return {sim: pa.array((np.asarray(sim_s) * 1e9).round().astype("timedelta64[ns]"), pa.duration("ns")),
            wall: pa.array((np.asarray(wall_s) * 1e9).round().astype("datetime64[ns]"), pa.timestamp("ns"))}
