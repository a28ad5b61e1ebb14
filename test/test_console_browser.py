"""The console page in a real headless Chromium against the real node over DDS.

The test publishes frames, watches the page show them, drags a box on the scaled image with real
mouse events, and checks what the node does with it: the track starts on the frame that was shown,
from the dragged box in image pixels; the overlay and state follow the node's Tracks; Stop and Esc
end the track; bad commands are refused on the page and change nothing on the node. The page does
all of it under the console's Content-Security-Policy.
"""
import json

import numpy as np
import pytest
from console_helpers import ConsoleProcess, chromium, policy_violations  # noqa: F401  (fixture)

from node_harness import NodeProcess, RosPeer, moving_block_frame

# slow: a real Chromium against a real node (about 12 s); make test runs it, the fast loop does not
pytestmark = [pytest.mark.ros, pytest.mark.slow]

IMAGE_SIZE = (640, 480)


@pytest.fixture(scope="module")
def running(tiny_checkpoint, tmp_path_factory):
    logs = tmp_path_factory.mktemp("console")
    with NodeProcess(logs / "node.log", checkpoint=tiny_checkpoint, image_qos="reliable") as node, \
            ConsoleProcess(logs / "console.log", "--port", "0") as console:
        peer = RosPeer("dptracker_console_browser_peer")
        try:
            peer.wait_ready(node)
            url = console.wait_url()
            # The console subscribes once it has found the node's image topic in the graph.
            peer.spin_until(lambda: peer.image_publisher.get_subscription_count() >= 2, 30,
                            "the console's image subscription", node)
            yield node, peer, url
        finally:
            peer.close()


def stamp_key(stamp) -> str:
    return f"{stamp.sec}.{stamp.nanosec:09d}"


def page_value(driver, expression: str):
    return driver.execute_script(f"const page = window.dptrackerConsole; return page ? ({expression}) : null;")


def open_page(driver, url, peer, node):
    driver.get(url)
    peer.spin_until(lambda: page_value(driver, "page.viewer"), 30, "the page to connect", node)


def show(driver, peer, node, image):
    """Publishes ``image``, waits for the node's Track of it and for the page to show it."""
    msg = peer.image_message(image)
    track = peer.publish_and_wait_track(msg, node)
    key = stamp_key(msg.header.stamp)
    peer.spin_until(lambda: page_value(driver, "page.shown && page.shown.key") == key, 15,
                    f"the page to show frame {key}", node)
    return msg, track


def drag(driver, start, end):
    """A real mouse drag (pointer down, moves, up) between two viewport points."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    actions = ActionBuilder(driver)
    actions.pointer_action.move_to_location(*start)
    actions.pointer_action.pointer_down()
    for fraction in (0.25, 0.5, 0.75, 1.0):
        actions.pointer_action.move_to_location(round(start[0] + fraction * (end[0] - start[0])),
                                                round(start[1] + fraction * (end[1] - start[1])))
    actions.pointer_action.pointer_up()
    actions.perform()
    ActionChains(driver).reset_actions()


def drag_box(driver, image_box):
    """Drags around ``image_box`` (image pixels) on the page; returns the box in image pixels that the
    drag's viewport points map to (what the page must send), and the page's scale."""
    left, top, width, height = driver.execute_script(
        "const r = document.getElementById('overlay').getBoundingClientRect(); return [r.left, r.top, r.width, r.height];")
    scale_x, scale_y = IMAGE_SIZE[0] / width, IMAGE_SIZE[1] / height
    x, y, w, h = image_box
    start = (round(left + x / scale_x), round(top + y / scale_y))
    end = (round(left + (x + w) / scale_x), round(top + (y + h) / scale_y))
    drag(driver, start, end)
    expected = ((start[0] - left) * scale_x, (start[1] - top) * scale_y,
                (end[0] - start[0]) * scale_x, (end[1] - start[1]) * scale_y)
    return expected, (scale_x, scale_y)


def wait_result(driver, peer, node, command: str):
    """The page's answer to the command just given (then forgotten, for the next one)."""
    peer.spin_until(lambda: (page_value(driver, "page.lastResult && page.lastResult.command") == command), 30,
                    f"the page's {command} result", node)
    return driver.execute_script("const result = window.dptrackerConsole.lastResult; "
                                 "window.dptrackerConsole.lastResult = null; return result;")


def test_drag_starts_the_track_on_the_shown_frame_overlay_follows_stop_ends_it(running, chromium,  # noqa: F811
                                                                             tiny_checkpoint):
    from selenium.webdriver.common.by import By

    from dptracker_core.tracker import Tracker

    node, peer, url = running
    driver = chromium
    open_page(driver, url, peer, node)
    frames = [moving_block_frame(i) for i in range(6)]
    for image in frames[:2]:
        shown, idle = show(driver, peer, node, image)
        assert (idle.track_id, idle.state) == (0, 0)
    assert page_value(driver, "document.getElementById('state').textContent") == "IDLE"

    # The block of frame 1 is at x = 284; the page is scaled, so CSS pixels are not image pixels.
    expected, scale = drag_box(driver, (284.0, 200.0, 60.0, 60.0))
    assert abs(scale[0] - 1) > 0.1, f"the page should show the image scaled, scale {scale}"
    result = wait_result(driver, peer, node, "init")
    assert result["ok"], result
    track_id = result["track_id"]
    shown_ns = shown.header.stamp.sec * 1_000_000_000 + shown.header.stamp.nanosec
    # The node took the frame that was shown (found by its stamp, not the latest-frame fallback).
    assert f"from frame {shown_ns} ns" in result["message"] and "used the latest" not in result["message"]
    sent = page_value(driver, "page.lastInit")
    assert sent["stamp"] == {"sec": shown.header.stamp.sec, "nanosec": shown.header.stamp.nanosec}
    np.testing.assert_allclose(sent["box"], expected, rtol=0, atol=1.0)

    # The node's boxes are the tracker's, initialised on the shown frame with the dragged box.
    init_box = tuple(float(v) for v in np.float32(sent["box"]))
    reference = Tracker.from_checkpoint(tiny_checkpoint, variant="t", backend="torch", color="bgr", num_threads=1)
    reference.initialize(frames[1], init_box)
    on_shown_frame = [t for t in peer.tracks if t.track_id == track_id and t.header.stamp == shown.header.stamp]
    for track in on_shown_frame:    # a Track of the init frame itself carries the dragged box
        np.testing.assert_allclose([track.x, track.y, track.width, track.height], init_box, rtol=0, atol=1.0)
    for image in frames[2:5]:
        _msg, track = show(driver, peer, node, image)
        expected_result = reference.track(image)
        assert track.track_id == track_id and track.state == int(expected_result.state)
        box = [track.x, track.y, track.width, track.height]
        np.testing.assert_allclose(box, np.float32(expected_result.box), rtol=0, atol=1e-3)
        # The overlay is the Track of the frame shown, and the state badge follows.
        peer.spin_until(lambda: page_value(driver, "page.overlayMatched ? page.overlayBox : null") is not None, 15,
                        "the overlay of the shown frame", node)
        np.testing.assert_allclose(page_value(driver, "page.overlayBox"), box, rtol=0, atol=1e-3)
        state_name = expected_result.state.name
        assert driver.find_element(By.ID, "state").text == state_name
        assert driver.find_element(By.ID, "track").text == f"track {track_id}"

    driver.find_element(By.ID, "stop").click()
    stopped = wait_result(driver, peer, node, "stop")
    assert stopped["ok"] and f"track {track_id} ended" in stopped["message"], stopped
    _msg, after = show(driver, peer, node, frames[5])
    assert (after.track_id, after.state) == (0, 0)
    peer.spin_until(lambda: driver.find_element(By.ID, "state").text == "IDLE", 10, "the page to say IDLE", node)
    assert page_value(driver, "page.overlayMatched") and page_value(driver, "page.overlayBox") is None
    # All of it under the console's Content-Security-Policy, which blocked nothing the page does;
    # the policy is in force: an inline script is refused, and reported.
    assert policy_violations(driver) == []
    assert not driver.execute_script("const script = document.createElement('script'); "
                                     "script.textContent = 'window.inlineRan = true'; document.body.append(script); "
                                     "return window.inlineRan === true;")
    reported = []
    peer.spin_until(lambda: reported.extend(policy_violations(driver)) or reported, 10, "the report of the refusal",
                    node)
    assert "inline script" in reported[0]


def test_bad_commands_are_refused_on_the_page_and_change_nothing(running, chromium):  # noqa: F811
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    node, peer, url = running
    driver = chromium
    open_page(driver, url, peer, node)
    shown, _ = show(driver, peer, node, moving_block_frame(0))
    stamp = {"sec": shown.header.stamp.sec, "nanosec": shown.header.stamp.nanosec}
    for text, reason in [
        ("{not json", "malformed message"),
        (json.dumps({"type": "init", "stamp": stamp, "box": [600, 400, 100, 100]}), "outside the 640x480 image"),
        (json.dumps({"type": "init", "stamp": {"sec": 3, "nanosec": 0}, "box": [10, 10, 50, 50]}), "was not shown"),
    ]:
        count = page_value(driver, "page.refusals.length")
        driver.execute_script("window.dptrackerConsole.socket.send(arguments[0]);", text)
        peer.spin_until(lambda c=count: page_value(driver, "page.refusals.length") > c, 10, f"a refusal of {text}", node)
        assert reason in page_value(driver, "page.refusals[page.refusals.length - 1]")
        banner = driver.find_element(By.ID, "banner")
        assert banner.is_displayed() and reason in banner.text
    # Nothing changed on the node: the next frame is still IDLE.
    _, idle = show(driver, peer, node, moving_block_frame(1))
    assert (idle.track_id, idle.state) == (0, 0)

    # A click (no drag) sends nothing; a drag starts a track, and Esc ends it.
    drag(driver, (300, 300), (301, 301))
    assert page_value(driver, "page.lastInit") is None
    drag_box(driver, (284.0, 200.0, 60.0, 60.0))
    started = wait_result(driver, peer, node, "init")
    assert started["ok"], started
    ActionChains(driver).send_keys(Keys.ESCAPE).perform()
    stopped = wait_result(driver, peer, node, "stop")
    assert stopped["ok"] and f"track {started['track_id']} ended" in stopped["message"], stopped
    _, after = show(driver, peer, node, moving_block_frame(2))
    assert (after.track_id, after.state) == (0, 0)
