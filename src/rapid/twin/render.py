"""Off-screen RGB-D rendering of a `TwinScene` from any camera pose, with pinhole intrinsics.

`Renderer(scene).render(T_world_camera)` draws the colour image, the ideal metric depth aligned to
it (distance along the optical axis, the same convention as a RealSense's aligned depth) and a
segmentation into the scene's owners (`"part:<id>"`, `"cover"`, ...). The camera frame is the
optical frame (z forward, x right, y down); MuJoCo's cameras look along -z with y up, so the
render camera is set to `T_world_camera @ diag(1, -1, -1)`. Intrinsics (fx, fy, cx, cy, size) are
honoured exactly, principal point included; a smaller image is drawn with `intrinsics.scaled(...)`
or `scale_intrinsics`.

The depth is ideal: noise, dropouts and ghosts are `rapid.twin.sensor`'s job.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rapid.cell.spec import CameraIntrinsics
from rapid.errors import ValidationError
from rapid.geometry import matrix_to_quat
from rapid.twin.scene import HIDDEN_GROUP, ROBOT_GROUP, TwinScene, mujoco

__all__ = ["RenderedView", "Renderer", "scale_intrinsics", "project", "deproject"]

_OPTICAL_TO_MUJOCO = np.diag([1.0, -1.0, -1.0])
_PITCH_M = 1e-5  # virtual pixel pitch: only ratios matter to MuJoCo's frustum


def scale_intrinsics(intrinsics: CameraIntrinsics, width: int, height: int) -> CameraIntrinsics:
    """The same camera at another resolution (focal lengths and principal point scaled)."""
    sx = width / intrinsics.width
    sy = height / intrinsics.height
    return intrinsics.model_copy(
        update=dict(
            width=int(width),
            height=int(height),
            fx=intrinsics.fx * sx,
            fy=intrinsics.fy * sy,
            cx=(intrinsics.cx + 0.5) * sx - 0.5,
            cy=(intrinsics.cy + 0.5) * sy - 0.5,
        )
    )


def project(intrinsics: CameraIntrinsics, T_world_camera: np.ndarray, p_world) -> np.ndarray:
    """Pixel coordinates (u, v) of world point(s) `(..., 3)` and their depth z: `(..., 3)` [px, m].
    Pixel (0, 0) is the centre of the top-left pixel."""
    p = np.asarray(p_world, dtype=float)
    T = np.linalg.inv(np.asarray(T_world_camera, dtype=float))
    pc = p @ T[:3, :3].T + T[:3, 3]
    z = pc[..., 2]
    u = intrinsics.fx * pc[..., 0] / z + intrinsics.cx
    v = intrinsics.fy * pc[..., 1] / z + intrinsics.cy
    return np.stack([u, v, z], axis=-1)


def deproject(
    intrinsics: CameraIntrinsics, T_world_camera: np.ndarray, u, v, depth_m
) -> np.ndarray:
    """World point(s) `(..., 3)` of pixel(s) (u, v) at depth(s) `depth_m` along the optical axis."""
    u, v, z = (np.asarray(a, dtype=float) for a in (u, v, depth_m))
    x = (u - intrinsics.cx) / intrinsics.fx * z
    y = (v - intrinsics.cy) / intrinsics.fy * z
    pc = np.stack([x, y, z], axis=-1)
    T = np.asarray(T_world_camera, dtype=float)
    return pc @ T[:3, :3].T + T[:3, 3]


@dataclass(frozen=True)
class RenderedView:
    """One rendered view. color (H, W, 3) uint8 RGB (None if not drawn); depth_m (H, W) float32
    ideal depth along the optical axis [m] (None if not drawn); segmentation (H, W) int32 indices
    into `owners`, -1 where nothing was drawn (None if not drawn). The segmentation is GROUND
    TRUTH (for tests, datasets and the sensor model), not something a real camera gives."""

    color: np.ndarray | None
    depth_m: np.ndarray | None
    segmentation: np.ndarray | None
    owners: list[str]
    intrinsics: CameraIntrinsics
    T_world_camera: np.ndarray
    meta: dict = field(default_factory=dict)

    def mask(self, owner: str) -> np.ndarray:
        """Pixels of one owner (`"part:<id>"`, `"cover"`, ...); all False if it is not in view."""
        if self.segmentation is None:
            raise ValidationError("rendered without segmentation", path="segmentation")
        try:
            i = self.owners.index(owner)
        except ValueError:
            return np.zeros(self.segmentation.shape, dtype=bool)
        return self.segmentation == i

    def visible_parts(self, min_pixels: int = 1) -> dict[str, int]:
        """Part id -> number of pixels where the part's body is the nearest surface."""
        if self.segmentation is None:
            raise ValidationError("rendered without segmentation", path="segmentation")
        seg = self.segmentation[self.segmentation >= 0]
        counts = np.bincount(seg, minlength=len(self.owners))
        return {
            name.split(":", 1)[1]: int(n)
            for name, n in zip(self.owners, counts, strict=True)
            if name.startswith("part:") and n >= min_pixels
        }


class Renderer:
    """Draws a `TwinScene` off-screen (EGL or OSMesa on the CPU).

    Args:
        scene: the scene (it is `sync()`ed before each render).
        intrinsics: image size and pinhole model (default: the spec's camera).
    """

    def __init__(self, scene: TwinScene, intrinsics: CameraIntrinsics | None = None) -> None:
        self.scene = scene
        self.intrinsics = intrinsics or scene.spec.camera.intrinsics
        m = scene.model
        w, h = self.intrinsics.width, self.intrinsics.height
        if w > m.vis.global_.offwidth or h > m.vis.global_.offheight:
            raise ValidationError(
                f"{w}x{h} exceeds the scene's off-screen buffer "
                f"{m.vis.global_.offwidth}x{m.vis.global_.offheight}; build the scene with a "
                "larger SceneOptions.offscreen_size",
                path="intrinsics",
            )
        self._renderer = mujoco.Renderer(m, height=h, width=w)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[HIDDEN_GROUP] = 0

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _place_camera(self, T_world_camera: np.ndarray) -> None:
        m, d = self.scene.model, self.scene.data
        cid = self.scene.camera_id
        intr = self.intrinsics
        R = T_world_camera[:3, :3] @ _OPTICAL_TO_MUJOCO
        x, y, z, w = matrix_to_quat(R)
        m.cam_pos[cid] = T_world_camera[:3, 3]
        m.cam_quat[cid] = (w, x, y, z)
        m.cam_resolution[cid] = (intr.width, intr.height)
        m.cam_sensorsize[cid] = (intr.width * _PITCH_M, intr.height * _PITCH_M)
        # MuJoCo's principal point is an offset of the frustum from the image centre, in sensor
        # length, with the opposite sign of the pixel offset on both axes (measured by
        # tests/integration/twin/test_twin_render.py::test_principal_point_and_scaled_intrinsics;
        # pixel centres at integer coordinates, image y down)
        m.cam_intrinsic[cid] = (
            intr.fx * _PITCH_M,
            intr.fy * _PITCH_M,
            -(intr.cx + 0.5 - 0.5 * intr.width) * _PITCH_M,
            (0.5 * intr.height - intr.cy - 0.5) * _PITCH_M,
        )
        mujoco.mj_camlight(m, d)

    def render(
        self,
        T_world_camera: np.ndarray,
        *,
        color: bool = True,
        depth: bool = True,
        segmentation: bool = True,
        show_robot: bool = True,
    ) -> RenderedView:
        """Render from the optical frame `T_world_camera` (4x4, `world`)."""
        if self._renderer is None:
            raise ValidationError("renderer is closed", path="renderer")
        T = np.asarray(T_world_camera, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValidationError("needs a finite 4x4 transform", path="T_world_camera")
        with self.scene.lock:
            return self._render_locked(T, color, depth, segmentation, show_robot)

    def _render_locked(self, T, color, depth, segmentation, show_robot) -> RenderedView:
        self.scene.sync()
        self._place_camera(T)
        self._option.geomgroup[ROBOT_GROUP] = int(show_robot)
        r = self._renderer
        r.update_scene(self.scene.data, camera=self.scene.camera_id, scene_option=self._option)
        rgb = dep = seg = None
        if color:
            rgb = r.render().copy()
        if depth:
            r.enable_depth_rendering()
            dep = r.render().astype(np.float32, copy=True)
            r.disable_depth_rendering()
        if segmentation:
            r.enable_segmentation_rendering()
            raw = r.render()
            r.disable_segmentation_rendering()
            seg = np.full(raw.shape[:2], -1, dtype=np.int32)
            is_geom = (raw[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (raw[..., 0] >= 0)
            seg[is_geom] = self.scene.owner_of_geom[raw[..., 0][is_geom]]
        return RenderedView(
            color=rgb,
            depth_m=dep,
            segmentation=seg,
            owners=list(self.scene.owners),
            intrinsics=self.intrinsics,
            T_world_camera=T.copy(),
        )
