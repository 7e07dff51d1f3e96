"""The main job with the operator in the loop: `rapid demo --console` serves the console, the
demo's hand-over requests wait until a person clicks Done in a real (headless) browser, and the
report counts exactly those hand-overs."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time

import pytest

webdriver = pytest.importorskip("selenium.webdriver")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif(not (CHROMIUM and DRIVER), reason="needs chromium and chromium-driver")
@pytest.mark.timeout(240)
def test_the_demo_waits_for_the_operator_in_the_console(tmp_path):
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By

    port = _free_port()
    out = tmp_path / "demo"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rapid.cli", "demo", "--out", str(out), "--max-parts", "2",
         "--no-progress", "--console", str(port)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    opts = Options()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(arg)
    opts.binary_location = CHROMIUM
    driver = webdriver.Chrome(options=opts, service=Service(DRIVER))
    answered: dict[str, str] = {}  # request id -> instruction, each counted once
    saw_running = False
    try:
        deadline = time.monotonic() + 200
        loaded = False
        while proc.poll() is None and time.monotonic() < deadline:
            if not loaded:
                try:
                    driver.get(f"http://127.0.0.1:{port}/")
                    loaded = True
                except Exception:  # not listening yet
                    time.sleep(0.5)
                    continue
            state = driver.execute_script(
                "return document.getElementById('control-state').textContent"
            )
            saw_running |= state == "running"
            for item in driver.find_elements(By.CSS_SELECTOR, "#requests .request"):
                try:
                    rid = item.get_attribute("data-id")
                    if rid in answered:
                        continue
                    text = item.find_element(By.CLASS_NAME, "instruction").text
                    item.find_element(By.CLASS_NAME, "answer-done").click()
                    answered[rid] = text
                except Exception:  # answered and removed between the calls
                    pass
            time.sleep(0.3)
        rc = proc.wait(timeout=30)
    finally:
        driver.quit()
        if proc.poll() is None:
            proc.kill()
    log = proc.stdout.read()
    assert rc == 0, log
    assert f"operator console: http://127.0.0.1:{port}/" in log
    assert saw_running
    report = json.loads((out / "report.json").read_text())
    # every hand-over went through the console, one click each (seed 0: the first pack has one
    # large screw the robot cannot take out)
    assert len(answered) >= 1
    assert report["handed_to_operator"] == len(answered), (answered, report)
    assert all("by hand" in a for a in answered.values())
