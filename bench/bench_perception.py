"""Perception cost figures: head-camera render, depth to cloud, detection, crops with table removal, and the
camera frame's wire size and encode/decode time (medians over repeats)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import pybullet as p

from bus.messages import decode_frame, encode_frame
from perception.cloud import SensorNoise, depth_to_points
from perception.crops import ObjectCrops
from perception.detect import detect_objects
from scenarios.schema import load_scenario, resolve
from world.camera import render_head_camera
from world.scene import Scene, build_scene

REPEATS = 15


def median_ms(fn: Callable[[], object], repeats: int = REPEATS) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def robot_line(scene: Scene, robot: str) -> str:
    """One robot's figures at its scenario camera resolution, as one printed line."""
    spec = scene.robots[robot].spec.camera
    render = median_ms(lambda: render_head_camera(scene, robot, 0, 0.0), repeats=7)
    header, depth, seg = render_head_camera(scene, robot, 0, 0.0)
    noise = SensorNoise(seed=0)
    noisy_ms = median_ms(lambda: noise.apply(depth, header.far))
    cloud_ms = median_ms(
        lambda: depth_to_points(depth, header.view_matrix, header.proj_matrix, header.near, header.far)
    )
    points, index = depth_to_points(depth, header.view_matrix, header.proj_matrix, header.near, header.far)
    detect_ms = median_ms(lambda: detect_objects(points, index, seg, header.labels))
    detections = detect_objects(points, index, seg, header.labels)
    crops = ObjectCrops()
    crop_ms = median_ms(
        lambda: crops.update(points, index, seg, detections, header.base.position, header.base.orientation)
    )
    payload = encode_frame(header, depth, seg)
    encode_ms = median_ms(lambda: encode_frame(header, depth, seg))
    decode_ms = median_ms(lambda: decode_frame(payload))
    seen = sum(d.seen for d in detections.values())
    return (
        f"  {robot:7s} {spec.width}x{spec.height}: render {render:6.1f} ms | noise {noisy_ms:5.2f} ms | "
        f"depth->cloud {cloud_ms:5.2f} ms ({len(points)} pts) | "
        f"detect {detect_ms:5.2f} ms ({seen}/{len(detections)} seen) | "
        f"crops+plane {crop_ms:5.2f} ms | frame {len(payload) / 1024:.0f} KiB, encode {encode_ms:5.2f} ms, "
        f"decode {decode_ms:5.2f} ms"
    )


def main() -> None:
    scenario = load_scenario(resolve("multi-robot-1"))
    client = p.connect(p.DIRECT)
    scene = build_scene(scenario, client)
    try:
        print(f"perception, {scenario.name}, medians of {REPEATS}")
        for robot in scene.robot_names:
            print(robot_line(scene, robot))
        big = scene.robots["pr2"].spec.camera.model_copy(update={"width": 640, "height": 480})
        big_ms = median_ms(lambda: render_head_camera(scene, "pr2", 0, 0.0, big), repeats=5)
        print(f"  pr2     640x480: render {big_ms:6.1f} ms")
    finally:
        p.disconnect(client)

if __name__ == "__main__":
    main()
