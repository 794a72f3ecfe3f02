"""Head cameras and the perception pipeline against pybullet ground truth, the frame wire format, and the world
server publishing frames at its configured rate."""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from bus.messages import CameraHeader, WorldState, decode_frame, encode_frame
from perception.cloud import SensorNoise, depth_to_points, from_frame, to_frame
from perception.crops import ObjectCrops
from perception.detect import detect_objects
from scenarios.schema import ObjectSpec, load_scenario, resolve
from world.camera import render_head_camera
from world.scene import Scene, build_scene

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_PATH = resolve("multi-robot-1")
SCENARIO = load_scenario(SCENARIO_PATH)
ROBOTS = [t.name for t in SCENARIO.teammates]
Frame = tuple[CameraHeader, np.ndarray, np.ndarray]


def _scene() -> Iterator[Scene]:
    client = p.connect(p.DIRECT)
    try:
        yield build_scene(SCENARIO, client)
    finally:
        p.disconnect(client)


@pytest.fixture(scope="module")
def scene() -> Iterator[Scene]:
    yield from _scene()


@pytest.fixture
def fresh_scene() -> Iterator[Scene]:
    yield from _scene()


@pytest.fixture(scope="module")
def frames(scene: Scene) -> dict[str, Frame]:
    return {robot: render_head_camera(scene, robot, 0, 0.0) for robot in ROBOTS}


def _surface_distance(points: np.ndarray, spec: ObjectSpec) -> np.ndarray:
    """Unsigned distance of object-frame points to the object's true surface."""
    half = np.asarray(spec.size) / 2
    if spec.shape == "sphere":
        return np.abs(np.linalg.norm(points, axis=1) - half[0])
    if spec.shape == "box":
        q = np.abs(points) - half
    else:
        q = np.stack([np.hypot(points[:, 0], points[:, 1]) - half[0], np.abs(points[:, 2]) - half[2]], axis=1)
    return np.abs(np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0))


def _cloud(frame: Frame, depth: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    h, d, _ = frame
    return depth_to_points(d if depth is None else depth, h.view_matrix, h.proj_matrix, h.near, h.far)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("robot", ROBOTS)
def test_points_lie_on_true_surfaces(scene: Scene, frames: dict[str, Frame], robot: str) -> None:
    header, depth, seg = frames[robot]
    points, index = _cloud(frames[robot])
    ids = seg.ravel()[index]
    for name, body in scene.objects.items():
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=scene.client)
        err = _surface_distance(to_frame(points[ids == body], pos, orn), SCENARIO.objects[name])
        assert len(err) > 50, f"{name}: only {len(err)} points"
        limit = 0.001 if SCENARIO.objects[name].shape == "box" else 0.003
        assert err.max() < limit, f"{name}: {err.max() * 1e3:.2f} mm off its surface (tessellated visuals)"
    table = points[ids == scene.table]
    top = table[np.abs(table[:, 2] - scene.table_top) < 0.01]
    assert len(top) > 0.8 * len(table)
    assert np.median(np.abs(top[:, 2] - scene.table_top)) < 0.002


@pytest.mark.timeout(10)
def test_to_frame_and_back() -> None:
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(100, 3))
    pos, orn = (0.3, -0.2, 0.6), (0.1, 0.2, 0.3, 0.9)
    assert np.allclose(from_frame(to_frame(pts, pos, orn), pos, orn), pts)
    q = np.asarray(orn) / np.linalg.norm(orn)
    r = np.array(p.getMatrixFromQuaternion(q.tolist())).reshape(3, 3)
    assert np.allclose(to_frame(pts, pos, orn), (pts - pos) @ r)


@pytest.mark.timeout(10)
def test_noise_is_seeded_and_degrades_as_configured(frames: dict[str, Frame]) -> None:
    header, depth, _ = frames["pr2"]
    seen = depth < header.far * 0.999
    a = SensorNoise(seed=7).apply(depth, header.far)
    assert np.array_equal(a, SensorNoise(seed=7).apply(depth, header.far))
    assert not np.array_equal(a, SensorNoise(seed=8).apply(depth, header.far))
    assert np.array_equal(SensorNoise(0.0, 0.0, 0.0).apply(depth, header.far), depth)
    assert np.array_equal(a[~seen], depth[~seen])
    noise = SensorNoise(sigma0=0.001, sigma2=0.01, dropout=0.1, seed=3)
    noisy = noise.apply(depth, header.far)
    dropped = seen & (noisy == 0)
    assert abs(dropped.sum() / seen.sum() - 0.1) < 0.01
    kept = seen & ~dropped
    d, residual = depth[kept].astype(np.float64), (noisy[kept] - depth[kept]).astype(np.float64)
    for lo, hi in ((0.4, 0.8), (1.2, 2.0)):
        band = (d >= lo) & (d < hi)
        expected = np.sqrt(np.mean((0.001 + 0.01 * d[band] ** 2) ** 2))
        assert abs(residual[band].std() / expected - 1.0) < 0.1
    points, _ = _cloud(frames["pr2"], noisy)
    assert 0.99 * kept.sum() <= len(points) <= kept.sum()


@pytest.mark.timeout(20)
@pytest.mark.parametrize("robot", ROBOTS)
def test_detection_finds_every_object(scene: Scene, frames: dict[str, Frame], robot: str) -> None:
    header, _, seg = frames[robot]
    points, index = _cloud(frames[robot])
    detections = detect_objects(points, index, seg, header.labels)
    assert set(detections) == set(SCENARIO.objects)
    for name, det in detections.items():
        truth, _ = p.getBasePositionAndOrientation(scene.objects[name], physicsClientId=scene.client)
        assert det.seen, f"{robot} does not see {name} ({det.pixels} px)"
        assert np.linalg.norm(det.location - truth) < 0.02, f"{name} located {det.location} vs {truth}"
        assert np.linalg.norm(det.centroid - truth) < 0.04
        assert np.all(det.extent <= np.asarray(SCENARIO.objects[name].size) * 1.5 + 0.005)
    hidden = detect_objects(points, index, seg, header.labels, min_points=10_000)
    assert not any(d.seen for d in hidden.values()) and all(np.isnan(d.location).all() for d in hidden.values())


@pytest.mark.timeout(20)
@pytest.mark.parametrize("noise", [None, SensorNoise(seed=5)])
def test_crops_hold_the_object_and_no_table(scene: Scene, frames: dict[str, Frame], noise: SensorNoise | None) -> None:
    for robot in ROBOTS:
        header, depth, seg = frames[robot]
        points, index = _cloud(frames[robot], None if noise is None else noise.apply(depth, header.far))
        detections = detect_objects(points, index, seg, header.labels)
        crops = ObjectCrops().update(points, index, seg, detections, header.base.position, header.base.orientation)
        assert set(crops) == set(SCENARIO.objects)
        for name, crop in crops.items():
            assert crop.points.shape[1] == 3 and len(crop.points) > 0.8 * detections[name].pixels
            world = crop.to_world(crop.points)
            assert world[:, 2].min() > scene.table_top + 0.003, f"{robot}/{name}: table points in the crop"
            if len(crop.obstacles):
                assert crop.to_world(crop.obstacles)[:, 2].min() > scene.table_top + 0.003
            assert np.allclose(from_frame(crop.points, header.base.position, header.base.orientation), world)
            assert crop.table is not None and crop.table[2] > 0.99
    clean_h, _, clean_seg = frames["pr2"]
    points, index = _cloud(frames["pr2"])
    crops = ObjectCrops().update(points, index, clean_seg, detect_objects(points, index, clean_seg, clean_h.labels),
                                 clean_h.base.position, clean_h.base.orientation)
    cup = crops["cup"].to_world(crops["cup"].obstacles)
    assert len(cup) > 0, "the sugar next to the cup must show as an obstacle"


@pytest.mark.timeout(30)
def test_crop_follows_a_moved_object(fresh_scene: Scene) -> None:
    scene, crops = fresh_scene, ObjectCrops()
    body = scene.objects["cup"]
    for target in ((-0.12, -0.03), (0.28, 0.02), (0.15, -0.25)):
        z = scene.table_top + SCENARIO.objects["cup"].size[2] / 2
        p.resetBasePositionAndOrientation(body, (*target, z), (0, 0, 0, 1), physicsClientId=scene.client)
        header, depth, seg = render_head_camera(scene, "baxter", 0, 0.0)
        points, index = depth_to_points(depth, header.view_matrix, header.proj_matrix, header.near, header.far)
        out = crops.update(points, index, seg, detect_objects(points, index, seg, header.labels),
                           header.base.position, header.base.orientation)
        crop = out["cup"]
        centre = crop.to_world(crop.centre[None])[0]
        assert np.linalg.norm(centre - (*target, z)) < 0.02, f"crop at {centre}, cup at {target}"
        assert np.allclose(crops.centres["cup"], centre)
        world = crop.to_world(crop.points)
        assert np.linalg.norm(world[:, :2].mean(0) - target) < 0.03


@pytest.mark.timeout(10)
def test_frame_encoding_round_trip_and_malformed(frames: dict[str, Frame]) -> None:
    header, depth, seg = frames["baxter"]
    payload = encode_frame(header, depth, seg)
    h2, d2, s2 = decode_frame(payload)
    assert h2 == header and np.array_equal(d2, depth) and np.array_equal(s2, seg)
    assert d2.dtype == np.float32 and s2.dtype == np.int32 and d2.flags.writeable
    head_len = struct.unpack_from("<I", payload)[0]
    bad: list[bytes] = [
        b"", b"\x01\x00", payload[:3], payload[:4 + head_len - 1], payload[:4 + head_len],
        payload[:-1], payload + b"\x00", struct.pack("<I", 1 << 30) + payload[4:],
        struct.pack("<I", 5) + b"{nope" + payload[4 + head_len:],
        struct.pack("<I", 2) + b"[]" + payload[4 + head_len:],
        b"\xff\xfe\xfd\xfc" * 10,
    ]
    wrong = header.model_copy(update={"width": header.width + 1}).model_dump_json().encode()
    bad.append(struct.pack("<I", len(wrong)) + wrong + payload[4 + head_len:])
    bad_utf8 = b"\xff" * 8
    bad.append(struct.pack("<I", len(bad_utf8)) + bad_utf8)
    for junk in bad:
        with pytest.raises(ValueError):
            decode_frame(junk)
    with pytest.raises(ValueError):
        encode_frame(header, depth[:-1], seg)


def test_a_cameras_depth_noise_comes_from_the_scenario_and_the_seed(scene: Scene) -> None:
    """Each camera gets its configured noise, seeded by the --seed; no noise configured, none added."""
    from scenarios.schema import CameraSpec, DepthNoiseSpec
    from world.mirror import depth_noise

    noisy = CameraSpec(noise=DepthNoiseSpec(sigma0=0.002, sigma2=0.002, dropout=0.02))
    assert depth_noise(CameraSpec(), 0) is None
    _, depth, _ = render_head_camera(scene, "pr2", 1, 0.0)
    noises = [depth_noise(noisy, seed) for seed in (4, 4, 5)]
    runs = [n.apply(depth, 3.0) for n in noises if n is not None]
    assert len(runs) == 3
    seen = (depth > 0) & (depth < 2.9)
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])
    lost = seen & (runs[0] == 0)
    assert 0.01 < lost.sum() / seen.sum() < 0.03
    kept = seen & ~lost
    assert 0.001 < float(np.std(runs[0][kept] - depth[kept])) < 0.01


@pytest.mark.timeout(60)
def test_a_resting_object_hidden_behind_something_keeps_the_grasp_of_its_better_view(fresh_scene: Scene) -> None:
    """An arm passing in front of a resting cup hides most of it: the half-turn completion of what is left is off
    by centimetres, so the grasp module must keep the grasp it found in the full view; once the cup moves, the
    poorer view counts again."""
    from bus.messages import Pose
    from grasping.module import Frame as ModuleFrame
    from grasping.module import GraspScorer

    scene = fresh_scene
    cid = scene.client
    poses = {n: p.getBasePositionAndOrientation(b, physicsClientId=cid) for n, b in scene.objects.items()}
    world = WorldState(seq=1, sim_time=0.0, effectors={},
                       objects={n: Pose(position=pos, orientation=orn) for n, (pos, orn) in poses.items()})
    scorer = GraspScorer(SCENARIO, "baxter", reach=None, seed=3)

    def score(seq: int, state: WorldState):
        frame = ModuleFrame(*render_head_camera(scene, "baxter", seq, 0.0))
        return scorer.score_frame(frame, state).objects["cup"]

    full = score(1, world)
    assert full.score > 50 and full.grasp is not None
    camera = np.asarray(render_head_camera(scene, "baxter", 2, 0.0)[0].camera.position)
    cup = np.asarray(poses["cup"][0])
    screen = cup + 0.3 * (camera - cup)  # the teapot floats in the line of sight, as an arm would pass
    p.resetBasePositionAndOrientation(scene.objects["teapot"], screen.tolist(), (0, 0, 0, 1), physicsClientId=cid)
    hidden = score(2, world)
    assert hidden.grasp == full.grasp and hidden.score == full.score

    (x, y, z), orn = poses["cup"]
    on_its_side = Pose(position=(x, y, z), orientation=(0.7071068, 0, 0, 0.7071068))
    tipped = world.model_copy(update={"objects": {**world.objects, "cup": on_its_side}})
    assert score(3, tipped).grasp != full.grasp  # tipped where it stood: what is seen now is all there is
    aside = Pose(position=(x + 0.05, y, z), orientation=orn)
    moved = world.model_copy(update={"objects": {**world.objects, "cup": aside}})
    assert score(4, moved).grasp != full.grasp


def test_a_view_a_parked_arm_hides_a_fifth_of_is_not_trusted_for_a_resting_object() -> None:
    """An arm parked above its last goal hides 15-40 % of a neighbouring object: for an object at rest a view
    missing a fifth or more of its best view's points keeps the better view's grasp; a view nearly as full counts."""
    from bus.messages import ObjectGrasp, Pose
    from grasping.module import GraspScorer

    scorer = GraspScorer(SCENARIO, "baxter", reach=None, seed=3)
    at = np.array([0.1, 0.2, 0.67])
    world = WorldState(seq=1, sim_time=0.0, effectors={},
                       objects={"cup": Pose(position=tuple(at), orientation=(0, 0, 0, 1))})
    assert not scorer._hidden("cup", 400, at, world)  # the best view so far
    scorer.last["cup"] = ObjectGrasp(object="cup", score=90.0)
    for hidden in (0.2, 0.3, 0.4):
        assert scorer._hidden("cup", int(400 * (1 - hidden)), at, world), hidden
    assert not scorer._hidden("cup", 380, at, world)  # 5 % fewer points: noise, not an arm in the way
    assert not scorer._hidden("cup", 400, at, world)  # as full as the best view
