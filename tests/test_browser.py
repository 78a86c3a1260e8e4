"""The panel in a real browser: JupyterLab, notebook 02, headless Chromium.

JupyterLab is started on 127.0.0.1 with a random free port and a random token (its settings,
data and runtime folders in a temporary folder, the notebook copied there, outputs under it),
and Debian's Chromium is driven by Playwright with ``executable_path`` (no browser is ever
downloaded). The test runs every cell of notebook 02, then works the first panel while the
world runs: clicks state buttons and presses their keys over the world, switches to testing,
corrects, presses correct, and saves. It then checks, from the saved trace and trained file
alone, that each choice was recorded on the very tick the panel's log gave for it (between the
ticks shown just before and just after it) and that the HFA trained, and keeps a screenshot of
the panel as an artefact (out/test-artifacts/browser-panel.png).

Without Chromium (or Playwright) the test fails saying how to install it; it is never skipped.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "02-training-in-the-panel.ipynb"
CHROMIUM = Path(os.environ.get("HITAB_CHROMIUM", "/usr/bin/chromium"))
ARTIFACTS = ROOT / "out" / "test-artifacts"
# What the machine's closed network needs (no background connections), and root needs.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-quic"]
LAB_SETTINGS = {
    # Every cell in the page (JupyterLab otherwise leaves cells out of view out of the DOM).
    "@jupyterlab/notebook-extension/tracker.jupyterlab-settings": {"windowingMode": "none"},
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings": {
        "fetchNews": "false", "checkForUpdates": False},
}
LOG_LINE = re.compile(r"tick (\d+): (switch|correction) (\w+) \(\d+ examples?\) \((button|key)\)")


def require_browser() -> None:
    if not CHROMIUM.is_file() or not os.access(CHROMIUM, os.X_OK):
        pytest.fail(f"Chromium is not installed at {CHROMIUM}: the browser test drives Debian's "
                    "chromium. Install it with `bash tools/bootstrap.sh setup` as root, or "
                    "`apt-get install chromium`, or point HITAB_CHROMIUM at a Chromium binary.",
                    pytrace=False)
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.fail("Playwright is not installed: run `bash tools/bootstrap.sh setup` "
                    "(pip install -e '.[test,notebook]').", pytrace=False)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def start_lab(home: Path, port: int, token: str) -> subprocess.Popen:
    config = home / "jupyter-config"
    for name, value in LAB_SETTINGS.items():
        path = config / "lab" / "user-settings" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(value), encoding="utf-8")
    env = {**os.environ, "JUPYTER_CONFIG_DIR": str(config),
           "JUPYTER_DATA_DIR": str(home / "jupyter-data"),
           "JUPYTER_RUNTIME_DIR": str(home / "jupyter-runtime"),
           "HITAB_REPOSITORY": str(ROOT), "HITAB_NOTEBOOK_OUT": str(home / "out"),
           "MPLBACKEND": "Agg"}
    command = [sys.executable, "-m", "jupyterlab", "--no-browser", "--allow-root",
               "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}",
               "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}",
               f"--ServerApp.root_dir={home}", "--LabApp.expose_app_in_browser=True",
               "--LabApp.extension_manager=readonly",
               "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
    log = open(home / "lab.log", "wb")
    return subprocess.Popen(command, cwd=home, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def wait_for_lab(lab: subprocess.Popen, port: int, token: str, home: Path,
                 timeout: float = 90) -> None:
    deadline = time.monotonic() + timeout
    url = f"http://127.0.0.1:{port}/api/status?token={token}"
    while time.monotonic() < deadline:
        if lab.poll() is not None:
            pytest.fail("JupyterLab exited at start:\n" + (home / "lab.log").read_text()[-3000:])
        try:
            with urllib.request.urlopen(url, timeout=2) as answer:
                if answer.status == 200:
                    return
        except OSError:
            time.sleep(0.5)
    pytest.fail("JupyterLab did not answer in time:\n" + (home / "lab.log").read_text()[-3000:])


def stop_lab(lab: subprocess.Popen) -> None:
    """End the server and the kernels it started (its whole process group)."""
    if lab.poll() is None:
        os.killpg(lab.pid, signal.SIGTERM)
        try:
            lab.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(lab.pid, signal.SIGKILL)
            lab.wait(timeout=10)


def tick_of(panel) -> int:
    return int(panel.locator(".hitab-tick").text_content())


def test_the_panel_trains_goto_in_a_real_browser(tmp_path: Path) -> None:
    require_browser()
    from playwright.sync_api import sync_playwright

    from hitab_dsl.learning.export import trace_hash
    from hitab_dsl.learning.traces import read_trace
    from hitab_dsl.model import load_library

    home = tmp_path / "lab"
    (home / "notebooks").mkdir(parents=True)
    shutil.copy(NOTEBOOK, home / "notebooks" / NOTEBOOK.name)
    port, token = free_port(), secrets.token_hex(16)
    lab = start_lab(home, port, token)
    save_to = home / "out" / "browser-save"
    choices: list[tuple[str, int, int, int, str]] = []  # (state, before, logged, after, how)
    try:
        wait_for_lab(lab, port, token, home)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                                 args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1500})
            page.set_default_timeout(120_000)
            page.goto(f"http://127.0.0.1:{port}/lab/tree/notebooks/{NOTEBOOK.name}"
                      f"?token={token}")
            page.wait_for_function("window.jupyterapp && "
                                   "document.querySelectorAll('.jp-Notebook .jp-Cell').length > 3")
            idle = ("() => { const k = document.querySelector('.jp-Notebook-ExecutionIndicator');"
                    " return k && k.getAttribute('data-status') === 'idle' && "
                    "!document.body.innerText.includes('No Kernel'); }")
            page.wait_for_function(idle)
            page.evaluate("window.jupyterapp.commands.execute('notebook:run-all-cells')")
            page.wait_for_function("document.querySelectorAll('.hitab-panel').length >= 3")
            page.wait_for_function(idle)
            errors = page.locator(".jp-OutputArea-output[data-mime-type*='error']")
            assert errors.count() == 0, errors.first.inner_text()

            panel = page.locator(".hitab-panel").first
            panel.scroll_into_view_if_needed()
            world = panel.locator("canvas").first
            panel.locator(".hitab-play").click()
            page.wait_for_function("() => +document.querySelector('.hitab-panel .hitab-tick')"
                                   ".textContent >= 5")

            def choose(state: str, how: str, kind: str = "switch") -> None:
                """Choose ``state`` while the world runs; wait for the log's last line to say
                on which tick it was recorded."""
                before = tick_of(panel)
                if how == "key":
                    world.hover()
                    page.keyboard.press(panel.locator(f".hitab-state-{state}").inner_text()[0])
                else:
                    panel.locator(f".hitab-state-{state}").click()
                page.wait_for_function(
                    "([text, before]) => { const lines = document.querySelector("
                    "'.hitab-panel .hitab-log').innerText.trim().split('\\n');"
                    " const last = lines[lines.length - 1];"
                    " const m = last.match(/^tick (\\d+): (\\w+) (\\w+) /);"
                    " return m && (m[2] + ' ' + m[3]) === text && +m[1] >= before; }",
                    arg=[f"{kind} {state}", before])
                after = tick_of(panel)
                line = panel.locator(".hitab-log").inner_text().strip().splitlines()[-1]
                found = LOG_LINE.search(line)
                assert found is not None, line
                assert found.group(4) == ("key" if how == "key" else "button"), line
                choices.append((state, before, int(found.group(1)), after, kind))
                page.wait_for_timeout(400)  # let the world run a few ticks

            for state, how in [("TurnLeft", "click"), ("Ahead", "key"), ("TurnRight", "click"),
                               ("Ahead", "click"), ("TurnLeft", "key"), ("Ahead", "key"),
                               ("TurnRight", "key"), ("Ahead", "click")]:
                choose(state, how)
            panel.locator(".hitab-mode button", has_text="testing").click()
            page.wait_for_function("document.querySelector('.hitab-panel').innerText"
                                   ".includes('testing mode')")
            page.wait_for_timeout(600)
            current = panel.locator(".hitab-current").inner_text()
            choose("TurnRight" if current != "TurnRight" else "TurnLeft", "click",
                   kind="correction")  # a state chosen in testing mode: back to training
            page.wait_for_function("document.querySelector('.hitab-panel').innerText"
                                   ".includes('training mode')")
            world.hover()
            page.keyboard.press("t")  # testing again, by key
            page.wait_for_function("document.querySelector('.hitab-panel').innerText"
                                   ".includes('testing mode')")
            page.wait_for_timeout(400)
            panel.locator(".hitab-correct").click()  # take over: back to training
            page.wait_for_function("document.querySelector('.hitab-panel').innerText"
                                   ".includes('training mode')")
            current = panel.locator(".hitab-current").inner_text()
            choose("Ahead" if current != "Ahead" else "TurnLeft", "key")
            panel.locator(".hitab-play").click()  # pause
            panel.locator(".hitab-folder input").fill(str(save_to))
            panel.locator(".hitab-save").click()
            page.wait_for_function("document.querySelector('.hitab-panel .hitab-status')"
                                   ".innerText.includes('saved')")
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            panel.screenshot(path=str(ARTIFACTS / "browser-panel.png"))
            browser.close()
    finally:
        stop_lab(lab)

    manifest = json.loads((save_to / "hitab-panel.json").read_text())
    library = load_library(save_to / manifest["library"])
    assert library.ok, library.errors
    trace = save_to / manifest["trace"]
    header, examples, problems = read_trace(trace, library)
    assert header is not None and not [d for d in problems if d.is_error], problems
    recorded = {(e.tick, e.target, e.kind.value) for e in examples if e.kind.value != "default"}
    for state, before, logged, after, kind in choices:
        assert before <= logged <= after, (state, before, logged, after)
        assert (logged, state, kind) in recorded, (state, logged, kind, sorted(recorded))
    assert {kind for *_, kind in choices} == {"switch", "correction"}
    trained = library.hfa(manifest["name"])
    assert trained.learned  # the HFA trained: learned trees in the saved file
    assert trace_hash(trace.read_bytes()) in (save_to / manifest["hfa_file"]).read_text()
    assert (ARTIFACTS / "browser-panel.png").stat().st_size > 10_000
