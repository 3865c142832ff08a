"""The SITL's live view (`sim-bridge sitl --web ADDR:PORT`, sim-bridge/src/web/) in a real
browser: Debian's Chromium, headless, driven by Playwright for Python pointed at it (its own
browser download cannot work here).

- the page loads with no console error, and its live values (the `data-field` elements) are the
  vehicle's MAVLink telemetry of the same moment: LOCAL_POSITION_NED within 0.1 m, the mode and
  armed state exact, SMH_ACTUATORS.l_x / l_y within 1 mm (read on the API link by pymavlink);
- the estimator's health is ESTIMATOR_STATUS's flags, by name, and each UDP link shows whether
  it is live and which systems talked on it (the page's own ground station, 250, on the GCS
  link; the test's pymavlink, live, on the API link);
- its Arm and Take off buttons arm the vehicle and take it to 2.5 m, through the node's MAVLink
  path (COMMAND_ACK ACCEPTED shown on the page);
- after the SITL restarts on the same port the page reconnects by itself;
- screenshots are saved in the test's folder (and in $SMH_WEB_SCREENSHOTS when set).
"""

import os
import shutil
import socket
import time

import pytest

from pymavlink import mavutil

from conftest import recv_until, wait_heartbeat

playwright_sync = pytest.importorskip("playwright.sync_api")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium (apt-get install chromium)")


def free_tcp_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dom(page, name):
    return page.locator(f'[data-field="{name}"]').first.inner_text()


def wait_dom(page, name, cond, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = dom(page, name)
        if cond(v):
            return v
        time.sleep(0.1)
    raise AssertionError(f"{name} = {dom(page, name)!r} after {timeout} s")


def latest(conn, kind, timeout=2.0):
    """The newest `kind` message: what the socket has buffered is drained first (pymavlink
    hands out the oldest), then the next one that arrives."""
    newest = None
    while (m := conn.recv_match(type=kind, blocking=False)) is not None:
        newest = m
    return recv_until(conn, kind, timeout) or newest


def save(page, tmp_path, name):
    path = tmp_path / name
    page.screenshot(path=str(path), full_page=True)
    out = os.environ.get("SMH_WEB_SCREENSHOTS")
    if out:
        os.makedirs(out, exist_ok=True)
        shutil.copy(path, os.path.join(out, name))


def test_the_live_page_shows_the_telemetry_and_flies(sitl_factory, tmp_path):
    port = free_tcp_port()
    sitl = sitl_factory(speed=1, extra=["--no-data-dir", "--web", f"127.0.0.1:{port}"])
    conn = sitl.connect(link="api")
    assert wait_heartbeat(conn, 10.0) is not None
    url = f"http://127.0.0.1:{port}/"
    errors = []
    with playwright_sync.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url)
        wait_dom(page, "link", lambda v: v == "live")
        wait_dom(page, "mode", lambda v: v == "HOLD")
        assert dom(page, "armed") == "disarmed"

        page.click('button[data-cmd="arm"]')
        wait_dom(page, "command", lambda v: v == "arm: MAV_RESULT_ACCEPTED")
        wait_dom(page, "armed", lambda v: v == "armed")
        page.click('button[data-cmd="takeoff"]')
        wait_dom(page, "command", lambda v: v == "takeoff: MAV_RESULT_ACCEPTED")
        wait_dom(page, "LOCAL_POSITION_NED.z", lambda v: v != "-" and float(v) < -2.4, 30.0)
        wait_dom(page, "mode", lambda v: v == "HOLD", 15.0)
        time.sleep(2.0)  # settled in the hover

        # The page against the wire, a few times at the same moment.
        for _ in range(3):
            lp = latest(conn, "LOCAL_POSITION_NED")
            act = latest(conn, "SMH_ACTUATORS")
            assert lp is not None and act is not None
            for k in ("x", "y", "z"):
                shown = float(dom(page, f"LOCAL_POSITION_NED.{k}"))
                assert abs(shown - getattr(lp, k)) < 0.1, (k, shown, getattr(lp, k))
            for k in ("l_x", "l_y"):
                shown = float(dom(page, f"SMH_ACTUATORS.{k}"))
                assert abs(shown - getattr(act, k)) < 1e-3, (k, shown, getattr(act, k))
            hb = latest(conn, "HEARTBEAT")
            assert (dom(page, "armed") == "armed") == bool(hb.base_mode & 128)
            assert dom(page, "mode") == "HOLD"
        est = latest(conn, "ESTIMATOR_STATUS", 3.0)
        assert est is not None, "no ESTIMATOR_STATUS on the estimator"
        names = mavutil.mavlink.enums["ESTIMATOR_STATUS_FLAGS"]
        want = {names[b].name.removeprefix("ESTIMATOR_").lower()
                for b in names if b & est.flags and b & (b - 1) == 0}  # not ..._ENUM_END
        shown = set(dom(page, "ESTIMATOR_STATUS.flags").split(", "))
        assert shown == want and "attitude" in want, (shown, want)
        float(dom(page, "ESTIMATOR_STATUS.vel_ratio"))
        # pymavlink only listened so far: a HEARTBEAT of its own makes the API link live.
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
        api = wait_dom(page, "link.api", lambda v: v.startswith("live"), 5.0)
        gcs = dom(page, "link.gcs")
        # The page's own commands came on the GCS link seconds ago.
        assert "from system 250" in gcs, gcs
        assert f"from system {conn.mav.srcSystem}" in api, api
        assert errors == [], errors
        save(page, tmp_path, "web-live.png")

        # The SITL restarts on the same port: the page comes back by itself.
        assert sitl.stop() == 0
        wait_dom(page, "link", lambda v: v == "reconnecting", 10.0)
        again = sitl_factory(speed=1, extra=["--no-data-dir", "--web", f"127.0.0.1:{port}"])
        wait_heartbeat(again.connect(link="api"), 10.0)
        wait_dom(page, "link", lambda v: v == "live", 20.0)
        wait_dom(page, "armed", lambda v: v == "disarmed", 10.0)
        save(page, tmp_path, "web-reconnected.png")
        browser.close()


def test_the_page_draws_the_plans_a_ground_station_uploads(sitl_factory, tmp_path):
    """Mission, fence and rally points uploaded by pymavlink appear on the page (downloaded by
    its own ground station when MISSION_CURRENT's plan ids change), at their local offsets."""
    from test_mission_pymavlink import (FENCE, FENCE_T, RALLY, RALLY_T, upload_ok, wp)
    port = free_tcp_port()
    sitl = sitl_factory(speed=1, extra=["--no-data-dir", "--web", f"127.0.0.1:{port}"])
    conn = sitl.connect(link="gcs")
    assert wait_heartbeat(conn, 10.0) is not None
    errors = []
    with playwright_sync.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"http://127.0.0.1:{port}/")
        wait_dom(page, "plan.mission", lambda v: v == "0 positions")
        assert dom(page, "plan.fence") == "none" and dom(page, "plan.rally") == "0 points"

        mission = [wp(5, 0, 3.0), wp(5, 5, 3.0), wp(-4, 6, 4.0)]
        upload_ok(conn, mission)
        upload_ok(conn, FENCE, FENCE_T)
        upload_ok(conn, RALLY, RALLY_T)
        wait_dom(page, "plan.rally", lambda v: v == "2 points")
        wait_dom(page, "plan.mission", lambda v: v == "3 positions")
        assert dom(page, "plan.fence") == ("inclusion polygon, exclusion circle, "
                                           "exclusion polygon, inclusion circle")
        for k, (n, e) in enumerate([(5, 0), (5, 5), (-4, 6)]):
            shown = dom(page, f"plan.mission.{k}").split()
            assert abs(float(shown[1]) - n) < 0.05 and abs(float(shown[3]) - e) < 0.05, shown
        save(page, tmp_path, "web-plan.png")

        # A new mission replaces the old one on the page.
        upload_ok(conn, [wp(2, 2, 3.0), wp(2, -2, 3.0)])
        wait_dom(page, "plan.mission", lambda v: v == "2 positions")
        assert errors == [], errors
        browser.close()


def test_log_report_of_a_flight_opens_with_every_panel_drawn(sitl_factory, tmp_path):
    """`sim-bridge log report` of a real flight, from its tlog and from the vehicle's ULog:
    one HTML file that Chromium opens from disk with no console error, the summary and the
    11 paper-style panels, each an SVG with its lines drawn."""
    import subprocess
    from conftest import arm, sim_bridge_binary, takeoff
    from test_flight_log import land_and_stop
    data = tmp_path / "data"
    sitl = sitl_factory(speed=5, extra=["--data-dir", str(data)])
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None
    arm(conn)
    takeoff(conn)
    land_and_stop(conn, sitl)
    (ulog,) = sorted(data.glob("log/*/*.ulg"))
    with playwright_sync.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        for src in (sitl.log_dir / "sitl.tlog", ulog):
            out = tmp_path / f"report-{src.suffix[1:]}.html"
            subprocess.run([sim_bridge_binary(), "log", "report", str(src), "-o", str(out)],
                           check=True, capture_output=True, timeout=60)
            errors = []
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(out.as_uri())
            figures = page.locator("figure[data-panel]")
            assert figures.count() == 11, src
            for k in range(11):
                fig = figures.nth(k)
                name = fig.get_attribute("data-panel")
                assert fig.get_attribute("data-drawn") == "true", f"{src.name}: {name} empty"
                box = fig.locator("svg").bounding_box()
                assert box is not None and box["width"] > 300, (name, box)
                assert fig.locator("svg polyline, svg path").count() > 0, name
            assert str(src) in dom(page, "summary").splitlines()[0], dom(page, "summary")[:200]
            assert errors == [], errors
            save(page, tmp_path, f"log-report-{src.suffix[1:]}.png")
            page.close()
        browser.close()
