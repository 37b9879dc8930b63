"""The dashboard in a real headless Chromium (Debian's, driven by Playwright) against a live `encore serve`
with two worker processes: sign in, open a cell, start a development run from the page and watch it
finish live, play an episode's video, freeze and seal from the pages and watch the sealed band count
up without outcomes, open a pack, the workers and the leaderboard. Screenshots of every step are saved
under the test's tmp directory and copied to /tmp/encore-screenshots/."""

import os
import re
import shutil
import threading
import time
from pathlib import Path

import httpx
import pytest

from tests.conftest import EXAMPLES, PICK_PLACE_CELL
from tests.live import LiveServer, encore, wait_for_job

pytestmark = pytest.mark.e2e

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SCREENSHOTS = Path("/tmp/encore-screenshots")
PACK_CELL = "mw.pick-place.stock.k3"

playwright_api = pytest.importorskip("playwright.sync_api")
if not os.path.exists(CHROMIUM):
    pytest.skip(f"{CHROMIUM} is not installed (apt-get install chromium)", allow_module_level=True)


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    server = LiveServer(tmp_path_factory.mktemp("dashboard-serve")).start()
    try:
        yield server.env
    finally:
        server.stop()


class Shots:
    def __init__(self, directory: Path):
        self.directory, self.taken = directory, []
        directory.mkdir(parents=True, exist_ok=True)

    def __call__(self, page, name: str) -> None:
        path = self.directory / f"{len(self.taken) + 1:02d}-{name}.png"
        page.screenshot(path=str(path), full_page=True)
        self.taken.append(path)

    def publish(self) -> None:
        if SCREENSHOTS.exists():
            shutil.rmtree(SCREENSHOTS)
        SCREENSHOTS.mkdir(parents=True)
        for path in self.taken:
            shutil.copy(path, SCREENSHOTS / path.name)


def wait_for(page, expression: str, timeout: float) -> None:
    """Poll a JavaScript expression (Playwright's wait_for_function evaluates strings, which the
    dashboard's Content-Security-Policy forbids, as it should)."""
    deadline = time.monotonic() + timeout
    while not page.evaluate(expression):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {expression}")
        time.sleep(0.2)


def sign_in(page, url: str, key: str, target: str) -> None:
    page.goto(f"{url}{target}")
    assert "/signin?next=" in page.url  # anonymous: sent to sign in, and back afterwards
    page.fill("#key", key)
    page.click("form.signin button")
    page.wait_for_url(f"{url}{target}")


def test_the_dashboard_in_a_browser(live, tmp_path, pick_place_demos):
    started = time.monotonic()
    phases: list[tuple[str, float]] = []

    def phase(name: str) -> None:
        phases.append((name, round(time.monotonic() - started, 1)))

    url, admin_key = live["ENCORE_URL"], live["ENCORE_KEY"]
    agent_key = encore("keys", "create", "--role", "agent", "--cell", PICK_PLACE_CELL, env=live).stdout.strip()
    agent_env = {**live, "ENCORE_KEY": agent_key}
    example = (EXAMPLES / "metaworld_pick_place.py").read_text()
    second = tmp_path / "pick_place_v2.py"
    second.write_text(example.replace("HOVER_M = 0.10", "HOVER_M = 0.11"))
    encore("submit", str(EXAMPLES / "metaworld_pick_place.py"), "--cell", PICK_PLACE_CELL, env=agent_env)
    encore("submit", str(second), "--cell", PICK_PLACE_CELL, env=agent_env)
    upload = {}

    def ingest():  # the admin uploads demonstrations while the agent works
        upload["response"] = httpx.post(f"{url}/api/v1/tasks/mw.pick-place/demonstrations",
                                        content=pick_place_demos.read_bytes(), timeout=120,
                                        headers={"Authorization": f"Bearer {admin_key}",
                                                 "Content-Type": "application/x-hdf5"})

    uploader = threading.Thread(target=ingest)
    uploader.start()
    shots = Shots(tmp_path / "screenshots")
    outside: list[str] = []
    phase("set up")
    try:
        with playwright_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            context = browser.new_context(viewport={"width": 1280, "height": 900})
            context.on("request", lambda r: outside.append(r.url) if not r.url.startswith((url, "data:", "blob:")) else None)
            page = context.new_page()
            page.on("dialog", lambda dialog: dialog.accept())  # the freeze and seal confirmations

            # the agent's owner signs in and opens the cell
            page.goto(f"{url}/cells")
            shots(page, "signin")
            sign_in(page, url, agent_key, "/cells")
            assert page.locator("table.cells tbody tr").count() == 1
            page.goto(f"{url}/suites")  # the agent's one axis has a start frame, rendered now
            wait_for(page, "[...document.images].every(i => i.complete && i.naturalWidth > 0)", 60)
            assert page.locator("figure.start img").count() == 1
            shots(page, "suites")
            page.goto(f"{url}/cells")
            page.click(f"text={PICK_PLACE_CELL}")
            page.wait_for_url(f"{url}/cells/{PICK_PLACE_CELL}")
            shots(page, "cell")

            # a development run of v2 from the page, watched until it finishes without a reload
            page.fill("#run-seeds", "51-52")
            page.click("text=Start a development run")
            page.wait_for_url(re.compile(r".*/runs/\d+$"))
            run_id = int(page.url.rsplit("/", 1)[1])
            loaded = page.evaluate("window.encore.loadedAt")
            shots(page, "run-started")
            wait_for(page, "document.querySelector('[data-field=progress]').textContent === '2/2'", 90)
            page.wait_for_selector('tr[data-seed="52"] [data-field="media"] a')
            assert page.evaluate("window.encore.loadedAt") == loaded  # live, not reloaded
            assert page.evaluate("window.encore.events") >= 2
            # the agent is not told whether a development episode succeeded
            assert page.locator('tr[data-seed="51"] [data-field="outcome"] .badge').inner_text() == "finished"
            shots(page, "run-finished-live")
            phase("development run")

            # the agent freezes v2 from the cell page and signs out
            page.goto(f"{url}/cells/{PICK_PLACE_CELL}")
            page.click("form[action$='/freeze'] button >> nth=0")
            page.wait_for_url(re.compile(rf".*/cells/{re.escape(PICK_PLACE_CELL)}"))
            assert "frozen" in page.locator("#sealed").inner_text().lower()
            page.click("nav button.link")
            page.wait_for_url(re.compile(r".*/signin$"))

            # the admin seals it and watches the band count up, with no outcome in sight
            sign_in(page, url, admin_key, f"/cells/{PICK_PLACE_CELL}")
            page.click("text=Run the sealed evaluation")
            page.wait_for_url(re.compile(r".*/runs/\d+$"))
            sealed_run = page.url
            page.goto(f"{url}/cells/{PICK_PLACE_CELL}")
            wait_for(page, "parseInt(document.querySelector('#sealed [data-field=progress]').textContent) >= 4", 60)
            mid = page.locator("#sealed [data-field=progress]").inner_text()
            assert re.fullmatch(r"\d+/50", mid) and mid != "50/50"
            sealed_text = page.locator("#sealed").inner_text()
            assert "success" not in sealed_text.replace("successes", "") and "outcomes sealed" in sealed_text
            shots(page, "sealed-band-counting")
            page.goto(sealed_run)
            assert page.locator("table.episodes").count() == 0 and "sealed evaluation" in page.inner_text("main")
            shots(page, "sealed-run")
            phase("sealed band started")

            # while the band runs: an episode and its video, the version and its diff, a pack, the workers
            page.goto(f"{url}/runs/{run_id}/episodes/51")
            for _ in range(60):  # the video is drawn in the worker's video process after the result: wait for it
                if page.locator("#episode-video").count():
                    break
                time.sleep(1)
                page.reload()
            wait_for(page, "document.getElementById('episode-video').readyState >= 2", 20)
            page.evaluate("document.getElementById('episode-video').play()")
            wait_for(page, "document.getElementById('episode-video').currentTime > 0.3", 20)
            duration = page.evaluate("document.getElementById('episode-video').duration")
            assert duration > 0.5, duration
            assert page.locator(".gallery img").count() >= 1 and page.locator("svg.timeline").count() == 1
            page.evaluate("document.getElementById('episode-video').pause()")
            shots(page, "episode")

            page.click("text=v2 >> nth=0")
            page.wait_for_url(re.compile(r".*/versions/\d+$"))
            assert page.locator("pre.code .k").count() > 10 and page.locator("pre.diff .dadd").count() == 1
            shots(page, "version")

            uploader.join(120)
            assert wait_for_job(url, admin_key, upload["response"])["state"] == "done"
            page.goto(f"{url}/cells/{PACK_CELL}")
            page.click("#packs table a >> nth=0")
            page.wait_for_url(re.compile(r".*/packs/[0-9a-f]{64}$"))
            wait_for(page, "[...document.images].every(i => i.complete && i.naturalWidth > 0)", 20)
            assert page.locator("table.keyframes tbody tr").count() >= 2 and page.locator("svg.chart").count() >= 3
            shots(page, "pack")

            page.goto(f"{url}/workers")
            assert page.locator("section").first.locator("tbody tr").count() == 2
            shots(page, "workers")
            page.goto(f"{url}/tasks/mw.pick-place")
            wait_for(page, "[...document.images].every(i => i.complete && i.naturalWidth > 0)", 60)
            shots(page, "task-start-frames")
            page.goto(f"{url}/")
            shots(page, "overview")
            phase("pages during the band")

            # the band completes; the cell page reloads itself once to show the released result
            page.goto(f"{url}/cells/{PICK_PLACE_CELL}")
            page.wait_for_selector("#sealed [data-field=successes]:not(.muted)", timeout=120_000)
            page.wait_for_load_state()
            assert "50/50" in page.locator("#sealed").inner_text()
            shots(page, "sealed-released")
            phase("sealed band released")
            page.goto(f"{url}/tasks/mw.pick-place")  # the workers are free now: the start frames arrive in place
            wait_for(page, "document.querySelectorAll('img[data-pending]').length === 0", 120)
            wait_for(page, "[...document.images].every(i => i.complete && i.naturalWidth > 0)", 20)
            shots(page, "task-start-frames-rendered")
            page.goto(f"{url}/leaderboard")
            assert page.locator("#bars svg rect").count() >= 1 and page.locator("#development svg").count() == 1
            shots(page, "leaderboard")
            page.goto(f"{url}/jail")
            shots(page, "jail")
            browser.close()
    finally:
        uploader.join(120)
        shots.publish()
    phase("done")
    assert not outside, outside[:5]  # nothing was fetched from outside the server
    print(f"browser test phases (s since start): {phases}; screenshots in {SCREENSHOTS}")
