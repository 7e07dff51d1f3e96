"""Property-based fuzzing of plan import: only validation errors, never a partial plan stored."""

from __future__ import annotations

import copy
import json
from typing import Any

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from rapid.errors import PlanError, StoreError
from rapid.plan import loads_plan, plan_from_dict
from rapid.store import Store


def _seed_doc() -> dict[str, Any]:
    pose = {
        "position": {"x": 0.1, "y": 0.2, "z": 0.16},
        "orientation": {"x": 0, "y": 0, "z": 0, "w": 1},
    }
    return {
        "format": "rapid.plan/1",
        "id": "fz",
        "name": "fuzz",
        "steps": [
            {
                "id": "s1",
                "name": "cover",
                "actor": "robot",
                "hazards": [],
                "expected_count": 2,
                "parts": [
                    {"id": "p1", "label": "screw", "kind": "screw", "pose": pose,
                     "fastener": {"thread": "M6", "torque_nm": 10.0}, "confidence": 0.9},
                    {"id": "p2", "label": "nut", "kind": "nut", "pose": None, "is_removed": False},
                ],
            },
            {"id": "s2", "name": "busbars", "actor": "both", "hazards": ["high_voltage"],
             "requires": ["s1"], "parts": [{"id": "p3", "label": "busbar", "kind": "busbar"}]},
        ],
    }  # fmt: skip


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False)
    | st.text(max_size=12)
    | st.sampled_from(["M8", "removed", "s1", "p1", "high_voltage", "robot", "battery", "screw"]),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


def _slots(node: Any, out: list[tuple[Any, Any]]) -> list[tuple[Any, Any]]:
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((node, k))
            _slots(v, out)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append((node, i))
            _slots(v, out)
    return out


@st.composite
def mutated_docs(draw) -> Any:
    if draw(st.integers(0, 9)) == 0:
        return draw(json_values)  # an arbitrary document
    doc = _seed_doc()
    doc["id"] = draw(st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.:\-]{0,10}", fullmatch=True))
    for _ in range(draw(st.integers(1, 3))):
        slots = _slots(doc, [])
        if not slots:
            break
        parent, key = draw(st.sampled_from(slots))
        action = draw(
            st.sampled_from(["retype", "retype", "replace", "delete", "add", "duplicate"])
        )
        if action == "retype":  # a value of the same JSON type: often still a valid plan
            old = parent[key]
            if isinstance(old, bool):
                parent[key] = draw(st.booleans())
            elif isinstance(old, int | float):
                parent[key] = draw(st.floats(-2, 2) | st.integers(-3, 3))
            elif isinstance(old, str):
                parent[key] = draw(st.text(min_size=0, max_size=6) | st.just(old + "x"))
            elif old is None:
                parent[key] = draw(st.none() | json_values)
        elif action == "replace":
            parent[key] = draw(json_values)
        elif action == "delete":
            del parent[key]
        elif action == "add" and isinstance(parent, dict):
            parent[draw(st.text(max_size=8))] = draw(json_values)
        elif action == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
    return doc


def _snapshot(store: Store) -> tuple:
    s = store.summary()
    return (s["plans"], s["parts"], s["runs"], s["events"], store.plan_ids())


@settings(
    max_examples=250,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(doc=mutated_docs())
def test_import_fuzz(tmp_path_factory, doc) -> None:
    path = tmp_path_factory.getbasetemp() / "fuzz.sqlite"
    with Store.open(path, synchronous="NORMAL") as store:
        before = _snapshot(store)
        try:
            expected = plan_from_dict(copy.deepcopy(doc))
        except PlanError as exc:
            assert exc.errors and all(isinstance(p, str) and m for p, m in exc.errors)
            expected = None
        # the same document as text must give the same verdict
        try:
            text = json.dumps(doc)
        except ValueError:
            text = None
        if text is not None:
            try:
                assert loads_plan(text) == expected
            except PlanError:
                assert expected is None
        event("valid plan" if expected is not None else "invalid plan")
        try:
            pid = store.import_plan_data(copy.deepcopy(doc), source="fuzz")
        except PlanError:
            assert expected is None
            assert _snapshot(store) == before, "a refused plan left something in the store"
            return
        except StoreError as exc:  # a valid plan whose id is already stored
            assert expected is not None and "already in" in str(exc)
            assert _snapshot(store) == before
            return
        assert expected is not None
        assert store.export_plan(pid) == expected
        after = _snapshot(store)
        assert after[0] == before[0] + 1 and after[1] == before[1] + expected.count()
        assert store.integrity_check() == "ok"


def test_failure_mid_import_leaves_nothing(tmp_path, monkeypatch, ioniq5_plan) -> None:
    """A fault after 100 of 235 parts were written: the whole import rolls back."""
    with Store.open(tmp_path / "s.sqlite") as store:
        real = Store._insert_part
        calls = {"n": 0}

        def flaky(self, *args, **kwargs):
            calls["n"] += 1
            if calls["n"] > 100:
                raise OSError("disk unplugged")
            return real(self, *args, **kwargs)

        monkeypatch.setattr(Store, "_insert_part", flaky)
        with pytest.raises(OSError):
            store.import_plan(ioniq5_plan)
        monkeypatch.setattr(Store, "_insert_part", real)
        assert _snapshot(store) == (0, 0, 0, 0, [])
        store.import_plan(ioniq5_plan)
        assert store.export_plan() == ioniq5_plan
