"""Per-object crops of a robot's scene cloud: each object's own grasp workspace, following it as it moves.

A crop is a ball around the object's latest detected location. The supporting table plane is found with
Open3D RANSAC on a voxel-downsampled cloud of the non-object points around the objects, and everything not
clearly above it is dropped; the segmentation mask then splits what is left into the object's points and
the obstacle points of other bodies near it (for the grasp collision check).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

from perception.detect import Detection
from world.geometry import frame_from_world, transform


@dataclass(frozen=True)
class Crop:
    """One object's crop from one frame, in the ROBOT BASE frame (origin at the arm's mount on the table top,
    x forward, y left, z up; metres). ``points`` (N, 3) float64 are the object's own surface points,
    ``obstacles`` (M, 3) other bodies' points within ``radius + obstacle_margin`` of ``centre``, ``table`` the
    support plane (a, b, c, d) with a·x + b·y + c·z + d = 0 and unit normal pointing up (None if not found),
    and ``base_from_world`` the 4x4 transform that took world-frame points into this frame."""

    name: str
    points: np.ndarray
    obstacles: np.ndarray
    centre: np.ndarray
    radius: float
    base_from_world: np.ndarray
    table: np.ndarray | None
    pixels: int

    @property
    def world_from_base(self) -> np.ndarray:
        return np.linalg.inv(self.base_from_world)

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Base-frame points of this crop back in the world frame."""
        return transform(points, self.world_from_base)


@dataclass
class ObjectCrops:
    """Crops every seen object of each new frame around where it is now; remembers the last known centre and
    radius (world frame) of objects that a later frame does not show. ``sizes`` optionally gives each object's
    known bounding radius (m), used when larger than what the camera sees of it."""

    margin: float = 0.02
    obstacle_margin: float = 0.06
    plane_margin: float = 0.008
    plane_threshold: float = 0.004
    voxel: float = 0.01
    ransac_iterations: int = 200
    sizes: Mapping[str, float] = field(default_factory=dict)
    seed: int = 0
    centres: dict[str, np.ndarray] = field(default_factory=dict)
    radii: dict[str, float] = field(default_factory=dict)
    table: np.ndarray | None = None

    def update(
        self, points: np.ndarray, pixel_index: np.ndarray, seg: np.ndarray, detections: Mapping[str, Detection],
        base_position: Sequence[float], base_orientation: Sequence[float],
    ) -> dict[str, Crop]:
        """Crops of the objects seen in this frame; ``points`` (N, 3) world frame with flat ``pixel_index`` into
        ``seg``, as returned by ``depth_to_points``; the base pose is the robot's, in the world."""
        seen = [d for d in detections.values() if d.seen]
        for d in seen:
            self.centres[d.name] = np.asarray(d.location, dtype=np.float64)
            self.radii[d.name] = max(self.sizes.get(d.name, 0.0), 0.5 * float(np.linalg.norm(d.extent))) + self.margin
        if not seen:
            return {}
        centres = np.stack([self.centres[d.name] for d in seen])
        reach = np.array([self.radii[d.name] + self.obstacle_margin for d in seen])
        lo, hi = (centres - reach[:, None]).min(0), (centres + reach[:, None]).max(0)
        near = np.all((points >= lo) & (points <= hi), axis=1)
        pts = points[near]
        ids = seg.ravel()[pixel_index[near]]
        objects = np.isin(ids, [d.body for d in seen])
        plane = self._plane(pts[~objects], centres)
        if plane is not None:
            self.table = plane
            above = pts @ plane[:3] + plane[3] > self.plane_margin
            pts, ids = pts[above], ids[above]
        base_from_world = frame_from_world(base_position, base_orientation)
        base_plane = None if plane is None else _plane_in(plane, base_from_world)
        crops: dict[str, Crop] = {}
        for d, centre, r_obs in zip(seen, centres, reach, strict=True):
            dist2 = np.sum((pts - centre) ** 2, axis=1)
            own = ids == d.body
            radius = self.radii[d.name]
            mine = own & (dist2 <= radius * radius)
            others = ~own & (dist2 <= r_obs * r_obs)
            crops[d.name] = Crop(
                name=d.name, points=transform(pts[mine], base_from_world),
                obstacles=transform(pts[others], base_from_world), centre=transform(centre[None], base_from_world)[0],
                radius=radius, base_from_world=base_from_world, table=base_plane, pixels=d.pixels,
            )
        return crops

    def _plane(self, candidates: np.ndarray, centres: np.ndarray) -> np.ndarray | None:
        if len(candidates) < 3:
            return None
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(candidates))
        cloud = cloud.voxel_down_sample(self.voxel)
        if len(cloud.points) < 3:
            return None
        o3d.utility.random.seed(self.seed)
        model, inliers = cloud.segment_plane(self.plane_threshold, 3, self.ransac_iterations)
        if len(inliers) < 3:
            return None
        plane = np.asarray(model, dtype=np.float64).ravel()
        plane /= np.linalg.norm(plane[:3])
        if np.mean(centres @ plane[:3] + plane[3]) < 0:
            plane = -plane
        return plane


def _plane_in(plane: np.ndarray, target_from_source: np.ndarray) -> np.ndarray:
    """A plane (a, b, c, d) given in the source frame, expressed in the target frame."""
    r, t = target_from_source[:3, :3], target_from_source[:3, 3]
    normal = r @ plane[:3]
    return np.append(normal, plane[3] - normal @ t)
