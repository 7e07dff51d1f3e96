"""The console as the cell's cockpit, in a real headless Chromium on a real twin cell: the map
follows the store live, a robot step waits for the operator's review (an unapproved step does not
start; a rejected detection is not attempted; an added fastener is), a high-voltage step waits for
the confirmation given in the page, the current trace and the camera frame with its detections,
the runs with the report, and the agent's chat completing the move task.

One browser and one twin cell for the module (they cost seconds each); every wait is on a
condition. With `RAPID_CONSOLE_SCREENSHOTS=docs/console` the tests also write the screenshots
docs/console.md shows."""

from __future__ import annotations

import contextlib
import os
import threading
import time

import numpy as np
import pytest
from console_browser import (
    TIMEOUT_S,
    chromium,
    click_map_at,
    js,
    needs_chromium,
    screenshot,
    texts,
    wait,
)

from rapid.cell.spec import CellSpec
from rapid.hmi import ConsoleServer, WebOperator
from rapid.plan.templates import ioniq5
from rapid.skills.control import RunControl
from rapid.skills.safety import SafetyPolicy
from rapid.store.evidence import Evidence
from rapid.store.store import Store

pytest.importorskip("selenium.webdriver")
pytestmark = [needs_chromium, pytest.mark.timeout(240)]

OPERATOR = "A. Jensen"
KEPT = ("s01.large_screw01", "s01.large_screw03")  # the plan's s01 (the rest is not in it)
REJECTED = "s01.large_screw03"  # its detection is rejected as false: never attempted
MISSING = "s01.large_screw06"  # on the pack, not in the plan: the operator adds it by clicking

EVIDENCE = Evidence.model_validate(
    {
        "sensor": "nutrunner_current",
        "skill": "test",
        "current_profile": {"samples": 50, "duration_s": 1.2, "peak_a": 9.0, "mean_a": 3.0,
                            "final_a": 0.8, "breakaway": True, "free_spin": True},
    }
)  # fmt: skip


@pytest.fixture(scope="module")
def browser():
    driver = chromium()
    yield driver
    driver.quit()


def _name(browser) -> None:
    from selenium.webdriver.common.by import By

    box = browser.find_element(By.ID, "operator-name")
    box.clear()
    box.send_keys(OPERATOR)
    js(browser, "arguments[0].dispatchEvent(new Event('change'))", box)


def _circle(browser, part_id: str) -> dict | None:
    return js(
        browser,
        "const c = document.querySelector(`#cover-map circle[data-part='${arguments[0]}']`);"
        "return c && {state: c.dataset.state, who: c.dataset.who, fill: c.getAttribute('fill')};",
        part_id,
    )


# ---- the map, live -----------------------------------------------------------------------------
@pytest.fixture
def plain_console(tmp_path):
    path = tmp_path / "rapid.sqlite"
    with Store.open(path) as store:
        store.import_plan(ioniq5(CellSpec.default()), actor="test")
    control = RunControl()
    with Store.open(path) as store:
        policy = SafetyPolicy(CellSpec.default(), store, store.plan_ids()[0])
        with ConsoleServer(path, operator=WebOperator(control=control), control=control,
                           safety=policy) as server:  # fmt: skip
            server.path = path
            yield server


def test_the_map_shows_a_removal_within_a_second_coloured_by_who(browser, plain_console):
    from selenium.webdriver.common.by import By

    browser.get(plain_console.url)
    wait(browser, lambda d: _circle(d, "s02.screw01"), "the cover map")
    assert _circle(browser, "s02.screw01")["state"] == "pending"
    with Store.open(plain_console.path) as store:
        store.begin_attempt("s02.screw01", actor="skill")
        store.mark_removed("s02.screw01", EVIDENCE, actor="skill")
        t0 = time.monotonic()  # the removal's event is in the store: from here to the page
        wait(browser, lambda d: (_circle(d, "s02.screw01") or {}).get("who") == "robot", "robot")
        elapsed = time.monotonic() - t0
        # after retries, and by hand: three colours
        store.begin_attempt("s02.screw02", actor="skill")
        store.record_outcome("s02.screw02", "failed", reason="stall", actor="skill")
        store.begin_attempt("s02.screw02", actor="skill")
        store.mark_removed("s02.screw02", EVIDENCE, actor="skill")
        store.override("s02.screw03", "removed", operator=OPERATOR, reason="removed by hand")
    wait(browser, lambda d: (_circle(d, "s02.screw03") or {}).get("who") == "operator", "operator")
    colours = {p: _circle(browser, p) for p in ("s02.screw01", "s02.screw02", "s02.screw03")}
    assert [c["who"] for c in colours.values()] == ["robot", "robot_retry", "operator"]
    assert len({c["fill"] for c in colours.values()}) == 3
    assert texts(browser, "#parts tr[data-part='s02.screw03'] td.by") == ["operator"]
    assert not browser.find_element(By.ID, "error").is_displayed()  # every pushed view rendered
    # click for its history
    browser.find_element(By.CSS_SELECTOR, "#cover-map circle[data-part='s02.screw02']").click()
    wait(browser, lambda d: "s02.screw02" in d.find_element(By.ID, "part-detail").text, "history")
    kinds = texts(browser, "#part-detail .history li", "dataset.kind")
    assert kinds == ["part.attempt_started", "part.outcome", "part.attempt_started", "part.removed"]
    screenshot(browser, "pack-panel", "map")
    load, cores = os.getloadavg()[0], os.cpu_count() or 1
    if elapsed >= 1.0 and load > 3 * cores:
        pytest.xfail(f"the map showed the removal after {elapsed:.2f} s on an overloaded machine "
                     f"(load {load:.1f} on {cores} cores): no figure")  # fmt: skip
    assert elapsed < 1.0, f"the map showed the removal after {elapsed:.2f} s"


# ---- the twin cell: review, HV confirmation, current, camera, runs ----------------------------
@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """A twin of the full Ioniq 5 pack, with a store whose plan lacks `MISSING` (and keeps only
    `KEPT` of s01): the cell's recording feeds the console, the review gates its robot steps.
    The twin's renderer has one owner: the cell is built and driven on a `CellWorker`'s thread."""
    from rapid.agent.worker import CellWorker
    from rapid.hmi.live import LiveFeed
    from rapid.logs import RunRecorder
    from rapid.run.cells import build_cell
    from rapid.skills.review import StepReview
    from rapid.skills.session import CellSession

    spec = CellSpec.default()
    out = tmp_path_factory.mktemp("cockpit")
    full = ioniq5(spec)
    s01 = full.steps[0].model_copy(
        update={"parts": [p for p in full.steps[0].parts if p.id in KEPT]}
    )
    plan = full.model_copy(update={"steps": [s01, *full.steps[1:]]})
    operator = WebOperator()
    made = {}

    def factory():
        store = Store.open(out / "rapid.sqlite")
        store.import_plan(plan, actor="test")
        twin = build_cell(spec, full, seed=0)
        made["recorder"] = RunRecorder.attach(twin)
        return CellSession(spec, store, twin, operator=operator, plan_id=plan.id, owns_store=True)

    worker = CellWorker(factory).start()
    session = worker.call(lambda s: s)
    operator.control = session.control
    review = StepReview(session.store, plan.id, spec=spec, control=session.control)
    console = ConsoleServer(out / "rapid.sqlite", operator=operator, control=session.control,
                            safety=session.safety, review=review, live=LiveFeed(made["recorder"]),
                            spec=spec, report_dir=out).start()  # fmt: skip
    ns = type("Cell", (), {})()
    ns.spec, ns.full, ns.store, ns.session, ns.review, ns.console, ns.out, ns.worker = (
        spec, full, session.store, session, review, console, out, worker)  # fmt: skip
    ns.reports = []
    yield ns
    session.control.stop()
    console.close()
    worker.close()


def _run(cell, steps):
    """The executor on `steps`, on the cell's own thread (waited for in another); returns (that
    thread, the holder of its report or error)."""
    from rapid.skills.executor import Executor

    got = {}

    def go():
        try:
            got["report"] = cell.worker.call(
                lambda s: Executor(s, steps=list(steps), progress=False, review=cell.review).run()
            )
        except BaseException as exc:  # noqa: BLE001 - the test reads it
            got["error"] = exc

    t = threading.Thread(target=go, daemon=True)
    t.start()
    return t, got


def _until_done(browser, t, timeout_s: float = 120.0) -> None:
    """Wait for the executor's thread, answering in the page whatever it hands to the operator
    meanwhile (a fastener the robot gives up on waits for a person's Done)."""
    from selenium.webdriver.common.by import By

    deadline = time.monotonic() + timeout_s
    while t.is_alive() and time.monotonic() < deadline:
        for button in browser.find_elements(By.CSS_SELECTOR, "#requests .request .answer-done"):
            with contextlib.suppress(Exception):  # answered and gone between the calls
                button.click()
        t.join(0.2)


def _attempted(store, since_seq: int) -> list[str]:
    return [e.part_id for e in store.events(since_seq=since_seq, kind="part.attempt_started")]


def test_an_unapproved_step_does_not_start(browser, cell):
    from selenium.webdriver.common.by import By

    seq0 = cell.store.last_event_seq()
    browser.get(cell.console.url)
    t, got = _run(cell, ["s01"])
    wait(
        browser,
        lambda d: d.find_element(By.ID, "review-step").text == "s01",
        "the review",
        timeout_s=60,
    )  # fmt: skip (the scan comes first)
    # the robot is waiting: the camera shows the scan's last frame with the detections drawn
    wait(browser, lambda d: js(d, "return document.getElementById('camera-frame').naturalWidth") > 0,
         "the camera frame")  # fmt: skip
    wait(browser, lambda d: texts(d, "#camera-overlay g.detection", "dataset.detection"), "boxes")
    screenshot(browser, "camera-panel", "camera")
    assert t.is_alive() and _attempted(cell.store, seq0) == []
    assert cell.review.pending().step_id == "s01"
    # declined in the page: the step never starts, the run stops there
    _name(browser)
    browser.find_element(By.ID, "review-reason").send_keys("wrong pack on the table")
    browser.find_element(By.ID, "review-decline").click()
    t.join(TIMEOUT_S)
    assert not t.is_alive() and got["report"].status == "stopped"
    assert got["report"].steps[0].status == "declined"
    assert _attempted(cell.store, seq0) == []
    [e] = cell.store.events(since_seq=seq0, kind="step.review_declined")
    assert e.actor == OPERATOR and e.data["reason"] == "wrong pack on the table"
    cell.reports.append(got["report"])


def test_a_rejected_detection_is_not_attempted_and_an_added_fastener_is(browser, cell):
    from selenium.webdriver.common.by import By

    seq0 = cell.store.last_event_seq()
    browser.get(cell.console.url)
    _name(browser)
    t, got = _run(cell, ["s01"])
    wait(browser, lambda d: d.find_element(By.ID, "review-step").text == "s01", "the review",
         timeout_s=60)  # fmt: skip
    assert _attempted(cell.store, seq0) == []
    # reject the detection of REJECTED: click "Reject detection", then the fastener on the map
    rejected_det = next(d for d in cell.store.detections() if d.record.part_id == REJECTED)
    browser.find_element(By.ID, "review-reason").send_keys("a reflection, no screw")
    browser.find_element(By.ID, "review-mode-reject").click()
    wait(browser, lambda d: _circle(d, REJECTED), "the map")
    browser.find_element(By.CSS_SELECTOR, f"#cover-map circle[data-part='{REJECTED}']").click()
    wait(browser, lambda d: (_circle(d, REJECTED) or {}).get("state") == "skipped", "set aside")
    # add MISSING where it is on the pack: "Add fastener", then a click on the map
    where = next(p for p in cell.full.steps[0].parts if p.id == MISSING).pose.position
    browser.find_element(By.ID, "review-reason").clear()
    browser.find_element(By.ID, "review-reason").send_keys("missed by the scan")
    browser.find_element(By.ID, "review-mode-add").click()
    click_map_at(browser, where.x, where.y)
    wait(browser, lambda d: _circle(d, "s01.added01"), "the added fastener")
    wait(browser, lambda d: d.find_element(By.ID, "review-count").text == "2", "two to remove")
    screenshot(browser, "review-panel", "review")
    assert t.is_alive() and _attempted(cell.store, seq0) == []  # still waiting
    browser.find_element(By.ID, "review-approve").click()
    _until_done(browser, t)
    assert not t.is_alive() and "error" not in got, got.get("error")
    attempted = _attempted(cell.store, seq0)
    assert REJECTED not in attempted
    assert "s01.added01" in attempted and "s01.large_screw01" in attempted
    # the operator's actions, with name and reason; none of them a removal
    det = next(d for d in cell.store.detections(include_rejected=True) if d.id == rejected_det.id)
    assert det.rejected and "a reflection" in det.record.reject_reason
    skipped = cell.store.part(REJECTED)
    assert skipped.state.value == "skipped"
    [override] = cell.store.events(since_seq=seq0, kind="part.override", part_id=REJECTED)
    assert override.actor == OPERATOR and override.data["to"] == "skipped"
    [added] = cell.store.events(since_seq=seq0, kind="part.added")
    assert added.actor == OPERATOR and "missed by the scan" in added.data["reason"]
    added_pos = cell.store.part("s01.added01").pose.position
    assert abs(added_pos.x - where.x) < 0.01 and abs(added_pos.y - where.y) < 0.01
    [approved] = cell.store.events(since_seq=seq0, kind="step.approved")
    assert approved.actor == OPERATOR and set(approved.data["parts"]) == {
        "s01.large_screw01", "s01.added01"}  # fmt: skip
    cell.reports.append(got["report"])
    # the current of the attempts, judged: the page plots the last, a row shows another
    wait(browser, lambda d: texts(d, "#attempts tbody tr", "dataset.signature")
         and all(texts(d, "#attempts tbody tr", "dataset.signature")), "the attempts")  # fmt: skip
    n_points = js(browser, "const p = document.querySelector('#current-plot path.trace');"
                           "return p ? p.getAttribute('d').split('L').length : 0")  # fmt: skip
    assert n_points > 20
    first = browser.find_element(By.CSS_SELECTOR, "#attempts tbody tr:last-child")
    signature = first.get_attribute("data-signature")
    first.click()
    wait(browser, lambda d: d.find_element(By.ID, "current-plot").get_attribute("data-signature")
         == signature, "the attempt's trace")  # fmt: skip
    screenshot(browser, "current-panel", "current")


def test_a_high_voltage_step_waits_for_the_confirmation_in_the_page(browser, cell):
    from selenium.webdriver.common.by import By

    seq0 = cell.store.last_event_seq()
    browser.get(cell.console.url)
    t, got = _run(cell, ["s04"])
    item = wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, "#requests .request.hazard"),
                "the HV request")[0]  # fmt: skip
    assert "HIGH VOLTAGE" in item.find_element(By.CLASS_NAME, "instruction").text
    assert t.is_alive() and cell.session.safety.confirmation("s04") is None
    assert not cell.session.safety.decide_step("s04").allowed
    js(browser, "document.getElementById('operator-name').value = ''")
    item.find_element(By.CLASS_NAME, "answer-done").click()  # no name: refused in the page
    wait(browser, lambda d: "your name" in d.find_element(By.ID, "error").text, "the refusal")
    assert t.is_alive() and cell.session.safety.confirmation("s04") is None
    _name(browser)
    screenshot(browser, "requests-panel", "hv-confirmation")
    item.find_element(By.CLASS_NAME, "answer-done").click()
    wait(browser, lambda d: cell.session.safety.confirmation("s04") is not None, "confirmed")
    assert cell.session.safety.confirmation("s04").operator == OPERATOR
    # then the step itself (busbars, by hand): its request, answered Done
    item = wait(browser, lambda d: [i for i in d.find_elements(By.CSS_SELECTOR, "#requests .request")
                                    if "step s04" in i.text], "the step's request")[0]  # fmt: skip
    item.find_element(By.CLASS_NAME, "answer-done").click()
    t.join(TIMEOUT_S)
    assert not t.is_alive() and got["report"].status == "completed"
    wait(browser, lambda d: texts(d, "tr[data-step='s04'] td.confirmed") == [f"by {OPERATOR}"],
         "the steps table")  # fmt: skip
    [conf] = cell.store.events(since_seq=seq0, kind="step.confirmed")
    assert conf.actor == OPERATOR
    cell.reports.append(got["report"])


def test_the_runs_the_report_and_the_event_log(browser, cell):
    from selenium.webdriver.common.by import By

    from rapid.run.report import write_report

    if cell.reports:
        last = cell.reports[-1]
    else:  # run alone (another worker ran the others): a run of its own to report
        from rapid.skills.executor import ExecutionReport

        run = cell.store.start_run(actor="executor")
        cell.store.end_run(run, "completed", actor="executor")
        last = ExecutionReport(run, "completed")
    write_report(cell.out, spec=cell.spec, store=cell.store, plan_id=cell.session.plan_id,
                 steps=["s01", "s04"], seed=0, title="cockpit", run_report=last,
                 clock_breakdown={}, wall_time_s=1.0)  # fmt: skip
    browser.get(cell.console.url + "#runs-panel")
    runs = [r.id for r in cell.store.runs()]
    wait(browser, lambda d: texts(d, "#runs tbody tr", "dataset.run") == [str(r) for r in runs[::-1]],
         "the runs")  # fmt: skip
    wait(browser, lambda d: js(d, "const i = document.querySelector('#plots img');"
                                  "return i ? i.naturalWidth : 0") > 0, "the cover map plot")  # fmt: skip
    assert "cover_map.png" in texts(browser, "#plots figcaption")
    assert browser.find_elements(By.CSS_SELECTOR, "#report a[href='/api/report/report.md']")
    # the event log, filtered by run
    from selenium.webdriver.support.ui import Select

    Select(browser.find_element(By.ID, "events-run")).select_by_value(str(runs[0]))
    want = {e.seq for e in cell.store.events(run_id=runs[0])}
    wait(browser, lambda d: {int(s) for s in texts(d, "#events li", "dataset.seq")} ==
         {s for s in want if s >= max(want) - 299}, "the run's events")  # fmt: skip
    screenshot(browser, "runs-panel", "runs")
    screenshot(browser, "events-panel", "events")


# ---- the agent ---------------------------------------------------------------------------------
@pytest.fixture
def agent_console(tmp_path):
    pytest.importorskip("smolagents")
    from rapid.agent.worker import CellWorker
    from rapid.hmi.chat import worker_chat
    from rapid.run.cells import twin_session

    path = tmp_path / "agent.sqlite"
    with CellWorker(lambda: twin_session(path, seed=0)) as worker:
        chat = worker_chat(worker, "scripted")
        session = worker.call(lambda s: s)
        with ConsoleServer(path, control=session.control, chat=chat) as server:
            server.worker = worker
            yield server


def test_a_chat_instruction_completes_the_move_task(browser, agent_console):
    from selenium.webdriver.common.by import By

    worker = agent_console.worker
    p0 = np.array(worker.call(lambda s: s.robot_state().T_world_tcp[:3, 3].copy()))
    browser.get(agent_console.url + "#chat-panel")
    wait(browser, lambda d: "scripted" in d.find_element(By.ID, "chat-model").text, "the agent")
    box = browser.find_element(By.ID, "chat-input")
    box.send_keys("move the robot 0.05 m forward")
    browser.find_element(By.ID, "chat-send").click()
    wait(browser, lambda d: "reconciliation" in texts(d, "#chat-log li", "dataset.role"),
         "the reconciliation", timeout_s=60)  # fmt: skip
    roles = texts(browser, "#chat-log li", "dataset.role")
    assert roles[0] == "operator" and "tool_call" in roles and "tool_result" in roles
    assert roles.index("agent") < roles.index("reconciliation")
    calls = [t for r, t in zip(roles, texts(browser, "#chat-log li .text"), strict=True)
             if r == "tool_call"]  # fmt: skip
    assert any(c.startswith("move_relative") for c in calls), calls
    answer = browser.find_element(By.CSS_SELECTOR, "#chat-log li.agent .text").text
    assert answer.startswith("Done")
    assert "ok" in browser.find_element(
        By.CSS_SELECTOR, "#chat-log li.reconciliation"
    ).get_attribute("class")
    p1 = np.array(worker.call(lambda s: s.robot_state().T_world_tcp[:3, 3].copy()))
    assert np.allclose(p1 - p0, [0.05, 0.0, 0.0], atol=0.005)
    screenshot(browser, "chat-panel", "chat")
