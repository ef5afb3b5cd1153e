"""The landing page in headless Chromium (Debian's chromium, playwright; never a downloaded
browser): canvases render, the scene moves with the plant, a GUI gain edit reaches the node,
pause / resume act on the loop, the e-stop is sent. Screenshots go to runs/dashboard-artifacts/.

This file sorts first so it runs while the default reference (eq. 87, 20 s) still moves
the robot.
"""

from __future__ import annotations

import base64
import io
import shutil
import time

import numpy as np
import pytest

pytestmark = pytest.mark.slow

LAUNCH_ARGS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


@pytest.fixture(scope="module")
def page(stack):
    sync_api = pytest.importorskip("playwright.sync_api")
    exe = shutil.which("chromium")
    if exe is None:
        pytest.fail("Debian chromium is not installed (make test installs it)")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=LAUNCH_ARGS, timeout=60_000)
        pg = browser.new_page(viewport={"width": 960, "height": 600})
        pg.set_default_timeout(90_000)  # software WebGL on a 2-core machine shared with the loop
        pg.goto(stack.base + "/", wait_until="domcontentloaded")
        pg.frame_locator("#viser").locator("canvas").first.wait_for(state="visible")
        yield pg
        browser.close()


def test_page_has_canvases_and_the_scene_renders_and_follows_the_plant(stack, page, artifacts):
    assert page.locator("canvas").count() >= 2  # plots in the top-level document
    time.sleep(3.0)  # scene and plots fill in
    clip = page.locator("#viser").bounding_box()  # (an element screenshot of a WebGL iframe stalls)
    a = _pixels(page.screenshot(clip=clip, path=str(artifacts / "scene_1.png")))
    t_a = stack.get("/api/state")["t"]
    time.sleep(2.0)
    b = _pixels(page.screenshot(clip=clip, path=str(artifacts / "scene_2.png")))
    t_b = stack.get("/api/state")["t"]
    page.screenshot(path=str(artifacts / "dashboard.png"))
    colours = len(np.unique(a.reshape(-1, 3) // 8, axis=0))
    assert colours > 50 and a.std() > 5, "the 3-D canvas is blank"
    assert t_b > t_a, "the plant did not advance"
    if t_a < 19.0:  # eq. (87) still moves platform and arm
        assert np.mean(np.any(a != b, axis=2)) > 1e-4, "the scene did not move while the plant did"
    url = page.evaluate("document.querySelector('#panels canvas').toDataURL('image/png')")
    plots = _pixels(base64.b64decode(url.split(",", 1)[1]))  # the plot canvas's own pixels, wherever it is
    assert len(np.unique(plots.reshape(-1, 3), axis=0)) > 3, "plot canvas is blank"


def test_gain_edited_in_the_gui_reaches_the_node(stack, page, artifacts):
    frame = page.frame_locator("#viser")
    frame.get_by_text("Gains: admittance").dispatch_event("click")
    box = frame.get_by_label("inertia", exact=True)
    box.fill("0.9")
    box.press("Enter")
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and stack.get("/api/gains/admittance")["inertia"] != pytest.approx(0.9):
        time.sleep(0.2)
    assert stack.get("/api/gains/admittance")["inertia"] == pytest.approx(0.9)
    assert any(c["origin"] == "gui" and c["name"] == "inertia" and c["ok"] for c in stack.get("/api/gains/log"))
    page.screenshot(path=str(artifacts / "gui_gain.png"))


def test_pause_and_resume_buttons_act_on_the_loop(stack, page):
    page.get_by_role("button", name="Pause", exact=True).click()
    try:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not stack.get("/api/status")["nodes"]["plant"]["counters"]["paused"]:
            time.sleep(0.2)
        t1 = stack.tick()
        time.sleep(0.5)
        assert stack.tick() == t1
    finally:
        page.get_by_role("button", name="Resume", exact=True).click()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and stack.tick() <= t1 + 100:
        time.sleep(0.2)
    assert stack.tick() > t1 + 100


def test_estop_button_stops_the_robot_and_release_resets_it(stack, page, artifacts):
    page.locator("#estop").click()
    try:
        page.wait_for_function("document.getElementById('msg').textContent === 'sent estop'", timeout=5000)
        time.sleep(1.0)
        rates = np.abs(stack.get("/api/state")["wheel_rate"])
        page.screenshot(path=str(artifacts / "estop.png"))
        assert rates.max() < 1e-2 and stack.get("/api/status")["nodes"]["plant"]["counters"].get("estop_latched") == 1
    finally:
        page.get_by_role("button", name="Release e-stop").click()
    page.wait_for_function("document.getElementById('msg').textContent === 'sent reset'", timeout=5000)
