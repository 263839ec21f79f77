"""The browser viewer (``pbjax view``) in Debian's headless Chromium, driven by Selenium.

One server (on a free port of 127.0.0.1) and one browser for the module. The page loads a
generated map, the test clicks a start and a goal it picked on its own copy of that map, runs
one planner and then two side by side, and checks what the page shows against what the test
computes itself: the nine metrics from ``pbjax.eval.metrics`` for the same problem (time and
memory are measured per run, so only checked to be numbers), and the path's pixels on the
canvas at the waypoints of the test's own plan. A click on a blocked cell must show an error.

Skips with a message where chromium / chromedriver or selenium are missing. With
``PBJAX_UPDATE_DOCS=1`` the screenshot is also written to ``docs/images/viewer.png``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections import deque
from pathlib import Path

import jax
import numpy as np
import pytest

from pbjax import maps, planners
from pbjax.eval import metrics as eval_metrics
from pbjax.types import make_problems
from pbjax.viz.viewer import METRIC_NAMES, ViewerServer

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
FAMILY, SEED, SIZE = "block", 5, 32
DOCS = Path(__file__).resolve().parents[2] / "docs" / "images"

pytestmark = pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="the browser tests need Debian's headless Chromium: apt-get install chromium chromium-driver",
)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with ViewerServer(0, data=None) as srv:
        yield srv


@pytest.fixture(scope="module")
def browser():
    webdriver = pytest.importorskip("selenium.webdriver", reason="the browser tests need selenium (pip install -e '.[dev]')")
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="pbjax-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=1380,800", f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    drv = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
    drv.set_page_load_timeout(60)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def wait(cond, timeout=60.0, what="the page"):
    t0 = time.time()
    while time.time() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def problem():
    """The map the page generates (the same family, seed and size), and a start and goal
    picked here: the goal the free cell reachable farthest (in moves) from the map's start."""
    p = maps.generate(FAMILY, jax.random.key(SEED), 1, shape=(SIZE, SIZE))
    occ = np.asarray(p.map_of(0))
    s = tuple(int(v) for v in np.asarray(p.start[0]))
    seen = {s: 0}
    q = deque([s])
    while q:  # breadth-first over 4-neighbours (all of them are legal moves)
        r, c = q.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            v = (r + dr, c + dc)
            if 0 <= v[0] < SIZE and 0 <= v[1] < SIZE and not occ[v] and v not in seen:
                seen[v] = seen[(r, c)] + 1
                q.append(v)
    g = max(seen, key=lambda v: (seen[v], v))
    blocked = tuple(int(v) for v in np.argwhere(occ)[len(np.argwhere(occ)) // 2])
    return occ, s, g, blocked


def page_ready(browser, server):
    browser.get(server.url)
    wait(lambda: browser.execute_script("return document.body.dataset.ready === '1'"), what="the page to load")


def load_map(browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    Select(browser.find_element(By.ID, "family")).select_by_value(FAMILY)
    for el, v in (("seed", SEED), ("size", SIZE), ("duration", 0.5)):
        e = browser.find_element(By.ID, el)
        e.clear()
        e.send_keys(str(v))
    browser.find_element(By.ID, "load").click()
    wait(lambda: f"{SIZE} x {SIZE}" in browser.find_element(By.ID, "message").text, what="the map to load")


def click_cell(browser, cell, k=0):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    canvas = browser.find_element(By.ID, f"canvas-{k}")
    w = canvas.size["width"]
    scale = w / SIZE
    dx = (cell[1] + 0.5) * scale - w / 2  # offsets from the element's centre
    dy = (cell[0] + 0.5) * scale - canvas.size["height"] / 2
    ActionChains(browser).move_to_element_with_offset(canvas, int(round(dx)), int(round(dy))).click().perform()


def shown_metrics(browser, k):
    from selenium.webdriver.common.by import By

    return {m: browser.find_element(By.ID, f"metric-{m}-{k}").text for m in METRIC_NAMES}


def expected_metrics(occ, s, g, name):
    p = make_problems(occ, np.asarray(s), np.asarray(g))
    r = planners.make(name).plan(jax.random.key(0), p)
    m = eval_metrics(p, r, movement=planners.movement_of(planners.make(name)))
    n = int(r.path_len[0])
    return {k: np.asarray(v)[0] for k, v in m.items()}, np.asarray(r.path[0, :n])


def check_metrics(shown, want):
    assert shown["success"] == ("yes" if want["success"] else "no")
    for m in ("path_length", "distance_left", "path_deviation", "search_space", "obstacle_clearance", "smoothness"):
        v = float(want[m])
        if np.isnan(v):
            assert shown[m] == "n/a", m
        else:
            assert abs(float(shown[m]) - v) < 1e-3, (m, shown[m], v)
    assert float(shown["time"]) > 0  # ms, measured by the server
    assert float(shown["max_memory"]) > 0  # MB, the compiled kernel's


def path_pixels_red(browser, path, k=0):
    """Fraction of the inner waypoints whose canvas pixel is the path's red."""
    scale = browser.execute_script(f"return document.getElementById('canvas-{k}').width") / SIZE
    pts = [[int((q[1] + 0.5) * scale), int((q[0] + 0.5) * scale)] for q in path[1:-1]]
    rgb = browser.execute_script(
        f"const ctx = document.getElementById('canvas-{k}').getContext('2d');"
        "return arguments[0].map(p => Array.from(ctx.getImageData(p[0], p[1], 1, 1).data.slice(0, 3)));", pts)
    red = [abs(c[0] - 214) < 12 and abs(c[1] - 39) < 12 and abs(c[2] - 40) < 12 for c in rgb]
    return sum(red) / max(len(red), 1)


def test_page_plans_a_clicked_problem_and_shows_the_metrics(browser, server, problem, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    occ, s, g, _ = problem
    page_ready(browser, server)
    names = [o.get_attribute("value") for o in Select(browser.find_element(By.ID, "planner-0")).options]
    assert {"astar", "dijkstra", "wavefront"} <= set(names)
    load_map(browser)
    Select(browser.find_element(By.ID, "planner-0")).select_by_value("astar")
    click_cell(browser, s)  # the first click sets the start, the next the goal
    click_cell(browser, g)
    assert browser.find_element(By.ID, "start-cell").text == f"({s[0]}, {s[1]})"
    assert browser.find_element(By.ID, "goal-cell").text == f"({g[0]}, {g[1]})"
    browser.find_element(By.ID, "run").click()
    wait(lambda: browser.execute_script("return document.getElementById('canvas-0').dataset.done === '1'"), what="the run")
    want, path = expected_metrics(occ, s, g, "astar")
    assert want["success"] and len(path) > 10
    check_metrics(shown_metrics(browser, 0), want)
    assert path_pixels_red(browser, path) > 0.9  # the path is drawn where the test's own plan runs
    assert "astar" in browser.find_element(By.ID, "status-0").text

    # two planners side by side on the same problem
    browser.find_element(By.ID, "compare").click()
    Select(browser.find_element(By.ID, "planner-1")).select_by_value("dijkstra")
    browser.find_element(By.ID, "run").click()
    wait(lambda: browser.execute_script(
        "return ['canvas-0', 'canvas-1'].every(i => document.getElementById(i).dataset.done === '1')"), what="both runs")
    check_metrics(shown_metrics(browser, 0), want)
    want_d, path_d = expected_metrics(occ, s, g, "dijkstra")
    check_metrics(shown_metrics(browser, 1), want_d)
    assert path_pixels_red(browser, path_d, k=1) > 0.9
    assert browser.find_element(By.ID, "metrics-head-1").text == "dijkstra"

    shot = tmp_path / "viewer.png"
    browser.save_screenshot(str(shot))
    assert shot.stat().st_size > 10_000
    if os.environ.get("PBJAX_UPDATE_DOCS") == "1":
        DOCS.mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, DOCS / "viewer.png")


def test_click_on_a_blocked_cell_shows_the_error(browser, server, problem):
    from selenium.webdriver.common.by import By

    occ, s, g, blocked = problem
    assert occ[blocked]
    page_ready(browser, server)
    load_map(browser)
    before = browser.find_element(By.ID, "start-cell").text
    click_cell(browser, blocked)
    msg = browser.find_element(By.ID, "message").text
    assert f"cell ({blocked[0]}, {blocked[1]}) is blocked" in msg
    assert browser.find_element(By.ID, "start-cell").text == before  # the start did not move
