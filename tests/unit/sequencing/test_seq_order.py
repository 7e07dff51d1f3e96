"""`order_tasks` / `order_matrix`: input forms, depot handling, joint cost, hostile inputs."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.errors import ValidationError
from rapid.kinematics.fk import fk_tcp
from rapid.sequencing import (
    DEFAULT_SOLVER,
    JOINT_WEIGHTS,
    TaskOrder,
    euclidean_matrix,
    held_karp,
    joint_matrix,
    order_matrix,
    order_tasks,
)


@pytest.fixture(scope="module")
def spec() -> CellSpec:
    return CellSpec.default()


def _points(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0.0, 2.1, n), rng.uniform(-0.6, 0.6, n), np.full(n, 0.86)])


@pytest.mark.parametrize("solver", ["lkh", "ortools", "nearest", "exact"])
@pytest.mark.parametrize("closed", [False, True])
def test_every_solver_returns_a_permutation_and_its_true_length(solver: str, closed: bool) -> None:
    p = _points(1, 11)
    depot = np.array([1.0, 0.0, 1.2])
    result = order_tasks(p, depot, solver=solver, closed=closed, time_limit_s=0.05)
    assert isinstance(result, TaskOrder)
    assert sorted(result.order) == list(range(11))
    route = np.vstack([depot, p[list(result.order)], [depot] if closed else np.empty((0, 3))])
    assert result.length == pytest.approx(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())
    assert (result.solver, result.cost, result.closed) == (solver, "euclidean", closed)
    assert result.solve_s >= 0.0
    optimum = held_karp(euclidean_matrix(np.vstack([depot, p])), closed)[1]
    assert result.length >= optimum - 1e-9
    if solver in ("lkh", "exact"):
        assert result.length == pytest.approx(optimum, rel=1e-6)


def test_default_solver_is_lkh_and_result_unpacks() -> None:
    assert DEFAULT_SOLVER == "lkh"
    order, length = order_tasks(_points(2, 20), np.zeros(3))
    assert sorted(order) == list(range(20)) and length > 0


def test_depot_as_position_pose_or_configuration_agree(spec: CellSpec) -> None:
    p = _points(3, 15)
    q_home = spec.q_home()
    T_home = fk_tcp(spec, q_home)
    by_q = order_tasks(p, q_home, spec=spec)
    by_pose = order_tasks(p, T_home)
    by_point = order_tasks(p, T_home[:3, 3])
    assert by_q.order == by_pose.order == by_point.order
    assert by_q.length == pytest.approx(by_point.length, abs=1e-12)


def test_poses_order_by_their_positions() -> None:
    p = _points(4, 12)
    T = np.tile(np.eye(4), (12, 1, 1))
    T[:, :3, 3] = p
    assert order_tasks(T, np.zeros(3)).order == order_tasks(p, np.zeros(3)).order


def test_the_route_starts_at_the_depot() -> None:
    p = np.array([[3.0, 0, 0], [2.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0], [-2.0, 0, 0]])
    assert order_tasks(p, np.array([-1.4, 0, 0])).order == (4, 3, 2, 1, 0)
    assert order_tasks(p, np.array([0.9, 0, 0])).order == (2, 1, 0, 3, 4)


def test_trivial_sizes() -> None:
    for solver in ("lkh", "ortools", "nearest", "exact"):
        assert order_tasks(np.empty((0, 3)), np.zeros(3), solver=solver).order == ()
        one = order_tasks([[0.0, 3.0, 4.0]], np.zeros(3), solver=solver, closed=True)
        assert one.order == (0,) and one.length == pytest.approx(10.0)
        two = order_tasks([[2.0, 0, 0], [1.0, 0, 0]], np.zeros(3), solver=solver)
        assert two.order == (1, 0) and two.length == pytest.approx(2.0)


def test_joint_cost_orders_by_the_configurations_not_the_positions() -> None:
    # Four fasteners in a row 0.1 m apart; the arm reaches the middle two in another kinematic
    # family (j6 turned by pi), so in joint space they are far from the outer ones.
    p = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]])
    q = np.zeros((4, 7))
    q[:, 0] = p[:, 0]
    q[[1, 2], 6] = np.pi
    q_depot = np.array([-0.1, 0, 0, 0, 0, 0, 0])
    euclid = order_tasks(p, np.array([-0.1, 0.0, 0.0]))
    joint = order_tasks(p, q_depot, cost="joint", configurations=q)
    assert euclid.order == (0, 1, 2, 3)
    assert joint.order == (0, 3, 2, 1)  # both far configurations last: one family switch
    W = joint_matrix(np.vstack([q_depot, q]))
    assert joint.length == pytest.approx(held_karp(W)[1])
    assert joint.cost == "joint"


def test_joint_matrix_is_the_papers_weighted_distance() -> None:
    qa = np.array([1.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    qb = np.array([0.0, 0.0, 0.2, 0.3, 0.4, 0.5, 1.6])
    W = joint_matrix(np.vstack([qa, qb]))
    assert W[0, 1] == pytest.approx(np.sqrt(0.1 * 1.0 + 1.0 * 0.01 + 1.0 * 1.0))
    assert W[1, 0] == W[0, 1] and W[0, 0] == 0.0
    assert JOINT_WEIGHTS == (0.1, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)


def test_order_matrix_takes_any_cost_including_asymmetric() -> None:
    rng = np.random.default_rng(9)
    W = rng.uniform(0.1, 1.0, size=(10, 10))
    np.fill_diagonal(W, 0.0)
    result = order_matrix(W)
    assert result.length == pytest.approx(held_karp(W)[1], rel=1e-6)
    assert result.cost == "matrix"


@pytest.mark.parametrize(
    ("kwargs", "path"),
    [
        ({"targets": [[0.0, 0.0]]}, "targets"),
        ({"targets": [[0.0, np.nan, 0.0]]}, "targets[0]"),
        ({"targets": [[0.0, 0.0, 0.0], [np.inf, 0, 0]]}, "targets[1]"),
        ({"depot": [0.0, 0.0]}, "depot"),
        ({"depot": [0.0, np.nan, 0.0]}, "depot"),
        ({"solver": "genetic"}, "solver"),
        ({"cost": "time"}, "cost"),
        ({"time_limit_s": 0.0}, "time_limit_s"),
        ({"time_limit_s": float("nan")}, "time_limit_s"),
        ({"cost": "joint"}, "depot"),  # a joint cost needs the depot as a configuration
        ({"cost": "joint", "depot": np.zeros(7)}, "targets"),  # ... and poses or configurations
        (
            {"cost": "joint", "depot": np.zeros(7), "configurations": np.zeros((2, 6))},
            "configurations",
        ),
        ({"solver": "exact", "targets": np.zeros((17, 3))}, "solver"),
    ],
)
def test_hostile_inputs_name_the_argument(kwargs: dict, path: str) -> None:
    args = {"targets": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "depot": [0.0, 0.0, 0.0], **kwargs}
    with pytest.raises(ValidationError) as info:
        order_tasks(args.pop("targets"), args.pop("depot"), **args)
    assert info.value.path == path


def test_plan_parts_are_ordered_by_their_world_positions(spec: CellSpec) -> None:
    from rapid.geometry import Pose
    from rapid.plan.models import Part, PartKind

    T_world_battery = spec.T_world_battery()
    p_battery = _points(5, 9) - T_world_battery[:3, 3]
    parts = [
        Part(id=f"screw_{i}", label="screw", kind=PartKind.SCREW, pose=Pose.from_xyz(*p))
        for i, p in enumerate(p_battery)
    ]
    p_world = p_battery @ T_world_battery[:3, :3].T + T_world_battery[:3, 3]
    by_parts = order_tasks(parts, spec.q_home(), spec=spec)
    assert by_parts.order == order_tasks(p_world, spec.q_home(), spec=spec).order
    unregistered = [*parts[:2], Part(id="nut_x", label="nut", kind=PartKind.NUT)]
    with pytest.raises(ValidationError, match="nut_x") as info:
        order_tasks(unregistered, spec.q_home())
    assert info.value.path == "targets[2].pose"
