"""The ground station in a real browser: Debian's headless Chromium driven by Selenium, against
`fly --sim --clock real --live`. The screenshot and the measured step-to-point latency are
saved under the test's tmp_path (and copied to $NEUROBLIMP_ARTEFACTS when set); nothing here
asserts a wall-clock time (bench/live.py reports the latency)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from live_kit import (
    browser_missing,
    chromium,
    console_errors,
    median,
    save_artefact,
    spawn_flight,
    wait_for,
)

pytestmark = pytest.mark.skipif(browser_missing() is not None,
                                reason=browser_missing() or "")

STATS = "return window.liveStats && {steps: liveStats.steps, renders: liveStats.renders, " \
        "drawn: liveStats.drawn, authorized: liveStats.authorized, replies: liveStats.replies," \
        " h_ref: liveStats.last && liveStats.last.h_ref, t: liveStats.last && liveStats.last.t," \
        " ended: liveStats.ended, n_lat: liveStats.latencies.length}"


@pytest.fixture(scope="module")
def browser():
    d = chromium()
    try:
        yield d
    finally:
        d.quit()


@pytest.fixture
def flight(tmp_path):
    log = tmp_path / "flight.csv"
    p, url, port, token = spawn_flight(log, 90.0)
    try:
        yield p, url, token, log
    finally:
        if p.poll() is None:
            p.kill()
        p.wait()


def stats(d) -> dict:
    return d.execute_script(STATS) or {}


def post_without_token(d) -> int:
    return d.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "fetch('/command', {method: 'POST', body: 'stop'}).then(r => done(r.status))"
        ".catch(() => done(-1));")


def test_page_without_the_token_is_read_only(browser, flight):
    p, url, token, _ = flight
    d = browser
    d.get("about:blank")
    d.get_log("browser")                                  # what earlier pages left
    d.get(url)
    assert wait_for(lambda: stats(d).get("steps", 0) >= 3)
    assert console_errors(d) == []
    for b in ("btn-setpoint", "btn-schedule", "btn-land", "btn-stop"):
        assert not d.find_element("id", b).is_enabled()
    assert d.find_element("id", "access").text.startswith("read-only")
    assert post_without_token(d) == 401                   # the server refuses it too
    n = stats(d)["steps"]
    assert wait_for(lambda: stats(d)["steps"] > n + 2)   # and the flight goes on
    assert p.poll() is None
    d.get("about:blank")                                  # (a new hash alone does not reload)
    d.get(url + "#token=not-" + token)
    assert wait_for(lambda: "refused" in d.find_element("id", "access").text)
    assert not d.find_element("id", "btn-stop").is_enabled()
    assert console_errors(d, allow=("/command", "/auth")) == []     # only the refusals


def test_page_plots_live_steers_and_stops_the_flight(browser, flight, tmp_path):
    p, url, token, log = flight
    d = browser
    d.get("about:blank")
    d.get_log("browser")
    d.get(url + "#token=" + token)
    assert wait_for(lambda: stats(d).get("authorized"))
    assert wait_for(lambda: stats(d).get("renders", 0) >= 5 and stats(d)["drawn"] >= 10)
    # the plots update while it flies: more points drawn, the canvas repainted
    canvas = "return document.querySelector('#plot-alt canvas').toDataURL()"
    s0, img0 = stats(d), d.execute_script(canvas)
    assert wait_for(lambda: stats(d)["t"] >= s0["t"] + 1.0)
    s1 = stats(d)
    assert s1["renders"] > s0["renders"] and s1["drawn"] > s0["drawn"]
    assert d.execute_script(canvas) != img0
    assert d.execute_script("return document.querySelector('#plot-radar canvas') !== null")
    # a set-point from the page, through the command port's code path
    sp = d.find_element("id", "sp")
    sp.clear()
    sp.send_keys("1.7")
    d.find_element("id", "btn-setpoint").click()
    assert wait_for(lambda: "ok setpoint 1.7" in stats(d)["replies"])
    assert wait_for(lambda: stats(d)["h_ref"] == 1.7)
    assert "ok setpoint 1.7" in d.find_element("id", "reply").text
    assert wait_for(lambda: "command: setpoint 1.7 m" in d.find_element("id", "events").text)
    # nothing from another host, no console error
    origins = d.execute_script(
        "return performance.getEntriesByType('resource').map(e => new URL(e.name).origin)"
        ".concat([location.origin])")
    assert set(origins) == {url.rstrip("/")}
    assert console_errors(d) == []
    # the artefacts: a screenshot, and the step-to-point latency (measured, not asserted)
    shot = tmp_path / "ground-station.png"
    assert d.save_screenshot(str(shot)) and shot.read_bytes()[:4] == b"\x89PNG"
    save_artefact(shot)
    lat = d.execute_script("return liveStats.latencies")
    assert len(lat) >= 10
    rec = tmp_path / "ground-station-latency.json"
    rec.write_text(json.dumps({"median_s": median(lat), "max_s": max(lat), "n": len(lat)}))
    save_artefact(rec)
    print(f"step-to-point latency: median {1e3 * median(lat):.0f} ms over {len(lat)} points")
    # stop from the page ends the flight with the stop exit code
    d.find_element("id", "btn-stop").click()
    assert p.wait(20) == 4
    assert wait_for(lambda: stats(d).get("ended"))
    banner = d.find_element("id", "banner")
    assert banner.is_displayed() and "exit 4" in banner.text
    assert not d.find_element("id", "btn-setpoint").is_enabled()
    assert console_errors(d) == []
    from hardware.flightlog import read_flight_log

    data = read_flight_log(log)
    t_cmd = next(t for t, text in data["events"] if text == "command: setpoint 1.7 m")
    after = data["t"] > t_cmd + 1e-6
    assert after.sum() >= 1 and np.all(data["h_ref"][after] == 1.7)
    # the tick that logged the command may already fly it: only earlier ticks must be 1.2
    before = data["t"] < t_cmd - 1e-6
    assert np.all(data["h_ref"][before] == 1.2)
    assert data["summary"]["exit_code"] == 4
