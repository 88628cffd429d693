"""The generated report opened in a real headless browser (Debian's chromium, driven by
playwright): every image loads, the console stays clean, every section is on the page, and a
full-page screenshot is saved.

Runs wherever chromium is installed; skipped without it unless the environment variable CI is
set (``.ci/run`` installs chromium, so there a missing browser is a failure). The report is a
small one (``--quick --only`` three cheap sections, one of them MuJoCo's), so the test stays
well under a minute.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists()
                                         else None)
ONLY = ("convergence", "paper_fig3_5", "paper_fig13")
#: flags for a sandbox-less container: no GPU, no network side traffic, no first-run UI
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _need_browser():
    """The playwright module and the chromium path; skip (or fail under CI) without them."""
    missing = []
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
        missing.append("the playwright package (pip install -e '.[dev]')")
    if CHROMIUM is None:
        missing.append("chromium (apt-get install chromium)")
    if missing:
        msg = "the browser test needs " + " and ".join(missing)
        if os.environ.get("CI"):
            pytest.fail(msg + " (CI is set: .ci/run installs them)")
        pytest.skip(msg)
    return sync_playwright, CHROMIUM


def test_report_in_a_browser(tmp_path):
    sync_playwright, chromium = _need_browser()
    pytest.importorskip("mujoco")
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "workbench.report", "--quick", "--only",
                           ",".join(ONLY), "--cable-python", "none", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env={"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
                               "PATH": "/usr/bin:/bin", "HOME": str(tmp_path),
                               "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    errors: list[str] = []
    shot = tmp_path / "report_screenshot.png"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto((out / "index.html").as_uri(), wait_until="load")
            images = page.eval_on_selector_all(
                "img", "els => els.map(e => [e.getAttribute('src'), e.complete, "
                       "e.naturalWidth, e.naturalHeight])")
            ids = page.eval_on_selector_all("section[id], footer[id]", "els => els.map(e => e.id)")
            badges = page.eval_on_selector_all(".badge", "els => els.map(e => e.textContent)")
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    print(f"full-page screenshot: {shot}")
    assert not errors, errors
    assert len(images) >= len(ONLY), images
    bad = [im for im in images if not (im[1] and im[2] > 0 and im[3] > 0)]
    assert not bad, bad
    assert set(ids) >= {"introduction", "robot", "summary", "footer", *ONLY}, ids
    assert "PASS" in badges and "FAIL" not in badges, badges
    assert shot.stat().st_size > 50_000
