"""Mesh objects (``shape: mesh``): measured from their files, built by the world resting on the table, drawn in the
recording as meshes, scored by the grasp module on what its camera saw, and picked and placed in physics."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
import yaml

from bus.recording import Recording, world_object
from grasping import module
from grasping.candidates import HandModel
from grasping.module import Frame, GraspScorer
from grasping.nominal import nominal_grasp
from grasping.sight import View, pad_certainty
from scenarios.goals import REST_Z_TOL, at_goal, rest_height, tilt_deg, upright
from scenarios.schema import Scenario, ScenarioError, load_scenario, parse_scenario
from tests.rrd import entity_rows
from world.camera import render_head_camera
from world.geometry import width_along
from world.meshes import measure, resolve
from world.motion import IKSolver, pick_and_place, run_to_end
from world.scene import Scene, build_scene
from world.scene_log import SceneLog

ROOT = Path(__file__).resolve().parent
SCENARIO_FILE = ROOT / "scenarios" / "mesh-objects.yaml"
SCENARIO: Scenario = load_scenario(SCENARIO_FILE)
CUBE_OBJ = "\n".join([
    *(f"v {x} {y} {z}" for x in (0, 1) for y in (0, 1) for z in (0, 1)),
    "f 1 3 4 2", "f 5 6 8 7", "f 1 2 6 5", "f 3 7 8 4", "f 1 5 7 3", "f 2 4 8 6",
]) + "\n"


@pytest.fixture(scope="module")
def scene() -> Iterator[Scene]:
    client = p.connect(p.DIRECT)
    try:
        yield build_scene(SCENARIO, client, settle_steps=240)
    finally:
        p.disconnect(client)


@pytest.mark.timeout(30)
def test_a_mesh_is_measured_about_its_bounding_box_centre_at_its_scale() -> None:
    whole = measure(resolve("objects/mug.urdf"))
    small = measure(resolve("objects/mug.urdf"), 0.7)
    assert np.allclose(small.extents, 0.7 * np.asarray(whole.extents))
    v = small.collision.vertices
    assert np.allclose(v.min(axis=0) + v.max(axis=0), 0.0, atol=1e-9)
    assert len(small.collision.parts) == 6 and len(small.visual.parts) == 1  # mug_col.obj's hulls; mug.obj
    lying = measure(resolve("duck_vhacd.urdf"))
    standing = measure(resolve("duck_vhacd.urdf"), 1.0, (90.0, 0.0, 0.0))
    assert standing.extents == pytest.approx((lying.extents[0], lying.extents[2], lying.extents[1]), abs=1e-9)


@pytest.mark.timeout(30)
def test_a_meshs_width_along_a_direction_spans_its_vertices() -> None:
    mug = SCENARIO.objects["mug"]
    assert mug.shape == "mesh" and not mug.symmetric
    assert width_along(mug, (0, 0, 0, 1), (1, 0, 0)) == pytest.approx(mug.size[0])
    turned = (0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4))
    assert width_along(mug, turned, (1, 0, 0)) == pytest.approx(mug.size[1])  # the handle's way


@pytest.mark.timeout(60)
def test_mesh_objects_rest_upright_on_the_table(scene: Scene) -> None:
    for name, body in scene.objects.items():
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=scene.client)
        lowest = p.getAABB(body, -1, physicsClientId=scene.client)[0][2]
        assert tilt_deg(orn) < 3.0, name
        assert abs(pos[2] - rest_height(SCENARIO, name)) < REST_Z_TOL / 4, name
        assert abs(lowest - scene.table_top) < 0.004, name
        assert np.hypot(pos[0] - SCENARIO.objects[name].start[0], pos[1] - SCENARIO.objects[name].start[1]) < 0.005


@pytest.mark.timeout(60)
def test_the_planners_obstacle_is_the_worlds_collision_shape(scene: Scene) -> None:
    ik = IKSolver(scene)
    try:
        poses = scene.object_poses()
        ik.place_obstacles(poses)
        for name, body in scene.objects.items():
            world_box = np.asarray(p.getAABB(body, -1, physicsClientId=scene.client))
            planner_box = np.asarray(p.getAABB(ik.obstacles[name], -1, physicsClientId=ik.client))
            assert np.allclose(world_box, planner_box, atol=1e-4), name
    finally:
        ik.close()


@pytest.mark.timeout(60)
def test_a_mesh_object_is_recorded_as_its_mesh(scene: Scene, tmp_path: Path) -> None:
    rrd = tmp_path / "part.rrd"
    recording = Recording("test-run", [str(rrd)], "world")
    SceneLog(scene, None, recording).statics()
    recording.close()
    rows = entity_rows(rrd)
    for name, spec in SCENARIO.objects.items():
        columns = {key for row in rows[world_object(name)] for key in row}
        assert "Mesh3D:vertex_positions" in columns and "Mesh3D:triangle_indices" in columns, columns
        drawn = np.concatenate([np.asarray(row["Mesh3D:vertex_positions"]).reshape(-1, 3)
                                for row in rows[world_object(name)] if "Mesh3D:vertex_positions" in row])
        assert spec.geometry is not None and len(drawn) == len(spec.geometry.visual.vertices)


@pytest.mark.timeout(90)
def test_the_grasp_module_scores_the_mug_from_a_rendered_frame(scene: Scene) -> None:
    scorer = GraspScorer(SCENARIO, "pr2", reach=None, seed=1)
    scores = scorer.score_frame(Frame(*render_head_camera(scene, "pr2", 1, 0.0)))
    mug = scores.objects["mug"]
    assert mug.score > 0 and mug.grasp is not None, mug
    pos, _ = p.getBasePositionAndOrientation(scene.objects["mug"], physicsClientId=scene.client)
    assert np.linalg.norm(np.subtract(mug.grasp.position, pos)) < 0.06


@pytest.mark.timeout(90)
def test_only_an_object_called_symmetric_is_completed_by_a_half_turn(scene: Scene,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    completed: list[int] = []
    real = module.complete_by_half_turn

    def counted(points: np.ndarray) -> np.ndarray:
        completed.append(len(points))
        return real(points)

    monkeypatch.setattr(module, "complete_by_half_turn", counted)
    frame = Frame(*render_head_camera(scene, "pr2", 1, 0.0))
    GraspScorer(SCENARIO, "pr2", reach=None, seed=1).score_frame(frame, only=["mug"])
    assert completed == []
    symmetric = SCENARIO.model_copy(update={"objects": {
        **SCENARIO.objects, "mug": SCENARIO.objects["mug"].model_copy(update={"symmetric": True})}})
    GraspScorer(symmetric, "pr2", reach=None, seed=1).score_frame(frame, only=["mug"])
    assert len(completed) == 1


@pytest.mark.timeout(30)
def test_a_jaw_closing_behind_the_seen_surface_is_unknown() -> None:
    """The front half of a 6 cm cylinder as a camera on -x sees it: jaws closing across the sight line sweep seen
    space (certain); jaws closing along it, the far one behind the cylinder, do not."""
    phi = np.linspace(np.pi / 2, 1.5 * np.pi, 120)
    z = np.linspace(-0.03, 0.03, 61)
    ring = np.column_stack([0.03 * np.cos(phi), 0.03 * np.sin(phi)])
    seen = np.array([[x, y, h] for x, y in ring for h in z])
    camera = np.array([-0.8, 0.0, 0.0])
    view = View.of(seen, camera, pitch=0.0015)
    hand = HandModel(max_opening=0.08)
    down = np.array([0.0, 0.0, -1.0])
    across = np.column_stack([np.cross([0.0, 1.0, 0.0], down), [0.0, 1.0, 0.0], down])  # closing along y
    along = np.column_stack([np.cross([1.0, 0.0, 0.0], down), [1.0, 0.0, 0.0], down])  # closing along x
    centres = np.zeros((2, 3))  # the pads within the cylinder's height
    certainty = pad_certainty(view, centres, np.stack([across, along]), np.full(2, 0.03), np.full(2, -0.03), hand)
    assert certainty[0] == pytest.approx(1.0)
    assert certainty[1] < 0.2


@pytest.mark.timeout(120)
def test_the_panda_picks_and_places_the_mug() -> None:
    client = p.connect(p.DIRECT)
    own = build_scene(SCENARIO, client, settle_steps=240)
    ik = IKSolver(own)
    try:
        pos, orn = p.getBasePositionAndOrientation(own.objects["mug"], physicsClientId=client)
        team, spec = SCENARIO.robot("baxter"), SCENARIO.objects["mug"]
        grasp = nominal_grasp(pos, orn, spec, team.gripper, team.base, own.table_top)
        (result,) = run_to_end(own, [pick_and_place(own, ik, "baxter", "mug", grasp, (*spec.goal, own.table_top))])
        assert result.outcome == "placed", result.detail
        pos, orn = p.getBasePositionAndOrientation(own.objects["mug"], physicsClientId=client)
        assert at_goal(SCENARIO, "mug", pos, orn)
    finally:
        ik.close()
        p.disconnect(client)


def _write(tmp_path: Path, mug: dict) -> Path:
    doc = yaml.safe_load(SCENARIO_FILE.read_text(encoding="utf-8"))
    doc["objects"]["mug"] = mug
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


MUG = {"shape": "mesh", "mesh": "objects/mug.urdf", "mass": 0.2, "start": [0.0, 0.0], "goal": [0.3, 0.1]}


@pytest.mark.timeout(30)
@pytest.mark.parametrize("change,field,problem", [
    ({"mesh": "objects/no-such-mug.urdf"}, "objects.mug.mesh", "no file 'objects/no-such-mug.urdf' in "),
    ({"mesh": "objects/mug.stl"}, "objects.mug.mesh", "'objects/mug.stl' is neither a .urdf nor an .obj file"),
    ({"mesh": None}, "objects.mug.mesh", "a mesh object needs mesh: a URDF or OBJ file"),
    ({"size": [0.08, 0.12, 0.05]}, "objects.mug.size", "is not the mesh's measured extents"),
    ({"shape": "box", "size": [0.05, 0.05, 0.05]}, "objects.mug.mesh", "a box takes no mesh, scale or mesh_rpy"),
    ({"scale": -1}, "objects.mug.scale", "greater than 0"),
    ({"shape": "box", "mesh": None, "size": [0.05, 0.05, 0.05], "round": True}, "objects.mug.round",
     "a box is not round"),
])
def test_a_bad_mesh_object_is_one_line_naming_file_field_and_problem(
    tmp_path: Path, change: dict, field: str, problem: str,
) -> None:
    path = _write(tmp_path, {**MUG, **change})
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert len(msg.splitlines()) == 1 and msg.startswith(f"{path}: {field}: "), msg
    assert problem in msg, msg


@pytest.mark.timeout(30)
def test_a_mesh_beside_the_scenario_is_found_and_measured(tmp_path: Path) -> None:
    (tmp_path / "cube.obj").write_text(CUBE_OBJ, encoding="utf-8")
    scenario = load_scenario(_write(tmp_path, {**MUG, "mesh": "cube.obj", "scale": 0.05, "symmetric": True}))
    spec = scenario.objects["mug"]
    assert spec.size == pytest.approx((0.05, 0.05, 0.05)) and spec.symmetric
    assert Path(str(spec.mesh)) == (tmp_path / "cube.obj").resolve()
    given = load_scenario(_write(tmp_path, {**MUG, "mesh": "cube.obj", "scale": 0.05, "size": [0.051, 0.05, 0.05]}))
    assert given.objects["mug"].size == (0.051, 0.05, 0.05)


@pytest.mark.timeout(30)
def test_a_round_mesh_is_upright_any_way_up_and_no_other_is() -> None:
    data = SCENARIO.model_dump()
    data["objects"]["ball"] = {**MUG, "mesh": "soccerball.obj", "scale": 0.06, "symmetric": True, "round": True}
    data["objects"]["mug"].pop("size")
    sc = parse_scenario(data, "round.yaml")
    on_its_side = (0.7071, 0.0, 0.0, 0.7071)
    assert sc.objects["ball"].rolls and upright(sc, "ball", on_its_side)
    assert not sc.objects["mug"].rolls and not upright(sc, "mug", on_its_side)
