"""The MJCF cell model: frames equal the FK, names are stable, the home pose is collision-free."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rapid.cell.mjcf import JOINT_NAMES, PartGeom, build_cell_mjcf
from rapid.cell.spec import BatterySpec, CellSpec, ToolSpec
from rapid.geometry import Pose
from rapid.kinematics.fk import fk_tcp, forward_kinematics

FRAMES = ("gantry", "ur_base", "link1", "link2", "link3", "link4", "link5", "link6", "tool0")
FRAMES += ("tcp", "camera")


def _model(spec: CellSpec, **kw) -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_string(build_cell_mjcf(spec, **kw))
    return m, mujoco.MjData(m)


def _body_T(m: mujoco.MjModel, d: mujoco.MjData, name: str) -> np.ndarray:
    b = m.body(name).id
    T = np.eye(4)
    T[:3, :3] = d.xmat[b].reshape(3, 3)
    T[:3, 3] = d.xpos[b]
    return T


@pytest.mark.parametrize("extension", ["6in", "2.5in"])
def test_body_frames_equal_forward_kinematics(extension: str) -> None:
    spec = CellSpec(tool=ToolSpec(extension=extension))
    m, d = _model(spec)
    rng = np.random.default_rng(1)
    for q in rng.uniform(spec.q_lower, spec.q_upper, size=(50, 7)):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        frames = forward_kinematics(spec, q)
        for name in FRAMES:
            np.testing.assert_allclose(_body_T(m, d, name), frames[name], atol=1e-9, err_msg=name)


def test_joint_names_order_and_limits() -> None:
    spec = CellSpec.default()
    m, _ = _model(spec)
    assert m.nq == 7
    assert [m.joint(i).name for i in range(m.njnt)] == list(JOINT_NAMES)
    np.testing.assert_allclose(m.jnt_range[:, 0], spec.q_lower)
    np.testing.assert_allclose(m.jnt_range[:, 1], spec.q_upper)


def test_home_is_collision_free_and_pushing_into_the_pack_is_not() -> None:
    spec = CellSpec.default()
    m, d = _model(spec)
    d.qpos[:] = spec.q_home()
    mujoco.mj_forward(m, d)
    assert d.ncon == 0, [(m.geom(c.geom1).name, m.geom(c.geom2).name) for c in d.contact]
    # Raise the pack so that its top is 3 cm above the socket tip at home.
    z_top = fk_tcp(spec, spec.q_home())[2, 3] + 0.03
    z_table = z_top - spec.battery.size_m[2]
    raised = spec.model_copy(
        update={
            "battery": BatterySpec(
                placement=Pose.from_xyz(1.05, 0.0, z_table), table_height_m=z_table
            )
        }
    )
    m, d = _model(raised)
    d.qpos[:] = spec.q_home()
    mujoco.mj_forward(m, d)
    pairs = {frozenset((m.geom(c.geom1).name, m.geom(c.geom2).name)) for c in d.contact}
    assert frozenset(("tool_socket", "battery_cover")) in pairs


def test_cover_flag_and_parts() -> None:
    spec = CellSpec.default()
    parts = [PartGeom("screw_1", (1.0, 0.2, 0.86)), PartGeom("nut_2", (1.2, -0.2, 0.86))]
    m, _ = _model(spec, parts=parts, cover=False)
    names = {m.geom(i).name for i in range(m.ngeom)}
    assert "battery_cover" not in names
    assert {"part/screw_1", "part/nut_2", "battery_body", "table", "arch_rail"} <= names
    m2, _ = _model(spec)
    assert "battery_cover" in {m2.geom(i).name for i in range(m2.ngeom)}
    # The pack's outline (body + cover) is the spec's size, on the table.
    top = max(
        m2.geom_pos[i][2] + m2.geom_size[i][2]
        for i in range(m2.ngeom)
        if m2.geom(i).name == "battery_cover"
    )
    assert top == pytest.approx(spec.battery.size_m[2])


def test_bad_parts_are_rejected() -> None:
    spec = CellSpec.default()
    with pytest.raises(ValueError, match="duplicate part name 'a'"):
        build_cell_mjcf(spec, parts=[PartGeom("a", (1, 0, 1)), PartGeom("a", (1, 0, 1))])
    with pytest.raises(ValueError, match=r"parts\['b'\]\.p_world"):
        build_cell_mjcf(spec, parts=[PartGeom("b", (1, float("nan"), 1))])
