"""Mesh objects measured once: a scenario's URDF or OBJ file read into the geometry the world, the grasp pipeline
and the recording share (numpy and the standard library only, no simulator).

An object's body frame is the centre of its collision mesh's bounding box, axes as the mesh's after the scenario's
``mesh_rpy`` turn: the convention of the primitives, whose ``size`` is their bounding extents about their centre, so
that resting heights (half the z extent), goals and tolerances read a mesh as they read a box. The world builds the
body's shapes from ``MeshGeometry.collision`` and ``.visual`` (a file, its scale and its frame in the body frame).

No mesh ships with the project: scenarios name pybullet_data's (zlib licence, bullet3) in place, or a file of
their own beside the scenario, whose licence is the scenario author's to carry.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from world.geometry import matrix_to_quat

Array = NDArray[np.float64]
MESH_SUFFIXES = (".urdf", ".obj")


class MeshError(ValueError):
    """A mesh file that cannot be used: missing, not a URDF or OBJ, or without geometry; one line."""


def pybullet_data_dir() -> Path:
    import pybullet_data  # a data package; importing it loads no simulator

    return Path(pybullet_data.getDataPath())


def resolve(name: str, root: Path | None = None) -> Path:
    """The file ``name`` names: absolute, beside the scenario (``root``), or in pybullet_data, first found."""
    path = Path(name)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"{name!r} is neither a .urdf nor an .obj file")
    beside = [root / path] if root is not None else []
    places = [path] if path.is_absolute() else [*beside, pybullet_data_dir() / path]
    for place in places:
        if place.is_file():
            return place.resolve()
    where = " nor ".join(str(p.parent) for p in places)
    raise MeshError(f"no file {name!r} in {where}")


@dataclass(frozen=True)
class Part:
    """One OBJ object or group (a convex piece of a VHACD decomposition): vertices (N x 3) and triangles (M x 3)."""

    vertices: Array
    triangles: NDArray[np.int64]


def read_obj(path: Path) -> list[Part]:
    """The parts of an OBJ file (``o``/``g`` groups; polygons fanned into triangles, faces' own vertices only)."""
    vertices: list[list[float]] = []
    faces: list[list[list[int]]] = [[]]
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        words = line.split()
        if not words:
            continue
        if words[0] == "v" and len(words) >= 4:
            vertices.append([float(w) for w in words[1:4]])
        elif words[0] in ("o", "g") and faces[-1]:
            faces.append([])
        elif words[0] == "f" and len(words) >= 4:
            index = [int(w.split("/")[0]) for w in words[1:]]
            index = [i - 1 if i > 0 else len(vertices) + i for i in index]
            faces[-1].extend([index[0], index[k], index[k + 1]] for k in range(1, len(index) - 1))
    every = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    parts = []
    for group in faces:
        if not group:
            continue
        tri = np.asarray(group, dtype=np.int64)
        used, local = np.unique(tri, return_inverse=True)
        parts.append(Part(every[used], local.reshape(-1, 3)))
    if not parts:
        raise MeshError(f"{path} holds no triangles")
    return parts


@dataclass(frozen=True)
class MeshFile:
    """One mesh of a link: the OBJ file, its scale (x, y, z) and its frame in the link (position, rpy radians)."""

    path: Path
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _triple(text: str | None, default: float) -> tuple[float, float, float]:
    values = [float(v) for v in (text or "").split()] or [default] * 3
    if len(values) == 1:
        values *= 3
    if len(values) != 3:
        raise MeshError(f"{text!r} is not three numbers")
    return values[0], values[1], values[2]


def _link_mesh(urdf: Path, link: ET.Element, kind: str) -> MeshFile | None:
    element = link.find(kind)
    mesh = element.find("geometry/mesh") if element is not None else None
    if element is None or mesh is None or not mesh.get("filename"):
        return None
    origin = element.find("origin")
    path = (urdf.parent / str(mesh.get("filename")).removeprefix("package://")).resolve()
    if path.suffix.lower() != ".obj" or not path.is_file():
        raise MeshError(f"{urdf}: its {kind} mesh {mesh.get('filename')!r} is not an OBJ file beside it")
    return MeshFile(
        path, _triple(mesh.get("scale"), 1.0),
        _triple(origin.get("xyz") if origin is not None else None, 0.0),
        _triple(origin.get("rpy") if origin is not None else None, 0.0),
    )


def read_urdf(path: Path) -> tuple[MeshFile, MeshFile]:
    """The collision and visual meshes of a one-link URDF (the visual is the collision mesh where it has none)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise MeshError(f"{path} is not valid URDF: {exc}") from None
    links = root.findall("link")
    if len(links) != 1:
        raise MeshError(f"{path} has {len(links)} links; a mesh object is one rigid link")
    collision = _link_mesh(path, links[0], "collision")
    if collision is None:
        raise MeshError(f"{path} has no collision mesh")
    return collision, _link_mesh(path, links[0], "visual") or collision


def rpy_matrix(rpy: tuple[float, float, float]) -> Array:
    """URDF's fixed-axis roll, pitch, yaw (radians): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


@dataclass(frozen=True)
class Placed:
    """A mesh file as the body holds it: the file, the scale to load it at, and its frame in the body frame
    (position, quaternion); ``parts`` are its triangles in the body frame."""

    path: Path
    scale: tuple[float, float, float]
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    parts: tuple[Part, ...]

    @property
    def vertices(self) -> Array:
        return np.concatenate([p.vertices for p in self.parts])

    def triangles(self) -> tuple[Array, NDArray[np.int64]]:
        """All parts as one triangle list: vertices and indices into them."""
        offsets = np.cumsum([0, *[len(p.vertices) for p in self.parts[:-1]]])
        return self.vertices, np.concatenate([p.triangles + o for p, o in zip(self.parts, offsets, strict=True)])


@dataclass(frozen=True)
class MeshGeometry:
    """A mesh object measured: its collision and visual meshes in the body frame, and the bounding extents of the
    collision mesh (what the physics rests on the table and the schema's ``size`` is)."""

    source: Path
    collision: Placed
    visual: Placed
    extents: tuple[float, float, float]

    def width_along(self, axis: Array) -> float:
        """The collision mesh's extent along a body-frame direction."""
        along = self.collision.vertices @ (np.asarray(axis, dtype=float) / np.linalg.norm(axis))
        return float(along.max() - along.min())


def _place(mesh: MeshFile, scale: float, turn: Array, centre: Array | None) -> tuple[Placed, Array]:
    """``mesh`` scaled by ``scale`` and turned by ``turn``, about ``centre`` (its own bounding-box centre if None)."""
    rot = turn @ rpy_matrix(mesh.rpy)
    size = np.asarray(mesh.scale) * scale
    shift = turn @ (np.asarray(mesh.xyz) * scale)
    parts = [Part(p.vertices * size @ rot.T + shift, p.triangles) for p in read_obj(mesh.path)]
    if centre is None:
        every = np.concatenate([p.vertices for p in parts])
        centre = 0.5 * (every.min(axis=0) + every.max(axis=0))
    position = shift - centre
    placed = Placed(
        mesh.path, (float(size[0]), float(size[1]), float(size[2])),
        (float(position[0]), float(position[1]), float(position[2])), matrix_to_quat(rot),
        tuple(Part(p.vertices - centre, p.triangles) for p in parts),
    )
    return placed, centre


@functools.lru_cache(maxsize=64)
def measure(path: Path, scale: float = 1.0, rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> MeshGeometry:
    """The geometry of the mesh object in ``path`` (a URDF or an OBJ, resolved) at ``scale``, turned by ``rpy_deg``
    (degrees, URDF's convention) so that its up is the object's; read once per process."""
    if path.suffix.lower() == ".urdf":
        collision, visual = read_urdf(path)
    else:
        collision = visual = MeshFile(path)
    turn = rpy_matrix((math.radians(rpy_deg[0]), math.radians(rpy_deg[1]), math.radians(rpy_deg[2])))
    placed_collision, centre = _place(collision, scale, turn, None)
    placed_visual, _ = _place(visual, scale, turn, centre)
    v = placed_collision.vertices
    ext = v.max(axis=0) - v.min(axis=0)
    return MeshGeometry(path, placed_collision, placed_visual, (float(ext[0]), float(ext[1]), float(ext[2])))


def sample_surface(placed: Placed, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """``n`` area-uniform points on a mesh (body frame) and its unit normals there, outward: away from each part's
    centroid for a convex part (a VHACD piece), by the triangles' winding for one whole mesh."""
    vertices, triangles = placed.triangles()
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    face_normal = cross / np.maximum(2 * area, 1e-15)[:, None]
    centroids = np.concatenate([np.repeat(p.vertices.mean(axis=0)[None], len(p.triangles), axis=0)
                                for p in placed.parts])
    outward = np.einsum("ij,ij->i", face_normal, (a + b + c) / 3 - centroids)
    if len(placed.parts) > 1:
        face_normal = np.where((outward < 0)[:, None], -face_normal, face_normal)
    elif float(np.sum(area * np.sign(outward))) < 0:
        face_normal = -face_normal
    face = rng.choice(len(area), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    points = a[face] + u[:, None] * (b[face] - a[face]) + v[:, None] * (c[face] - a[face])
    return points, face_normal[face]
