"""The corridor box: the paper's dimensions along start -> goal."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.motion.corridor import Corridor


def test_paper_box_dimensions_and_orientation() -> None:
    a, b = np.array([0.5, 0.2, 1.0]), np.array([1.5, -0.3, 1.2])
    c = Corridor.between(a, b)
    length = np.linalg.norm(b - a)
    np.testing.assert_allclose(c.half_extents_m, [0.5 * length + 0.25, 0.5, 0.5])
    np.testing.assert_allclose(c.T_world_box[:3, 3], 0.5 * (a + b))
    R = c.T_world_box[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R[:, 0], (b - a) / length)
    assert abs(R[2, 1]) < 1e-12  # the box's y axis is horizontal
    assert c.contains(a) and c.contains(b)
    u = (b - a) / length
    assert c.contains(b + 0.24 * u) and not c.contains(b + 0.26 * u)
    side = R[:, 1]
    assert c.contains(a + 0.49 * side) and not c.contains(a + 0.51 * side)
    assert not c.contains(a + 0.49 * side, inset_m=0.02)
    assert c.excursion_m(a + 0.6 * side) == pytest.approx(0.1)
    assert c.excursion_m(a) == 0.0


def test_vertical_and_degenerate_corridors() -> None:
    v = Corridor.between([1, 0, 1], [1, 0, 1.5])
    assert v.contains([1.4, 0.4, 1.2]) and not v.contains([1.6, 0, 1.2])
    point = Corridor.between([1, 0, 1], [1, 0, 1])
    np.testing.assert_allclose(point.half_extents_m, [0.25, 0.5, 0.5])
    flags = point.contains(np.array([[1, 0, 1], [2, 0, 1]]))
    assert flags.tolist() == [True, False]
    with pytest.raises(ValueError, match="half_width_m"):
        Corridor.between([0, 0, 0], [1, 0, 0], half_width_m=0.0)
