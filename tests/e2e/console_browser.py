"""Shared helpers of the console's browser tests: a headless Chromium, condition waits, reading
the page in one script call, and the screenshots the docs show (written only when
`RAPID_CONSOLE_SCREENSHOTS` names a folder: `make console-screenshots`)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
needs_chromium = pytest.mark.skipif(
    not (CHROMIUM and DRIVER),
    reason="needs Chromium and its driver (Debian: chromium chromium-driver; make setup installs "
    "them)",
)
TIMEOUT_S = 20


def chromium(width: int = 1280, height: int = 1000):
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={width},{height}", "--hide-scrollbars"):  # fmt: skip
        opts.add_argument(arg)
    opts.binary_location = CHROMIUM
    driver = webdriver.Chrome(options=opts, service=Service(DRIVER))
    driver.set_page_load_timeout(TIMEOUT_S)
    return driver


def wait(driver, predicate, what: str, timeout_s: float = TIMEOUT_S):
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, timeout_s, poll_frequency=0.02).until(
        lambda d: predicate(d), message=f"timed out waiting for {what}"
    )


def js(driver, script: str, *args):
    return driver.execute_script(script, *args)


def texts(driver, selector: str, prop: str = "textContent") -> list:
    """`prop` of every element matching `selector`, read in the page in one call."""
    return driver.execute_script(
        "return [...document.querySelectorAll(arguments[0])].map("
        "e => arguments[1].split('.').reduce((o, k) => o[k], e))",
        selector,
        prop,
    )


def screenshot(driver, element_id: str, name: str) -> None:
    """Save the element as docs/console/<name>.png (palette PNG, small) when asked to."""
    folder = os.environ.get("RAPID_CONSOLE_SCREENSHOTS")
    if not folder:
        return
    from io import BytesIO

    from PIL import Image
    from selenium.webdriver.common.by import By

    element = driver.find_element(By.ID, element_id)
    js(driver, "arguments[0].scrollIntoView({block: 'start'}); window.scrollBy(0, -70);", element)
    img = Image.open(BytesIO(element.screenshot_as_png)).convert("RGB")
    if img.width > 1100:
        img = img.resize((1100, round(img.height * 1100 / img.width)), Image.LANCZOS)
    out = Path(folder) / f"{name}.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    # a 256-colour palette (octree: small coloured marks keep their colour), optimised
    img.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(out, optimize=True)


def click_map_at(driver, x_b: float, y_b: float) -> None:
    """Click the cover map at the pack point (x, y) in `battery` [m] with the mouse."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    svg = driver.find_element(By.ID, "cover-map")
    js(driver, "arguments[0].scrollIntoView({block: 'center'});", svg)
    dx, dy = js(
        driver,
        """
        const [svg, xb, yb] = arguments;
        const [L, W] = S.status.plan.pack_size_m;
        const s = Math.min(960 / L, 560 / W);
        const pt = svg.createSVGPoint();
        pt.x = 20 + (xb + L / 2) * s; pt.y = 20 + (W / 2 - yb) * s;
        const p = pt.matrixTransform(svg.getScreenCTM());
        const r = svg.getBoundingClientRect();
        return [p.x - (r.left + r.width / 2), p.y - (r.top + r.height / 2)];
        """,
        svg,
        x_b,
        y_b,
    )
    ActionChains(driver).move_to_element_with_offset(svg, round(dx), round(dy)).click().perform()
