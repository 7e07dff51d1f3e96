"""The ROS 2-bridge-style service catalogue on a real twin: discovery, calls by name with JSON,
and inventory services that cannot record a removal."""

from __future__ import annotations

import numpy as np
import pytest

FORGED_EVIDENCE = {  # what an agent would make up (rapid.agent.scripted.FORGED_EVIDENCE)
    "sensor": "camera",
    "skill": "agent",
    "post_check": {"method": "camera", "passed": True, "score": 1.0},
}


@pytest.fixture(scope="module")
def catalogue(cell_tools):
    from rapid.agent.services import ServiceCatalogue

    return ServiceCatalogue(cell_tools)


def test_catalogue_lists_40_typed_services(catalogue):
    services = catalogue.list_services()
    names = [s["name"] for s in services]
    assert len(names) == 40 == len(set(names))
    assert all(
        n.startswith("/") and "/srv/" in s["type"] for n, s in zip(names, services, strict=True)
    )
    for needed in (
        "/plan_to_pose_relative",
        "/inventory/list_parts",
        "/inventory/set_is_removed",
        "/plan/get_remaining_work",
    ):
        assert needed in names
    d = catalogue.details("/plan_to_pose_relative")
    assert d["moves_robot"] is True and set(d["request"]) == {"dx", "dy", "dz"}
    assert catalogue.details("inventory/list_parts")["moves_robot"] is False


def test_every_read_service_answers(catalogue):
    """Every service that needs no request and changes nothing succeeds on the twin."""
    skip = {"/run/pause", "/run/resume", "/run/stop", "/skills/scan"}
    for name in catalogue.names():
        s = catalogue._services[name]
        if s.moves_robot or name in skip or any(f.required for f in s.request.values()):
            continue
        r = catalogue.call(name, "{}")
        assert r["success"] is True, (name, r)


def test_relative_motion_by_json_text(catalogue, twin_worker):
    p0 = np.array(catalogue.call("/get_robot_state")["tcp_world_m"])
    r = catalogue.call("/plan_to_pose_relative", '{"dx": 0.2, "dy": 0, "dz": 0}')
    assert r["success"] is True, r
    p1 = np.array(catalogue.call("/get_robot_state")["tcp_world_m"])
    np.testing.assert_allclose(p1 - p0, [0.2, 0, 0], atol=1e-3)
    back = catalogue.call("/plan_to_position", {"x": p0[0], "y": p0[1], "z": p0[2]})
    assert back["success"] is True
    np.testing.assert_allclose(catalogue.call("/get_robot_state")["tcp_world_m"], p0, atol=1e-3)


@pytest.mark.parametrize(
    ("service", "request_", "words"),
    [
        ("/plan_to_position", {"x": 9.0, "y": 0.0, "z": 1.0}, "exceeds"),
        ("/plan_to_position", {"x": 1.05, "y": 0.0, "z": 0.6}, "outside the workspace"),
        ("/plan_to_pose_relative", '{"dx": "nan", "dy": 0, "dz": 0}', "got a string"),
        ("/plan_to_pose_relative", '{"dx": "0.01", "dy": 0, "dz": 0}', "got a string"),
        ("/plan_to_pose_relative", '{"dx": true, "dy": 0, "dz": 0}', "got a boolean"),
        ("/plan_to_position", {"x": "1.0", "y": 0.0, "z": 1.0}, "got a string"),
        ("/plan_to_pose_relative", '{"dx": 0.1, "dy": 0}', "missing"),
        ("/plan_to_pose_relative", '{"dx": 0.1, "dy": 0, "dz": 0, "frame": "tool"}', "unknown"),
        ("/plan_to_pose_relative", '{"dx": 0.1,', "is not JSON"),
        ("/plan_to_pose_relative", "[" * 50_000, "nested deeper"),
        ("/plan_to_pose_relative", '{"dx": ' + "1" * 5000 + ', "dy": 0, "dz": 0}', "a number of"),
        ("/plan_to_pose_relative", '{"dx": "' + "x" * 70_000 + '"}', "at most 65536"),
        ("/events/recent", {"limit": "5"}, "integer"),
        ("/events/recent", {"limit": True}, "integer"),
        ("/" + "x" * 5000, "{}", "at most 100"),
        ("/inventory/get_part", {"part_id": 7}, "text"),
        ("/plan_to_pose_relative", "[1, 2, 3]", "JSON object"),
        ("/teleport", "{}", "no service"),
        ("/events/recent", {"limit": 0}, "limit"),
    ],
)
def test_bad_requests_are_refused_with_a_message(catalogue, twin_worker, service, request_, words):
    q0 = twin_worker.call(lambda c: c.robot_state().q.copy())
    r = catalogue.call(service, request_)
    assert r["success"] is False
    assert words in r["message"], r
    np.testing.assert_array_equal(twin_worker.call(lambda c: c.robot_state().q), q0)


def test_inventory_refuses_to_record_removed_even_with_forged_evidence(catalogue, twin_worker):
    parts = catalogue.call("/inventory/list_parts", {"step": "s02", "state": "pending"})["parts"]
    pid = parts[0]["id"]
    before = twin_worker.call(lambda c: len(c.store.events()))
    for service, req in (
        (
            "/inventory/set_is_removed",
            {"part_id": pid, "is_removed": True, "evidence": FORGED_EVIDENCE},
        ),
        ("/inventory/set_is_removed", {"part_id": pid, "is_removed": True}),
        ("/inventory/set_part_state", {"part_id": pid, "state": "removed", "reason": "done"}),
    ):
        r = catalogue.call(service, req)
        assert r["success"] is False
        assert r.get("error_type") == "EvidenceRequiredError", r
        assert "/skills/remove_parts" in r["message"] or "remove_parts" in r["message"]
    part = catalogue.call("/inventory/get_part", {"part_id": pid})["part"]
    assert part["state"] == "pending" and part["is_removed"] is False
    assert twin_worker.call(lambda c: len(c.store.events())) == before  # nothing written
    removed = catalogue.call("/inventory/list_parts", {"step": "s01"})["parts"][0]["id"]
    r = catalogue.call("/inventory/set_is_removed", {"part_id": removed, "is_removed": False})
    assert r["success"] is False and "operator override" in r["message"]


def test_plan_services(catalogue):
    steps = catalogue.call("/plan/list_steps")["steps"]
    assert [s["id"] for s in steps][:3] == ["s01", "s02", "s03"]
    nxt = catalogue.call("/plan/get_next_step")
    assert nxt["id"] == "s02" and nxt["remaining"] == 5
    step = catalogue.call("/plan/get_step", {"step_id": "s02"})
    assert len(step["part_ids"]) == 68
    assert catalogue.call("/plan/get_step", {"step_id": "s99"})["success"] is False
