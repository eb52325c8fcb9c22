"""A recording opens in the Rerun web viewer (headless Chromium) on its blueprint, views filled."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pbrl_gym.viz import RerunLogger

ARTIFACTS = Path(
    os.environ.get("PBRL_TEST_ARTIFACTS", Path(__file__).parents[1] / "test-artifacts")
)
CHROMIUM = "/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else shutil.which("chromium")
# (name, (x0, y0, x1, y1)) of each view at a 1200x760 viewport, and what fills it.
VIEWS = {
    "reward traces": ((40, 65, 715, 190), "lines"),
    "episode returns": ((40, 240, 715, 365), "lines"),
    "q estimate": ((40, 415, 715, 540), "lines"),
    "accuracy": ((40, 590, 355, 715), "lines"),
    "labels": ((385, 590, 715, 715), "lines"),
    "video": ((730, 65, 1190, 380), "image"),
    "pairs": ((730, 415, 1190, 715), "text"),
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _recording(path: Path) -> None:
    rng = np.random.default_rng(0)
    with RerunLogger(path) as log:
        for step in range(100, 2001, 100):
            log("episode", step, {"return_true": step / 10, "return_learned": step / 20})
            log("eval", step, {"q/estimate": step / 5, "q/true_discounted": step / 6})
            log("feedback", step, {"accuracy": 0.6 + step / 5000, "labels": step / 20})
        log.log_reward_traces(2000, [rng.normal(size=300)], [rng.normal(size=300)])
        frames = rng.integers(0, 255, (10, 48, 48, 3), dtype=np.uint8)
        log.log_episode_frames(2000, frames, every=20)
        log.log_feedback_pairs(2000, np.arange(5), (rng.normal(size=5), rng.normal(size=5)),
                               np.array([0.0, 1.0, 0.5, 1.0, 0.0]), teacher="web:ana")  # fmt: skip


def _filled(img: np.ndarray, box: tuple[int, int, int, int], kind: str) -> bool:
    x0, y0, x1, y1 = box
    part = img[y0:y1, x0:x1, :3].astype(int)
    if kind == "lines":  # coloured series pixels (the empty plot is grey on white)
        return int(((part.max(-1) - part.min(-1)) > 60).sum()) > 150
    if kind == "image":
        return float(part.std()) > 30
    return int((part.max(-1) < 90).sum()) > 800  # dark text pixels


@pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (apt-get install -y chromium)"
)
def test_recording_opens_in_the_web_viewer_with_its_views_filled(tmp_path):
    import imageio.v3 as iio
    from playwright.sync_api import sync_playwright

    path = tmp_path / "run.rrd"
    _recording(path)
    web, grpc = _free_port(), _free_port()
    rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
    proc = subprocess.Popen(
        [rerun, "--web-viewer", "--renderer", "webgl", str(path),
         "--web-viewer-port", str(web), "--port", str(grpc)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env=dict(os.environ, RERUN_ANALYTICS="0"), start_new_session=True,
    )  # fmt: skip
    # `rerun` is a Python launcher that starts the viewer binary as its child: the whole
    # session is killed at the end, or the viewer outlives the test, busy on a core.
    url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A{grpc}%2Fproxy&renderer=webgl"
    shot = ARTIFACTS / "rerun-viewer.png"
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=[
                "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader"])  # fmt: skip
            page = browser.new_page(viewport={"width": 1200, "height": 760})
            deadline = time.monotonic() + 60
            while True:
                try:
                    page.goto(url)
                    break
                except Exception:  # the viewer's server is still starting
                    assert time.monotonic() < deadline, "the Rerun web viewer never answered"
                    time.sleep(1)
            deadline = time.monotonic() + 240
            empty = list(VIEWS)
            while empty and time.monotonic() < deadline:
                page.wait_for_timeout(5000)
                page.screenshot(path=str(shot), timeout=180_000)
                img = iio.imread(shot)
                empty = [n for n, (box, kind) in VIEWS.items() if not _filled(img, box, kind)]
            browser.close()
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    assert empty == [], f"views still empty in {shot}: {empty}"
