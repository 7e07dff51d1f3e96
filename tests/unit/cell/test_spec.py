"""CellSpec: defaults, TOML round trip, validation errors naming the path, URDF vs FK."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.cell.toml_io import loads_cell
from rapid.cell.urdf import JOINT_NAMES, to_urdf
from rapid.errors import ConfigError
from rapid.kinematics.fk import forward_kinematics


def test_default_matches_published_ur16e_dh():
    spec = CellSpec.default()
    dh = spec.arm.dh_array()
    np.testing.assert_allclose(dh[:, 0], [0.1807, 0, 0, 0.17415, 0.11985, 0.11655])
    np.testing.assert_allclose(dh[:, 1], [0, -0.4784, -0.36, 0, 0, 0])
    assert spec.gantry.travel_m == pytest.approx(2.1)
    assert spec.tool.extension_length_m == pytest.approx(0.1524)


def test_toml_round_trip(tmp_path):
    spec = CellSpec.default().model_copy(update={"name": "lab-b"})
    path = tmp_path / "cell.toml"
    spec.save(str(path))
    again = CellSpec.load(str(path))
    assert again == spec
    assert again.name == "lab-b"


@pytest.mark.parametrize(
    ("toml", "path_fragment"),
    [
        ("[gantry]\ntravel_m = -1\n", "gantry.travel_m"),
        ('[gantry]\ntravel_m = "long"\n', "gantry.travel_m"),
        ('[tool]\nextension = "9in"\n', "tool.extension"),
        ("[arm]\njoint_lower = [0, 0]\n", "arm"),
        ("[battery.placement.orientation]\nx = 1\ny = 1\nz = 0\nw = 0\n", "battery.placement"),
        ("[workspace.min]\nx = 5\ny = 0\nz = 0\n", "workspace"),
        ("[nonsense]\na = 1\n", "nonsense"),
        ("this is not toml", "not valid TOML"),
    ],
)
def test_invalid_cell_names_the_field(toml, path_fragment):
    with pytest.raises(ConfigError) as err:
        loads_cell(toml, source="cell.toml")
    assert path_fragment in str(err.value)


def test_workspace_violation_names_axis():
    ws = CellSpec.default().workspace
    assert ws.violation(np.array([1.0, 0.0, 1.0])) is None
    msg = ws.violation(np.array([1.0, 0.0, 5.0]))
    assert msg is not None and "z = 5.0000" in msg
    assert ws.violation(np.array([np.nan, 0, 1])) is not None


def test_urdf_matches_spec_fk_with_independent_parser(tmp_path):
    yourdfpy = pytest.importorskip("yourdfpy")
    spec = CellSpec.default()
    path = tmp_path / "cell.urdf"
    path.write_text(to_urdf(spec))
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert tuple(robot.actuated_joint_names) == JOINT_NAMES
    rng = np.random.default_rng(7)
    for _ in range(25):
        q = rng.uniform(spec.q_lower, spec.q_upper)
        robot.update_cfg(q)
        frames = forward_kinematics(spec, q)
        for name in ("gantry", "ur_base", *(f"link{i}" for i in range(1, 7)), "tcp", "camera"):
            T_urdf = robot.get_transform(name, "world")
            np.testing.assert_allclose(T_urdf[:3, 3], frames[name][:3, 3], atol=1e-9, rtol=0)
            np.testing.assert_allclose(T_urdf[:3, :3], frames[name][:3, :3], atol=1e-9, rtol=0)


def test_tcp_points_along_tool0_x():
    """The nut-runner's torque axis is perpendicular to the last joint (tool0 z)."""
    T = CellSpec.default().T_tool0_tcp()
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)
    assert abs(T[:3, 2] @ np.array([0, 0, 1.0])) < 1e-12


def test_home_points_socket_down():
    spec = CellSpec.default()
    T = forward_kinematics(spec, spec.q_home())["tcp"]
    assert math.isclose(T[2, 2], -1.0, abs_tol=1e-3)
    assert spec.within_limits(spec.q_home())
