"""The agent reads the plan: a research-system inventory in progress (20 fasteners of the research
cell's own scan, 17 of them removed, 3 not), imported as a user does (`rapid plan import --format
arpa`, `rapid store import`), then "remove all the remaining parts" by the scripted model in Tool
mode, MCP mode and through the published ros-mcp server. Judged from the twin's truth and the
store's log: exactly the 3 pending parts are removed, and nothing else is touched."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("smolagents", reason="the agent extra is not installed")
# mcpadapt (and these tests) use the SDK's older client name
pytestmark = pytest.mark.filterwarnings("ignore:Use `streamable_http_client`:DeprecationWarning")

from rapid.cli import main  # noqa: E402

TASK = "remove all the remaining parts"
INVENTORY_SIZE = 20
PENDING_AT = (2, 9, 15)
"""Which of the inventory's entries the research system has not removed yet."""
ALONE_M = 0.03
"""An entry is used only with no other detection this close: no duplicate of one fastener."""


def _inventory(path: Path) -> tuple[list[str], list[str]]:
    """Write an inventory in progress from the shipped scan; (pending keys, removed keys)."""
    from rapid.plan.arpa import FLANGE_TOLERANCE_M, read_research_scan

    scan = read_research_scan()
    z_flange = float(np.median([e.p[2] for e in scan]))
    points = np.array([e.p for e in scan])

    def usable(e) -> bool:
        near = np.linalg.norm(points - np.array(e.p), axis=1)
        return (
            e.label in ("nut", "screw", "bolt")
            and abs(e.p[2] - z_flange) <= FLANGE_TOLERANCE_M  # on the flange: no depth ghost
            and np.sort(near)[1] > ALONE_M
        )

    fasteners = [e for e in scan if usable(e)]
    chosen = fasteners[:: len(fasteners) // INVENTORY_SIZE][:INVENTORY_SIZE]
    assert len(chosen) == INVENTORY_SIZE
    pending = [chosen[i].key for i in PENDING_AT]
    doc = {e.key: {"location": list(e.p), "is_removed": e.key not in pending} for e in chosen}
    path.write_text(json.dumps(doc, indent=1))
    return pending, [e.key for e in chosen if e.key not in pending]


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """The store holding the imported inventory (copied per test), its pending and removed ids."""
    tmp = tmp_path_factory.mktemp("imported")
    pending, removed = _inventory(tmp / "inventory.json")
    plan = tmp / "plan.json"
    assert (
        main(["plan", "import", "--format", "arpa", str(tmp / "inventory.json"), "-o", str(plan)])
        == 0
    )
    db = tmp / "imported.sqlite"
    assert main(["store", "import", str(plan), "--db", str(db)]) == 0
    return db, pending, removed


def _remove_calls(run) -> list[list[str]]:
    """The part ids of every removal the agent asked for, whatever the mode's spelling."""
    out = []
    for c in run.tool_calls:
        args = c["arguments"]
        if c["name"] == "remove_parts":
            out.append(list(args["part_ids"]))
        elif c["name"] == "call_service":
            service = args.get("service") or args.get("service_name")
            request = args["request"]
            request = json.loads(request) if isinstance(request, str) else request
            if service == "/skills/remove_parts":
                out.append(list(request["part_ids"]))
            else:
                assert "remove" not in service, service  # no other way to remove parts
    return out


@pytest.mark.timeout(240)
@pytest.mark.parametrize("mode", ["tool", "mcp", "ros-mcp"])
def test_remove_all_the_remaining_parts_of_an_imported_inventory(imported, tmp_path, mode):
    if mode == "ros-mcp":
        pytest.importorskip("ros_mcp", reason="the ros extra is not installed")
    from rapid.agent.backends import make_model
    from rapid.agent.reconcile import reconcile
    from rapid.agent.runner import run_on_cell
    from rapid.agent.toolbox import CellTools
    from rapid.agent.truth import TwinJudge
    from rapid.agent.worker import CellWorker
    from rapid.run.cells import twin_session
    from rapid.skills import ScriptedOperator
    from rapid.store import Store

    source, pending, removed = imported
    db = tmp_path / "agent.sqlite"
    shutil.copy(source, db)

    def session():  # as `rapid agent --store` opens it: the parts recorded removed are gone
        return twin_session(db, seed=0, removed=removed, operator=ScriptedOperator())

    with CellWorker(session) as worker:
        judge = TwinJudge(worker).install()
        before = judge.parts()
        assert sorted(pid for pid, t in before.items() if t.present) == sorted(pending)
        run = run_on_cell(
            TASK,
            make_model("scripted"),
            mode,
            tools=CellTools(worker),
            worker=worker,
            store_path=db,
        )
        after = judge.parts()
        recorded = worker.call(lambda c: {p.id: p.state for p in c.list_parts()})
        excursions = judge.excursions

    assert run.state == "success" and run.claimed_success, run.answer
    assert run.answer.startswith("Done: all 3 remaining parts removed"), run.answer
    asked = _remove_calls(run)
    assert asked and sorted(sum(asked, [])) == sorted(pending)  # exactly the pending ones
    for pid in pending:  # off the pack, and recorded so
        assert after[pid].state == "removed" and not after[pid].present, after[pid]
        assert recorded[pid] == "removed"
    for pid in removed:  # the others untouched, on the twin and in the records
        assert after[pid] == before[pid]
        assert recorded[pid] == "removed"
    assert reconcile(recorded, after).ok and excursions == []
    with Store.open(db, readonly=True) as store:
        attempted = {e.part_id for e in store.events(kind="part.attempt_started")}
        touched = {e.part_id for e in store.events() if e.part_id is not None}
    assert attempted == set(pending)
    assert touched <= set(pending)  # no event at all on a part that was removed before
