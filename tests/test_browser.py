"""Real-browser test of the dashboard: Voila serves ``notebooks/00_dashboard.ipynb`` on localhost, headless Debian
Chromium (driven by Playwright's Python API, ``executable_path=/usr/bin/chromium``) drags the epsilon slider, and the
displayed state count, largest admissible eta and guarantee bound must equal what the Python API computes for the
new epsilon; then it clicks "Build and synthesise" and the displayed winning-region size must equal the API's.
Screenshots are kept (``$STOCHABS_ARTIFACTS`` or ``out/browser/``).

Skips, saying why, when chromium, Playwright or Voila is missing.  Install for CI::

    apt-get update && apt-get install -y chromium
    pip install playwright voila
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "00_dashboard.ipynb"
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
INFLATION = 3.0  # as in notebooks/00_dashboard.ipynb
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _requirements():
    if not (Path(CHROMIUM).exists() or shutil.which("chromium")):
        pytest.skip(f"Debian chromium not found at {CHROMIUM} (apt-get install -y chromium)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("Playwright's Python API is not installed (pip install playwright; never 'playwright install')")
    try:
        import voila  # noqa: F401
    except ImportError:
        pytest.skip("Voila is not installed (pip install voila)")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def voila_url(tmp_path):
    _requirements()
    port = _free_port()
    env = dict(os.environ, NUMBA_NUM_THREADS="2", OMP_NUM_THREADS="2", JUPYTER_PLATFORM_DIRS="1")
    # the Voila kernel (cwd notebooks/) must import this checkout, as the test process does
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    log = open(tmp_path / "voila.log", "w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "voila",
            "--no-browser",
            f"--port={port}",
            "--Voila.ip=127.0.0.1",
            "--ServerApp.ip=127.0.0.1",
            str(NOTEBOOK),
        ],
        cwd=ROOT / "notebooks",
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}/"
    try:
        deadline = time.time() + 90
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"voila exited ({proc.returncode}): {(tmp_path / 'voila.log').read_text()[-3000:]}")
            try:  # a TCP connect only: a GET of the page would start (and execute) a kernel
                with socket.create_connection(("127.0.0.1", port), timeout=2):
                    break
            except OSError:
                pass
            if time.time() > deadline:
                raise RuntimeError("voila did not start within 90 s")
            time.sleep(0.5)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def _artifacts() -> Path:
    d = Path(os.environ.get("STOCHABS_ARTIFACTS", ROOT / "out" / "browser"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def _read(page, name):
    """(data-value, text) of the read-out span ``.sab-<name>``."""
    el = page.locator(f".sab-{name}").first
    return el.get_attribute("data-value"), el.inner_text()


def _settled(page, names, quiet=2.0, timeout=90.0):
    """Wait until the read-outs ``names`` have not changed for ``quiet`` seconds; return their data-values."""
    last, since, t0 = None, time.time(), time.time()
    while True:
        cur = tuple(_read(page, n)[0] for n in names)
        if cur != last:
            last, since = cur, time.time()
        elif time.time() - since >= quiet:
            return dict(zip(names, cur))
        if time.time() - t0 > timeout:
            raise AssertionError(f"read-outs kept changing: {cur}")
        time.sleep(0.25)


def test_dashboard_in_browser_follows_epsilon(voila_url):
    from playwright.sync_api import sync_playwright

    from stochabs_nb import cases, widgets
    from stochabs_nb.bisimulation import design

    names = ("epsilon", "n-states", "eta-max", "prob-lemma2")
    shots = _artifacts()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 2300})
            page.goto(voila_url, timeout=120_000)
            page.wait_for_selector(".sab-n-states[data-value]", timeout=180_000)
            before = _settled(page, names)
            handle = page.locator(".sab-ctl-epsilon .noUi-handle").first
            box = handle.bounding_box()
            assert box, "epsilon slider handle not visible"
            x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            page.mouse.move(x, y)
            page.mouse.down()
            for k in range(1, 7):  # drag 12 px to the right, as a person would
                page.mouse.move(x + 2 * k, y)
                time.sleep(0.05)
            page.mouse.up()
            page.wait_for_function(
                "v => document.querySelector('.sab-epsilon') && "
                "document.querySelector('.sab-epsilon').getAttribute('data-value') !== v",
                arg=before["epsilon"],
                timeout=60_000,
            )
            after = _settled(page, names)
            page.screenshot(path=str(shots / "dashboard_after_epsilon.png"), full_page=True)
            slider_text = page.locator(".sab-ctl-epsilon .widget-readout").first.inner_text()
            n_text = _read(page, "n-states")[1]
            # the button: build the abstraction of the new setting, synthesise, plot
            page.locator("button.sab-build").first.click()
            page.wait_for_selector(".sab-n-winning[data-value]", timeout=300_000)
            n_winning = int(_read(page, "n-winning")[0])
            page.wait_for_function(
                "() => { const i = document.querySelectorAll('.sab-dashboard img'); "
                "return i.length >= 3 && i[i.length - 1].naturalWidth > 0; }",
                timeout=60_000,
            )
            page.screenshot(path=str(shots / "dashboard_after_build.png"), full_page=True)
        finally:
            browser.close()

    eps_new = float(after["epsilon"])
    assert eps_new > float(before["epsilon"]), (before, after)
    assert abs(float(slider_text) - eps_new) <= 1e-3 * eps_new, (slider_text, eps_new)
    # what the Python API says for the new setting (same defaults as the notebook's dashboard)
    dash = widgets.dashboard(case=cases.dc_motor(), inflation=INFLATION, debounce_s=0, curve_points=4)
    p = dash.params().with_(epsilon=eps_new)
    d = design(
        dash.system,
        dash.cert,
        p.tau,
        p.epsilon,
        mu=p.mu,
        theorem=p.theorem,
        h_method=p.h_method,
        convention=p.convention,
        finite_inputs=p.finite_inputs,
        eta=p.eta,
    )
    assert d.feasible
    assert int(after["n-states"]) == d.n_states
    assert n_text == f"{d.n_states:,}"
    assert int(after["n-states"]) < int(before["n-states"]), "a larger epsilon must admit a coarser grid"
    assert float(after["eta-max"]) == pytest.approx(d.eta_max, rel=1e-9)
    expected = widgets.compute_readouts(dash.system, dash.cert, p)
    rows = {g["theorem"]: g["probability"] for g in expected["guarantees"]}
    assert float(after["prob-lemma2"]) == pytest.approx(rows["lemma2"], rel=1e-9)
    assert (shots / "dashboard_after_epsilon.png").stat().st_size > 10_000
    built = widgets.build_and_synthesize(dash.system, d, dash.spec, dash.labels, dash.x0, mu=p.mu, n_paths=0)
    assert n_winning == built.n_winning
