"""The live session (vfi_drake/runs/live.py) driven through its Meshcat page: sliders set with
``Meshcat.SetSliderValue``, buttons clicked with the message a browser sends for a click
(``Meshcat._InjectWebsocketMessage``, Drake's hook for testing message handling), the simulator
stepped by a bounded simulated time, then the state asserted.

Where headless Chromium is installed, a test also opens the live page, checks in screenshots
that the robot and the read-out are drawn, and presses a keyboard shortcut. Set
``VFI_LIVE_SCREENSHOT=docs/figures/live.png`` to keep its screenshot.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams

from vfi_drake.control.tasks.multi import MultiTaskConfig
from vfi_drake.control.tasks.point_position import PointPositionTaskConfig
from vfi_drake.control.tasks.point_to_plane import PointToPlaneTaskConfig
from vfi_drake.control.tasks.priorities import PrioritiesTaskConfig
from vfi_drake.robot.scenario import DIAGRAMS_DIR, load_scenario
from vfi_drake.runs import cli
from vfi_drake.runs.drawing import ACTIVE, FAR, INFLUENCE_BY_UNIT, NEAR, READOUT_PATH, margin_state, owns_row
from vfi_drake.runs.live import BUTTONS, PAUSE, RESET, STOP, TOGGLE, start_live, target_sliders, with_mode


def msgpack_str(s: str) -> bytes:
    b = s.encode()
    assert len(b) < 256
    return (bytes([0xA0 | len(b)]) if len(b) < 32 else bytes([0xD9, len(b)])) + b


def click(meshcat: Meshcat, button: str) -> None:
    """What the page sends when ``button`` is clicked (or its shortcut pressed): the msgpack map
    ``{"type": "button", "name": button}``."""
    message = bytes([0x82]) + msgpack_str("type") + msgpack_str("button") + msgpack_str("name") + msgpack_str(button)
    meshcat._InjectWebsocketMessage(message)


def new_meshcat() -> Meshcat:
    return Meshcat(MeshcatParams(host="localhost", port=0))


@pytest.fixture(scope="module")
def cup():
    session = start_live("cup_on_table", new_meshcat())
    yield session
    session.stop()


def cone(session):
    return session.drawer.readings["cup_cone"]


# ---------------------------------------------------------------------------- without stepping


def test_sliders_follow_the_task_layout():
    x0 = np.zeros(4)
    whole = load_scenario("whole_body").controller.task
    names = [s.name for s in target_sliders(whole, [0.02, 0.1, -0.1, 0.02], x0)]
    assert names == ["l_cup distance (m)", "r_hand x (m)", "r_hand y (m)", "r_hand z (m)"]
    sliders = target_sliders(PointToPlaneTaskConfig(target_distance=0.005), [0.005], [0.2])
    assert len(sliders) == 1 and sliders[0].lo < 0.005 < 0.2 < sliders[0].hi
    assert sliders[0].keys == ("ArrowDown", "ArrowUp")
    two = MultiTaskConfig(tasks=[PointPositionTaskConfig(), PointPositionTaskConfig()])
    keys = [s.keys for s in target_sliders(two, np.zeros(6), np.zeros(6))]
    assert len(set(keys)) == 6  # no shortcut shared between the two hands
    levels = PrioritiesTaskConfig(levels=[PointToPlaneTaskConfig(), two])
    assert [s.index for s in target_sliders(levels, np.zeros(7), np.zeros(7))] == list(range(7))


def test_unknown_task_layout_gets_one_slider_per_entry():
    class Posture:
        kind = "posture"

    sliders = target_sliders(Posture(), [0.1, -0.2], [0.0, 0.0])
    assert [s.name for s in sliders] == ["target[0]", "target[1]"] and [s.index for s in sliders] == [0, 1]


def test_mode_switch_takes_the_torque_file_beside_the_scenario():
    path = DIAGRAMS_DIR / "cup_on_table.yaml"
    velocity = load_scenario(path)
    assert with_mode(velocity, None, path) is velocity
    assert with_mode(velocity, "torque", path).name == "cup_on_table_torque"
    in_place = with_mode(velocity, "torque", None)
    assert (in_place.mode, in_place.time_step) == ("torque", 0.001)
    assert with_mode(load_scenario("cup_on_table_torque"), "velocity", DIAGRAMS_DIR / "cup_on_table_torque.yaml").name == "cup_on_table"
    with pytest.raises(ValueError, match="mode = 'accel'"):
        with_mode(velocity, "accel", path)


def test_colour_states_and_influence_distances():
    assert INFLUENCE_BY_UNIT == {"m": 0.03, "rad": 0.05}
    assert [margin_state(m, 0.03) for m in (0.04, 0.02, 0.0, -0.01)] == [FAR, NEAR, ACTIVE, ACTIVE]
    assert margin_state(0.5, 0.03, active=True) == ACTIVE
    assert owns_row("collision", "collision[chest|l_upper_arm]") and owns_row("cup_cone", "cup_cone")
    assert not owns_row("lateral_1", "lateral_10")


def test_cli_parses_live():
    args = cli.build_parser().parse_args(["live", "cup_on_table", "--mode", "torque", "--record", "x.html"])
    assert (args.scenario, args.mode, args.record, args.until) == ("cup_on_table", "torque", "x.html", None)


# ---------------------------------------------------------------------------- driven through the page


def test_page_has_the_controls(cup):
    assert set(BUTTONS) <= set(cup.meshcat.GetButtonNames())
    assert cup.meshcat.GetSliderNames() == ["l_cup distance (m)"]
    assert cup.meshcat.HasPath(READOUT_PATH)
    assert "CQP" in cup.readout.text and "worst margin" in cup.readout.text


def test_robot_follows_the_slider_then_the_cone_stops_it_and_qp_lets_it_through(cup):
    click(cup.meshcat, RESET)
    cup.advance(0.0)
    q0 = cup.scenario.initial_q()
    np.testing.assert_allclose(cup.positions(), q0, atol=1e-12)
    # Follows: 5 cm lower than the start.
    start = cup.controller.task_target[0] + cup.readings()["task_error"]
    cup.meshcat.SetSliderValue("l_cup distance (m)", round(start - 0.05, 3))
    cup.advance(4.0)
    assert cup.controller.task_target[0] == pytest.approx(start - 0.05, abs=1e-3)
    # Eq. (1) closes the error at rate η: ‖x̃(t)‖ ≈ ‖x̃(0)‖ e^{−ηt}.
    assert cup.readings()["task_error"] < 1.25 * 0.05 * np.exp(-cup.scenario.controller.eta * 4.0)
    assert all(r.value > 0 for r in cup.drawer.readings.values())
    # Stops at a constraint: on the way down to the table the CQP holds the cup inside its cone,
    # whose row is active (drawn red).
    cup.meshcat.SetSliderValue("l_cup distance (m)", 0.005)
    states, lowest = set(), np.inf
    for _ in range(8):
        cup.advance(0.5)
        states.add(cone(cup).state)
        lowest = min(lowest, cone(cup).value)
    assert ACTIVE in states and lowest > -1e-4
    # The QP (button) from the start pose: the cup tilts through φ_safe (eq. 11).
    click(cup.meshcat, RESET)
    click(cup.meshcat, TOGGLE)
    cup.advance(0.0)
    assert not cup.constrained and cup.readings()["controller"] == "QP" and "QP" in cup.readout.text
    cup.advance(4.0)
    assert cone(cup).value < -0.1 and cone(cup).state == ACTIVE
    assert cup.readings()["worst"].constraint == "cup_cone"
    click(cup.meshcat, TOGGLE)
    cup.advance(0.0)
    assert cup.constrained


def test_pause_and_stop_buttons():
    session = start_live("cup_on_table", new_meshcat(), readout=False)
    click(session.meshcat, PAUSE)
    t = session.time
    assert session.advance(1.0) == 0.0 and session.time == t and session.paused
    click(session.meshcat, PAUSE)
    assert session.advance(0.2) == pytest.approx(0.2)
    click(session.meshcat, STOP)
    assert session.advance(1.0) == 0.0 and session.stopped
    session.stop()


def test_target_from_code_moves_the_slider_and_the_recording_is_written(tmp_path):
    record = tmp_path / "live.html"
    session = start_live("cup_on_table", new_meshcat(), record=record)
    session.set_target([0.15])
    assert session.controller.task_target[0] == pytest.approx(0.15)
    assert session.meshcat.GetSliderValue("l_cup distance (m)") == pytest.approx(0.15)
    session.advance(0.6)
    assert session.time == pytest.approx(0.6)
    session.stop()
    html = record.read_text()
    assert "<html" in html.lower() and len(html) > 100_000


def test_whole_body_both_hands_and_the_collision_rows():
    session = start_live("whole_body", new_meshcat(), readout=False)
    assert session.meshcat.GetSliderNames() == ["l_cup distance (m)", "r_hand x (m)", "r_hand y (m)", "r_hand z (m)"]
    # Amber from where the collision rows switch on: influence_distance − d_safe = 0.06 − 0.01 m.
    assert session.drawer.influence == pytest.approx({"cup_cone": 0.05, "joint_limits": 0.05, "collision": 0.05})
    # The right hand's target lies through the torso and under the left arm (whole_body.yaml):
    # the CQP keeps every pair at d_safe, the QP goes through.
    session.advance(3.0)
    collision = session.drawer.readings["collision"]
    assert collision.value > -1e-3 and collision.state != "far"
    assert session.drawer.witnesses["collision"].segments  # pairs within reach are drawn
    session.meshcat.SetSliderValue("r_hand z (m)", 0.10)
    session.advance(0.1)
    assert session.controller.task_target[3] == pytest.approx(0.10)
    click(session.meshcat, RESET)
    click(session.meshcat, TOGGLE)
    session.meshcat.SetSliderValue("r_hand z (m)", 0.02)
    session.advance(3.0)
    assert session.drawer.readings["collision"].value < -0.01
    session.stop()


def test_torque_level_live():
    session = start_live("cup_on_table", new_meshcat(), mode="torque", readout=False)
    assert session.scenario.mode == "torque"
    session.meshcat.SetSliderValue("l_cup distance (m)", 0.1)
    session.advance(0.3)
    assert session.controller.task_target[0] == pytest.approx(0.1)
    assert session.readings()["fallbacks"] == 0 and session.readings()["solver_status"]
    session.stop()


def test_cli_live_records_until_the_given_time(tmp_path):
    record = tmp_path / "cli.html"
    assert cli.main(["live", "cup_on_table", "--until", "0.2", "--record", str(record)]) == 0
    assert record.stat().st_size > 100_000


# ---------------------------------------------------------------------------- in a browser


class Chromium:
    """Headless Chromium driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``:
    commands on fd 3, replies on fd 4, NUL-terminated JSON)."""

    def __init__(self, binary: str, size=(1280, 800)) -> None:
        to_r, self._to = os.pipe()
        self._from, from_w = os.pipe()

        def child() -> None:
            os.dup2(to_r, 3)
            os.dup2(from_w, 4)

        self.proc = subprocess.Popen(
            [binary, "--headless", "--no-sandbox", "--remote-debugging-pipe", "--hide-scrollbars",
             "--enable-unsafe-swiftshader", "--use-angle=swiftshader", f"--window-size={size[0]},{size[1]}", "about:blank"],
            preexec_fn=child, close_fds=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_r)
        os.close(from_w)
        self._buf, self._id, self.session = b"", 0, None
        target = self.send("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.send("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        self.send("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1], deviceScaleFactor=1, mobile=False)

    def send(self, method: str, **params):
        self._id += 1
        message = {"id": self._id, "method": method, "params": params}
        if self.session is not None and not method.startswith("Target."):
            message["sessionId"] = self.session
        os.write(self._to, json.dumps(message).encode() + b"\0")
        while True:
            while b"\0" not in self._buf:
                chunk = os.read(self._from, 1 << 16)
                assert chunk, "chromium closed its DevTools pipe"
                self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                assert "error" not in reply, f"{method}: {reply['error']}"
                return reply["result"]

    def until(self, condition_js: str, timeout_s: float = 60.0) -> None:
        """Resolve once ``condition_js`` holds in the page and, after asking Meshcat to redraw
        (it draws only when told its scene changed; a texture arriving later does not tell it),
        two frames have been drawn."""
        js = (f"new Promise((ok, fail) => {{ const t0 = performance.now(); const poll = () => {{"
              f" let c = false; try {{ c = Boolean({condition_js}); }} catch (e) {{}}"
              f" if (c) {{ if (window.viewer) viewer.set_dirty(); requestAnimationFrame(() => requestAnimationFrame(() => ok(true))); }}"
              f" else if (performance.now() - t0 > {1000 * timeout_s}) fail(new Error('page not ready'));"
              f" else setTimeout(poll, 100); }}; poll(); }})")
        result = self.send("Runtime.evaluate", expression=js, awaitPromise=True)
        assert "exceptionDetails" not in result, result["exceptionDetails"]

    def run(self, js: str) -> None:
        self.send("Runtime.evaluate", expression=js)

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        data = base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])
        self.png = data
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=np.int16)

    def key(self, code: str, key: str, vk: int) -> None:
        for kind in ("keyDown", "keyUp"):
            self.send("Input.dispatchKeyEvent", type=kind, code=code, key=key, windowsVirtualKeyCode=vk)

    def close(self) -> None:
        try:
            os.write(self._to, json.dumps({"id": 0, "method": "Browser.close"}).encode() + b"\0")
        except OSError:
            pass
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._to)
        os.close(self._from)


READY = ("(() => { const o = viewer.scene.getObjectByName('vfi_readout');"
         " if (!o || !viewer.scene.getObjectByName('visualizer')) return false; let ok = false;"
         " o.traverse(c => { const t = c.material && c.material.emissiveMap; if (t && t.image && t.image.width > 0) ok = true; });"
         " return ok && document.querySelector('.dg.main .close-button'); })()")


def hide(name: str) -> str:
    return f"viewer.scene.getObjectByName('{name}').visible = false; viewer.set_dirty();"


@pytest.mark.skipif(shutil.which("chromium") is None and shutil.which("chromium-browser") is None,
                    reason="headless Chromium is not installed")
def test_live_page_in_chromium_draws_robot_and_readout_and_takes_a_shortcut(cup):
    cup.set_constrained(True)
    click(cup.meshcat, RESET)
    cup.advance(4.0)
    browser = Chromium(shutil.which("chromium") or shutil.which("chromium-browser"))
    try:
        browser.send("Page.navigate", url=cup.url)
        browser.until(READY)
        browser.run("document.querySelector('.dg.main .close-button').click()")  # open the controls
        browser.until("document.querySelector('.dg.main .close-button').textContent.includes('Close')")
        full = browser.screenshot()
        if os.environ.get("VFI_LIVE_SCREENSHOT"):
            Path(os.environ["VFI_LIVE_SCREENSHOT"]).write_bytes(browser.png)
        browser.run(hide("vfi_readout"))
        browser.until("!viewer.scene.getObjectByName('vfi_readout').visible")
        no_readout = browser.screenshot()
        browser.run(hide("visualizer"))
        browser.until("!viewer.scene.getObjectByName('visualizer').visible")
        no_robot = browser.screenshot()
        h, w, _ = full.shape
        readout = np.abs(full - no_readout).sum(axis=2) > 30
        robot = np.abs(no_readout - no_robot).sum(axis=2) > 30
        ys, xs = np.nonzero(readout)
        # The read-out: a panel in the upper left quarter; the robot (and table): in the middle.
        assert readout.sum() > 0.02 * h * w and ys.max() < h / 2 and xs.min() < w / 3
        text = full[readout].min(axis=1) > 170  # light text on the dark panel, not a blank quad
        assert text.sum() > 300
        assert robot.sum() > 0.05 * h * w and robot[h // 4: 3 * h // 4, w // 4: 3 * w // 4].mean() > 0.1
        # A keyboard shortcut: C toggles QP/CQP through the page's own key handler.
        before = cup.meshcat.GetButtonClicks(TOGGLE)
        browser.key("KeyC", "c", 67)
        deadline = time.monotonic() + 30.0
        while cup.meshcat.GetButtonClicks(TOGGLE) == before and time.monotonic() < deadline:
            time.sleep(0.05)  # the click travels over the page's websocket
        cup.advance(0.0)
        assert not cup.constrained
    finally:
        browser.close()
    cup.set_constrained(True)
