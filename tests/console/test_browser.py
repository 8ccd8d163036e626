"""The console in a real browser (Debian's headless chromium through chromium-driver), against
the whole simulated set: the traces advance, the permit shows, set-point +2 mm with the token
moves the reference and then the fused depth, the e-stop (where ``fusion-svc estop`` exists)
closes the valves and drops the permit and is cleared, and an action without the token is
refused. Screenshots go to the test's tmp dir (one is committed as docs/console.png).

Real processes and pipes in a temp directory, ~60-90 s on a busy 2-core box.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from tests.console.conftest import wait_console

pytestmark = pytest.mark.slow

CHROMIUM = Path("/usr/bin/chromium")
DRIVER = Path("/usr/bin/chromedriver")


def _browser():
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
    for p, pkg in ((CHROMIUM, "chromium"), (DRIVER, "chromium-driver")):
        if not p.exists():
            pytest.skip(f"{p} is missing: apt-get install {pkg}")
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(a)
    opts.add_argument("--window-size=1400,1250")
    return webdriver.Chrome(options=opts, service=webdriver.ChromeService(str(DRIVER)))


def _until(fn, timeout: float, what: str, step: float = 0.2):
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = fn()
        if last:
            return last
        time.sleep(step)
    raise AssertionError(f"{what}: not within {timeout} s (last: {last!r})")


def _estop_exists() -> bool:
    return "estop" in importlib.import_module("fusion_svc.cli").COMMANDS


def _post(url: str, token: str | None) -> int:
    req = urllib.request.Request(url, data=b'{"by": 2}', method="POST")
    req.add_header("Content-Type", "application/json")
    if token is not None:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


def test_console_in_a_browser(spawn, fifo_dir, tmp_path):
    driver = _browser()
    logs = tmp_path / "logs"
    up = spawn(
        *("up", "--sim", "--quiet", "--duration", "150"),
        *("--fifo-dir", str(fifo_dir), "--log-dir", str(logs)),
    )
    console = spawn("console", "--fifo-dir", str(fifo_dir), "--listen", "127.0.0.1:0")
    try:
        url, token = wait_console(fifo_dir, console)
        driver.get(url)
        js = driver.execute_script
        state = lambda: js("return window.fsvc")  # noqa: E731
        # live: every trace present and advancing; the permit shown
        try:
            _until(
                lambda: all(
                    (state()["samples"].get(k) or 0) > 20
                    for k in ("xbox360", "kinect_v2", "cmd", "world")
                ),
                60,
                "the depth traces filling",
            )
        except AssertionError as exc:  # say whether the set itself never got going
            sup = json.loads((fifo_dir / "status" / "supervisor.json").read_text())
            raise AssertionError(
                f"{exc}; the set's restarts: {sup.get('restarts')} (a crash loop of children "
                "killed for no status file within 10 s means a machine too loaded to start "
                "the set; see logs in the test's tmp dir)"
            ) from None
        t0 = state()["tmax"]
        time.sleep(2.0)
        t1 = state()["tmax"]
        for k in ("xbox360", "kinect_v2", "cmd", "world"):
            assert t1[k] > t0[k] + 1.0, f"trace {k} did not advance: {t0[k]} → {t1[k]}"
        assert state()["rateHz"] >= 10, f"page updates at {state()['rateHz']:.1f}/s"
        word = _until(
            lambda: (
                driver.find_element("id", "permit-word").text == "BEAM PERMIT"
                and driver.find_element("id", "permit-word").text
            ),
            45,
            "the beam permit (the loop settled)",
        )
        assert word == "BEAM PERMIT"
        rows = driver.find_elements("css selector", "#procs tbody tr")
        assert len(rows) >= 4 and "central" in driver.find_element("id", "procs").text
        driver.save_screenshot(str(tmp_path / "console-live.png"))

        # set-point +2 mm with the token: the reference moves, then the fused depth follows
        box = driver.find_element("id", "token")
        box.send_keys(token)
        js("document.getElementById('token').dispatchEvent(new Event('change'))")
        before = state()["last"]
        driver.find_element("id", "sp-plus2").click()
        _until(lambda: driver.find_element("id", "confirm").is_displayed(), 5, "the confirmation")
        driver.find_element("id", "confirm-ok").click()
        act = _until(lambda: state()["actions"], 15, "the set-point action's result")[-1]
        assert act["http"] == 200 and act["ok"], act
        _until(
            lambda: state()["last"]["ref"] >= before["ref"] + 1.9,
            15,
            f"the reference moving +2 mm from {before['ref']}",
        )
        _until(
            lambda: state()["last"]["est"] >= before["est"] + 1.5,
            40,
            f"the fused depth following from {before['est']}",
        )
        driver.save_screenshot(str(tmp_path / "console-setpoint.png"))

        # e-stop: valves closed, permit dropped; then cleared
        n = len(state()["actions"])
        driver.find_element("id", "estop").click()
        act = _until(lambda: state()["actions"][n:], 15, "the e-stop action's result")[-1]
        if _estop_exists():
            assert act["ok"], act
            _until(
                lambda: (
                    abs(state()["last"]["inlet"] or 0) < 1e-6
                    and abs(state()["last"]["outlet"] or 0) < 1e-6
                ),
                5,
                "the valves closing",
            )
            _until(lambda: state()["permit"]["permit"] is False, 5, "the permit dropping")
            _until(lambda: state().get("estop") is True, 5, "the e-stop flag shown")
            driver.save_screenshot(str(tmp_path / "console-estop.png"))
            n = len(state()["actions"])
            driver.find_element("id", "clear").click()
            _until(lambda: driver.find_element("id", "confirm").is_displayed(), 5, "confirm")
            driver.find_element("id", "confirm-ok").click()
            act = _until(lambda: state()["actions"][n:], 15, "the clear's result")[-1]
            assert act["ok"], act
            _until(lambda: state().get("estop") is False, 5, "the e-stop flag cleared")
        else:
            # issue 8's `fusion-svc estop` is not in this tree: the button must report the
            # command's error cleanly (not break the page)
            print("\nSKIPPED sub-step: e-stop/clear: `fusion-svc estop` is not in this tree")
            assert act["http"] == 200 and not act["ok"] and act["rc"] == 2, act
            assert "estop" in act["stderr"]
            assert "exit 2" in driver.find_element("id", "action-log").text

        # without the token: refused (401), the reference does not move; a wrong one: 403
        js("document.getElementById('token').value = ''")
        ref = state()["last"]["ref"]
        n = len(state()["actions"])
        driver.find_element("id", "sp-plus2").click()
        driver.find_element("id", "confirm-ok").click()
        act = _until(lambda: state()["actions"][n:], 10, "the refused action's result")[-1]
        assert act["http"] == 401 and not act["ok"], act
        assert "refused (401)" in driver.find_element("id", "action-log").text
        api = url + "api/action/setpoint"
        assert _post(api, None) == 401
        assert _post(api, "not-the-token-" + "x" * 20) == 403
        time.sleep(1.5)
        assert abs(state()["last"]["ref"] - ref) < 0.05, "a refused set-point moved the reference"
        driver.save_screenshot(str(tmp_path / "console-refused.png"))
        assert up.poll() is None, "the set stopped during the test"
        st = json.loads((fifo_dir / "status" / "central.json").read_text())
        assert st["seq_gaps"]["track.kinect_v2"] == 0  # the console's taps took no frame
        assert st["seq_gaps"]["track.xbox360"] == 0
        out = Path(os.environ.get("FSVC_CONSOLE_SHOTS", "")).expanduser()
        if str(out) not in ("", "."):
            out.mkdir(parents=True, exist_ok=True)
            for f in tmp_path.glob("console-*.png"):
                shutil.copy(f, out / f.name)
    finally:
        driver.quit()
