"""A person at the live page: headless Chromium opens ``hapticnav teleop``'s Meshcat URL and
presses the keys; the sliders move, the vehicle follows, the dead-man is pressed and released.

Chromium is driven through its DevTools protocol (real key events, as a keyboard gives them).
Skipped with the reason when no Chromium is installed (Debian: ``apt-get install chromium``).
"""

import base64
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request

import numpy as np
import pytest
from meshcat_client import DevTools

from hapticnav.analysis.logs import LabelledLogs, columns
from hapticnav.diagram.signals import STATE_LABELS, XYZ
from hapticnav.live.meshcat_operator import SLIDER_NAMES
from hapticnav.viz.browser import find_chromium

CHROMIUM = find_chromium()
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium (apt-get install chromium)")

KEYS = {"Space": (" ", 32), "KeyW": ("w", 87), "KeyR": ("r", 82)}


class Session:
    """``hapticnav teleop --input keyboard`` in a subprocess; its output read on a thread."""

    def __init__(self, out_dir):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hapticnav.cli", "teleop", "--input", "keyboard"]
            + ["--set", "map_source=ground_truth", "--set", "viewer.record=false"]
            + ["--out", str(out_dir)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        self.lines: list[str] = []
        self.sim_time = 0.0
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            match = re.match(r"t\s+([\d.]+) s", line)
            if match:
                self.sim_time = float(match.group(1))

    def wait_line(self, pattern: str, timeout_s: float) -> re.Match:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                match = re.search(pattern, line)
                if match:
                    return match
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no line {pattern!r}:\n{''.join(self.lines)}")

    def wait_sim(self, t: float, timeout_s: float) -> None:
        """Until the simulation's status line reports time ``t`` (it is printed every 2 s)."""
        deadline = time.monotonic() + timeout_s
        while self.sim_time < t:
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise AssertionError(
                    f"simulation stuck at {self.sim_time} s:\n{''.join(self.lines)}"
                )
            time.sleep(0.1)

    def stop(self) -> str:
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=180)
        self._reader.join(timeout=10)
        return "".join(self.lines)


def open_page(url: str, profile: str):
    chromium = subprocess.Popen(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--use-gl=swiftshader",
            "--enable-unsafe-swiftshader",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
            "--remote-debugging-port=0",
            f"--user-data-dir={profile}",
            "--window-size=1100,700",
            url,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: killed with its helpers
    )
    try:
        deadline = time.monotonic() + 60.0
        port = None
        while time.monotonic() < deadline and port is None:
            line = chromium.stderr.readline()
            match = re.search(r"DevTools listening on ws://127\.0\.0\.1:(\d+)/", line)
            if match:
                port = int(match.group(1))
        assert port is not None, "chromium did not open its DevTools port"
        threading.Thread(target=chromium.stderr.read, daemon=True).start()  # keep it empty
        pages = []
        while time.monotonic() < deadline and not pages:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                pages = [p for p in json.load(r) if p["type"] == "page"]
            time.sleep(0.2)
        assert pages, "chromium opened no page"
        return chromium, DevTools(pages[0]["webSocketDebuggerUrl"])
    except BaseException:
        close_browser(chromium)
        raise


def close_browser(chromium) -> None:
    """Kills Chromium with its helper processes (its own process group) and reaps it."""
    os.killpg(chromium.pid, signal.SIGKILL)
    chromium.wait(timeout=30)


def page_has_controls(devtools: DevTools) -> bool:
    result = devtools.call(
        "Runtime.evaluate",
        expression="Array.from(document.querySelectorAll('.property-name'))"
        ".map(e => e.textContent).join('|')",
        returnByValue=True,
    )
    return SLIDER_NAMES["x"] in result["result"].get("value", "")


def slider_text(devtools: DevTools, label: str) -> float:
    """The number the page shows in the slider whose label starts with ``label``."""
    expression = (
        "(() => { for (const li of document.querySelectorAll('li.cr.number')) {"
        f"  const name = li.querySelector('.property-name');"
        f"  if (name && name.textContent.startsWith({json.dumps(label)}))"
        "    return li.querySelector('input').value; } return null; })()"
    )
    value = devtools.call("Runtime.evaluate", expression=expression, returnByValue=True)
    return float(value["result"]["value"])


@pytest.mark.slow
def test_keys_in_the_page_move_the_sliders_and_the_vehicle_follows(tmp_path):
    out = tmp_path / "run"
    session = Session(out)
    chromium = None
    # Chromium's profile lives under pytest's tmp_path, and the browser is killed and reaped
    # before anything is removed: a profile deleted under a running browser races its writes.
    profile = tmp_path / "chromium-profile"
    profile.mkdir()
    try:
        url = session.wait_line(r"meshcat: (http://\S+)", 120.0).group(1)
        session.wait_line(r"running in real time", 120.0)
        chromium, devtools = open_page(url, str(profile))
        deadline = time.monotonic() + 60.0
        while not page_has_controls(devtools):
            assert time.monotonic() < deadline, "the page never showed the controls"
            time.sleep(0.25)

        def press(code: str, times: int = 1) -> None:
            for _ in range(times):
                devtools.press(code, *KEYS[code])

        t0 = session.sim_time
        press("Space")  # the dead-man: hand on
        press("KeyR", 5)  # handle 5 steps (2 cm) up: take off at 0.25 m/s
        session.wait_sim(t0 + 4.0, 300.0)
        press("KeyR", 5)
        press("KeyW", 5)  # 2 cm forward
        session.wait_sim(t0 + 8.0, 300.0)
        # The page's own sliders show the keys' steps.
        assert slider_text(devtools, SLIDER_NAMES["z"]) == pytest.approx(0.04)
        assert slider_text(devtools, SLIDER_NAMES["x"]) == pytest.approx(0.02)
        devtools.call(
            "Runtime.evaluate", expression="document.querySelector('.close-button').click()"
        )
        time.sleep(1.0)
        shot = devtools.call("Page.captureScreenshot", format="png")
        (tmp_path / "live-page.png").write_bytes(base64.b64decode(shot["data"]))
        press("Space")  # released: hands off
        session.wait_sim(t0 + 11.0, 300.0)
        devtools.close()
    finally:
        if chromium is not None:
            close_browser(chromium)
        output = session.stop() if session.proc.poll() is None else "".join(session.lines)
    assert session.proc.returncode == 130, output  # ended by Ctrl-C
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and metrics["input"] == "keyboard"
    with np.load(out / "logs.npz") as logs:
        p_des, t_des = logs["browser_master.p_des"], logs["browser_master.p_des.time"]
        period = LabelledLogs.of(logs, out).columns("browser_master.period", "period")
        state, t = logs["plant.vehicle_state"], logs["plant.vehicle_state.time"]
    # The sliders moved with the keys: 4 mm a press (R x5 then x5 more = 4 cm, W x5 = 2 cm).
    p_forward, p_up = columns(p_des, XYZ, "x"), columns(p_des, XYZ, "z")
    assert p_up.max() == pytest.approx(0.04, abs=1e-9)
    assert p_forward.max() == pytest.approx(0.02, abs=1e-9)
    # The dead-man went on (period 1) and off again (period 2).
    assert period.max() == 2.0
    # The vehicle followed: it rose, then moved forward while the hand was on.
    held = t_des[period == 1.0]
    during = (t >= held[0]) & (t <= held[-1])
    x, z = columns(state, STATE_LABELS, "x", "z").T
    assert z[during].max() > z[0] + 0.5
    forward_from = t_des[np.argmax(p_forward > 0.0)]
    i0, i1 = np.searchsorted(t, [forward_from, held[-1]])
    assert x[i1] - x[i0] > 0.3
