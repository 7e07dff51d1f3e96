"""rapid.twin: the digital twin — ground-truth world, MuJoCo scene, RGB-D rendering with a sensor
model, the twin camera and arm, scan views; the device simulators live in `rapid.twin.simulators`.

    from rapid.twin import World, TwinScene, Renderer, TwinCamera, TwinArm, scan_poses

    world = World.from_plan(spec, ioniq5(spec), seed=0)   # truth: world.ground_truth()
    with TwinCamera(spec, world) as camera:
        frame = camera.capture()                         # an RGBDFrame, like the real camera's

Names are imported lazily (MuJoCo and its GL context load only when a scene is built).
"""

from __future__ import annotations

import importlib

__all__ = [
    "World",
    "WorldConfig",
    "NominalPart",
    "PartState",
    "PartTruth",
    "GroundTruth",
    "TwinScene",
    "SceneOptions",
    "Renderer",
    "RenderedView",
    "project",
    "deproject",
    "scale_intrinsics",
    "SensorConfig",
    "SensorModel",
    "TwinCamera",
    "TwinArm",
    "ScanPose",
    "ScanPlan",
    "scan_poses",
    "overview_pose",
    "look_down",
    "solve_camera_pose",
    "depth_to_rgb",
    "NutRunnerCoupling",
]

_WHERE = {
    "World": "world",
    "WorldConfig": "world",
    "NominalPart": "world",
    "PartState": "world",
    "PartTruth": "world",
    "GroundTruth": "world",
    "TwinScene": "scene",
    "SceneOptions": "scene",
    "Renderer": "render",
    "RenderedView": "render",
    "project": "render",
    "deproject": "render",
    "scale_intrinsics": "render",
    "SensorConfig": "sensor",
    "SensorModel": "sensor",
    "TwinCamera": "camera",
    "TwinArm": "arm",
    "ScanPose": "scan",
    "ScanPlan": "scan",
    "scan_poses": "scan",
    "overview_pose": "scan",
    "look_down": "scan",
    "solve_camera_pose": "scan",
    "depth_to_rgb": "viz",
    "NutRunnerCoupling": "coupling",
}


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'rapid.twin' has no attribute {name!r}")
    return getattr(importlib.import_module(f"rapid.twin.{module}"), name)
