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

from tests.services.conftest import wait_until

pytestmark = [pytest.mark.slow, pytest.mark.realtime]  # the plant advancing within a wall-clock bound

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


SCENE_ADVANCE_S = 0.5  # plant time [s] between the two scene screenshots (2 s of wall time at the stack's 0.25x)


def _scene_drawn(px: np.ndarray) -> bool:
    return len(np.unique(px.reshape(-1, 3) // 8, axis=0)) > 50 and px.std() > 5


def _plot_colours(page) -> int:
    url = page.evaluate("document.querySelector('#panels canvas').toDataURL('image/png')")
    plots = _pixels(base64.b64decode(url.split(",", 1)[1]))  # the plot canvas's own pixels, wherever it is
    return len(np.unique(plots.reshape(-1, 3), axis=0))


def test_page_has_canvases_and_the_scene_renders_and_follows_the_plant(stack, page, artifacts):
    assert page.locator("canvas").count() >= 2  # plots in the top-level document
    clip = page.locator("#viser").bounding_box()  # (an element screenshot of a WebGL iframe stalls)
    shot: dict[str, np.ndarray] = {}

    def scene_filled_in() -> bool:
        shot["a"] = _pixels(page.screenshot(clip=clip, path=str(artifacts / "scene_1.png")))
        return _scene_drawn(shot["a"])

    # software WebGL on 2 shared cores: a screenshot can take seconds, so the bound is generous
    assert wait_until(scene_filled_in, timeout=90, every=0.5), "the 3-D canvas is still blank after 90 s"
    assert wait_until(lambda: _plot_colours(page) > 3, timeout=30, every=0.2), "plot canvas is blank after 30 s"
    a, t_a = shot["a"], stack.get("/api/state")["t"]
    assert wait_until(lambda: stack.get("/api/state")["t"] >= t_a + SCENE_ADVANCE_S, timeout=30, every=0.1), \
        f"the plant did not advance {SCENE_ADVANCE_S} s within 30 s (from t = {t_a})"
    b = _pixels(page.screenshot(clip=clip, path=str(artifacts / "scene_2.png")))
    page.screenshot(path=str(artifacts / "dashboard.png"))
    if t_a < 19.0:  # eq. (87) still moves platform and arm
        assert np.mean(np.any(a != b, axis=2)) > 1e-4, "the scene did not move while the plant did"


def test_gain_edited_in_the_gui_reaches_the_node(stack, page, artifacts):
    frame = page.frame_locator("#viser")
    frame.get_by_text("Gains: admittance").dispatch_event("click")
    box = frame.get_by_label("inertia", exact=True)
    box.fill("0.9")
    box.press("Enter")
    assert wait_until(lambda: stack.get("/api/gains/admittance")["inertia"] == pytest.approx(0.9), timeout=10,
                      every=0.2), f"the node's inertia is {stack.get('/api/gains/admittance')['inertia']} 10 s after"
    assert any(c["origin"] == "gui" and c["name"] == "inertia" and c["ok"] for c in stack.get("/api/gains/log"))
    page.screenshot(path=str(artifacts / "gui_gain.png"))


def test_pause_and_resume_buttons_act_on_the_loop(stack, page):
    page.get_by_role("button", name="Pause", exact=True).click()
    try:
        assert wait_until(lambda: stack.get("/api/status")["nodes"]["plant"]["counters"]["paused"], timeout=5,
                          every=0.2), "the plant's status does not say paused 5 s after the click"
        t1 = stack.tick()
        time.sleep(0.5)  # the property under test: half a second of wall time passes and the tick stands still
        assert stack.tick() == t1
    finally:
        page.get_by_role("button", name="Resume", exact=True).click()
    assert wait_until(lambda: stack.tick() > t1 + 100, timeout=5, every=0.2), \
        f"the plant made {stack.tick() - t1} <= 100 ticks within 5 s of Resume"


def test_estop_button_stops_the_robot_and_release_resets_it(stack, page, artifacts):
    page.locator("#estop").click()
    try:
        page.wait_for_function("document.getElementById('msg').textContent === 'sent estop'", timeout=5000)
        t_sent = stack.get("/api/state")["t"]
        seen: dict = {}

        def stopped() -> bool:
            latched = stack.get("/api/status")["nodes"]["plant"]["counters"].get("estop_latched") == 1
            seen.update(stack.get("/api/state"))
            return latched and np.abs(seen["wheel_rate"]).max() < 1e-2

        assert wait_until(stopped, timeout=10, every=0.1), \
            f"10 s after the e-stop, latched and every wheel below 1e-2 rad/s? {seen.get('wheel_rate')}"
        # within 0.25 s of plant time: the 1 s of wall time this test used to sleep, at the stack's 0.25x
        assert seen["t"] - t_sent <= 0.25, f"the wheels took {seen['t'] - t_sent:.3f} s of plant time to stop"
        page.screenshot(path=str(artifacts / "estop.png"))
    finally:
        page.get_by_role("button", name="Release e-stop").click()
    page.wait_for_function("document.getElementById('msg').textContent === 'sent reset'", timeout=5000)
