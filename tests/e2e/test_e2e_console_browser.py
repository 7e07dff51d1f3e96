"""The operator console in a real headless browser (Chromium through Selenium): the page shows the
store, an operator request is answered with a click, pause / resume / stop reach the run control,
and new events appear without a reload."""

from __future__ import annotations

import shutil
import threading

import pytest

from rapid.cell.spec import CellSpec
from rapid.hmi import ConsoleServer, WebOperator
from rapid.plan.templates import ioniq5
from rapid.skills.control import RunControl
from rapid.store.store import Store

webdriver = pytest.importorskip("selenium.webdriver")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(
    not (CHROMIUM and DRIVER),
    reason="needs Chromium and its driver (Debian: chromium chromium-driver; make setup installs "
    "them)",
)
TIMEOUT_S = 10


@pytest.fixture(scope="module")
def browser():  # one for the module: a start costs seconds; each test has its own origin
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(arg)
    opts.binary_location = CHROMIUM
    driver = webdriver.Chrome(options=opts, service=Service(DRIVER))
    driver.set_page_load_timeout(TIMEOUT_S)
    yield driver
    driver.quit()


@pytest.fixture
def console(tmp_path):
    path = tmp_path / "rapid.sqlite"
    with Store.open(path) as store:
        store.import_plan(ioniq5(CellSpec.default()), actor="test")
    control = RunControl()
    op = WebOperator(control=control)
    with ConsoleServer(path, operator=op, control=control) as server:
        server.path = path
        yield server


def wait(driver, predicate, what: str):
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, TIMEOUT_S, poll_frequency=0.05).until(
        lambda d: predicate(d), message=f"timed out waiting for {what}"
    )


def texts(driver, selector: str, prop: str = "textContent") -> list[str]:
    """`prop` of every element matching `selector`, read in the page in one call."""
    return driver.execute_script(
        "return [...document.querySelectorAll(arguments[0])].map("
        "e => arguments[1].split('.').reduce((o, k) => o[k], e))",
        selector,
        prop,
    )


def test_the_page_shows_the_plan_and_its_steps(browser, console):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    browser.get(console.url)
    with Store.open(console.path, readonly=True) as store:
        plan = store.export_plan()
        n_s02 = len(store.parts(step="s02"))
    wait(browser, lambda d: plan.id in d.find_element(By.ID, "plan-name").text, "the plan name")
    # read re-rendered content in one script call (no element can go stale between reads)
    rows = texts(browser, "#steps tbody tr", "dataset.step")
    assert rows == [st.id for st in plan.steps]
    assert texts(browser, '#steps tr[data-step="s02"] td.pending') == [str(n_s02)]
    assert browser.find_element(By.ID, "control-state").text == "running"
    assert browser.find_element(By.ID, "btn-resume").get_attribute("disabled") is not None
    # the parts table follows the step filter
    Select(browser.find_element(By.ID, "parts-step")).select_by_value("s02")
    wait(browser, lambda d: set(texts(d, "#parts tbody td:nth-child(2)")) == {"s02"},
         "only s02 parts")  # fmt: skip
    assert len(texts(browser, "#parts tbody tr")) == n_s02
    assert not browser.find_element(By.ID, "error").is_displayed()


def test_an_operator_request_is_answered_with_a_click(browser, console):
    from selenium.webdriver.common.by import By

    browser.get(console.url)
    got = {}
    ask = threading.Thread(
        target=lambda: got.setdefault("a", console.operator.request("Unplug the HV connector"))
    )
    ask.start()
    item = wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, "#requests .request"),
                "the request")[0]  # fmt: skip
    assert item.find_element(By.CLASS_NAME, "instruction").text == "Unplug the HV connector"
    assert browser.find_element(By.ID, "requests-count").text == "1"
    item.find_element(By.CLASS_NAME, "answer-done").click()
    ask.join(timeout=TIMEOUT_S)
    assert got["a"] == "done"
    wait(browser, lambda d: not d.find_elements(By.CSS_SELECTOR, "#requests .request"),
         "the request to go")  # fmt: skip
    # a typed answer is sent as typed
    ask = threading.Thread(
        target=lambda: got.__setitem__("b", console.operator.request("Lift the cover"))
    )
    ask.start()
    item = wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, "#requests .request"),
                "the second request")[0]  # fmt: skip
    item.find_element(By.CLASS_NAME, "answer-text").send_keys("could not: seized bolt")
    item.find_element(By.CLASS_NAME, "answer-send").click()
    ask.join(timeout=TIMEOUT_S)
    assert got["b"] == "could not: seized bolt"


def test_pause_resume_and_stop_reach_the_run_control(browser, console):
    from selenium.webdriver.common.by import By

    ctl = console.control
    browser.get(console.url)
    state = lambda d: d.find_element(By.ID, "control-state").text  # noqa: E731
    wait(browser, lambda d: state(d) == "running", "running")
    browser.find_element(By.ID, "btn-pause").click()
    wait(browser, lambda d: ctl.paused and state(d) == "paused", "paused")
    browser.find_element(By.ID, "btn-resume").click()
    wait(browser, lambda d: not ctl.paused and state(d) == "running", "running again")
    browser.find_element(By.ID, "btn-stop").click()
    browser.switch_to.alert.dismiss()  # the confirmation: cancelled, nothing happens
    assert not ctl.stopped
    browser.find_element(By.ID, "btn-stop").click()
    browser.switch_to.alert.accept()
    wait(browser, lambda d: ctl.stopped and state(d) == "stopped", "stopped")
    assert browser.find_element(By.ID, "btn-pause").get_attribute("disabled") is not None


def test_new_events_appear_without_a_reload(browser, console):
    from selenium.webdriver.common.by import By

    browser.get(console.url)
    wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, "#steps tbody tr"), "the page")
    with Store.open(console.path) as store:
        seq = store.append_event("skill.test.ping", {"n": 1}, part_id="s02.screw01", actor="t")
    li = wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, f'#events li[data-seq="{seq}"]'),
              "the new event")[0]  # fmt: skip
    assert "skill.test.ping" in li.text and "s02.screw01" in li.text
    first = browser.find_element(By.CSS_SELECTOR, "#events li")
    assert first.get_attribute("data-seq") == str(seq)  # newest on top


def test_the_page_takes_the_operator_token_once(browser, tmp_path):
    from selenium.webdriver.common.by import By

    path = tmp_path / "rapid.sqlite"
    with Store.open(path) as store:
        store.import_plan(ioniq5(CellSpec.default()), actor="test")
    token = "operator-token-for-the-test"
    with ConsoleServer(path, control=RunControl(), token=token) as server:
        browser.get(server.url)  # without it: the API refuses, the page says so
        wait(browser, lambda d: "token" in d.find_element(By.ID, "error").text, "the refusal")
        browser.get(f"{server.url}?token={token}")
        wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, "#steps tbody tr"), "the steps")
        assert "token" not in browser.current_url  # not left in the address bar
        browser.refresh()  # kept for the tab
        wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, "#steps tbody tr"), "the steps")
        browser.find_element(By.ID, "btn-pause").click()
        wait(browser, lambda d: server.control.paused, "paused")


def test_a_view_only_console_says_so(browser, tmp_path):
    from selenium.webdriver.common.by import By

    path = tmp_path / "rapid.sqlite"
    with Store.open(path) as store:
        store.import_plan(ioniq5(CellSpec.default()), actor="test")
    with ConsoleServer(path) as server:
        browser.get_log("browser")  # drained: what earlier tests of the module logged
        browser.get(server.url)
        wait(browser, lambda d: d.find_element(By.ID, "control-state").text == "view only", "view")
        # the requests panel is drawn from its own fetch: wait for it, not for the control line
        note = browser.find_element(By.ID, "requests-none")
        wait(browser, lambda d: "view only" in note.text, "the requests panel")
        assert note.is_displayed()
        for button in ("btn-pause", "btn-resume", "btn-stop"):
            assert browser.find_element(By.ID, button).get_attribute("disabled") is not None
        assert not [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]


def test_an_operator_confirms_a_hazardous_step_by_name(browser, tmp_path):
    from selenium.webdriver.common.by import By

    from rapid.skills.safety import SafetyPolicy

    path = tmp_path / "rapid.sqlite"
    with Store.open(path) as store:
        store.import_plan(ioniq5(CellSpec.default()), actor="test")
        policy = SafetyPolicy(CellSpec.default(), store, store.plan_ids()[0])
        with ConsoleServer(path, control=RunControl(), safety=policy) as server:
            browser.get(server.url)
            cell = 'tr[data-step="s04"] td.confirmed'
            button = wait(
                browser,
                lambda d: d.find_elements(By.CSS_SELECTOR, f"{cell} button"),
                "the confirm button",
            )[0]
            assert texts(browser, 'tr[data-step="s01"] td.confirmed') == ["–"]
            button.click()  # no name yet: refused on the page, nothing sent
            wait(browser, lambda d: "your name" in d.find_element(By.ID, "error").text, "refusal")
            assert policy.confirmation("s04") is None
            browser.find_element(By.ID, "operator-name").send_keys("A. Jensen")
            browser.find_element(By.CSS_SELECTOR, f"{cell} button").click()
            browser.switch_to.alert.accept()
            wait(browser, lambda d: texts(d, cell) == ["by A. Jensen"], "the confirmation")
            conf = policy.confirmation("s04")
            assert conf is not None and conf.operator == "A. Jensen"
