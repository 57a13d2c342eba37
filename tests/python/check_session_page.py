#!/usr/bin/env python3
"""The participant's view of a study session: the headset's WebXR page, in headless Chromium,
shows the step's line that the session in the mirror gives it.

The mirror runs a one-participant session on the live sources (`mirror --study 1 --live
--headset webxr`): the motion capture is the VRPN server of check_placement_live.py (robot,
bust and the headset's marker at 240 Hz), and Chromium opens the page with a fixed viewer pose.
Checked, each from the page's DOM (`#prompt`, the line drawn over the view):
- at the participant's step, the welcome line, before anything is typed in the mirror;
- once the mirror's form is filled in (xdotool: the id, Y, Enter), the calibration's line;
- the headset's marker and the page's viewer then slide back and forth together without
  turning: the walk is refused, and the page shows the refusal (what the head must do) in
  place of the calibration's line, while the session stays at the calibration. (Which refusal is
  the calibration's to say: headless Chromium draws about 12 frames a second here, and the
  walk has been refused for too few pairs.)

Run under a virtual display (the mirror needs one):
    xvfb-run -a -s "-screen 0 1280x720x24" python3 check_session_page.py HOLOSPRAY_BIN WORKDIR
"""
import json
import math
import os
import subprocess
import sys
import threading
import time
import urllib.request

import websocket

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check_placement_live import VrpnServer, to_z_up  # noqa: E402
from check_webxr import free_port  # noqa: E402

TOKEN = "ci-session-token"
POSE = [0.0, 1.2, 1.1, 0.0, 0.0, 0.0, 1.0]
WELCOME = "Welcome: the researcher is setting up."
CALIBRATING = "Calibrating: walk about and turn your head slowly, up, down and sideways."


def main():
    binary, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    port, devtools = free_port(), free_port()
    out = os.path.join(work, "session")
    head = ((0.0, 1.6, 1.2), (0.0, 0.0, 0.0, 1.0))
    vrpn = VrpnServer({
        "Robot": to_z_up((0.1, 1.2, 0.4), (0.0, 0.0, 0.0, 1.0)),
        "Bust": to_z_up((0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
        "Head": to_z_up(*head),
    })
    config = os.path.join(work, "lab.toml")
    with open(config, "w") as f:
        f.write(f"""[calibration]
pairs = 60

[lab.vrpn]
server = "127.0.0.1:{vrpn.port}"
up = "z"

[[lab.vrpn.bodies]]
body = "robot"
tracker = "Robot"

[[lab.vrpn.bodies]]
body = "mannequin"
tracker = "Bust"

[[lab.vrpn.bodies]]
body = "headset"
tracker = "Head"
""")
    log = open(os.path.join(work, "mirror.log"), "w")
    mirror = subprocess.Popen(
        [binary, "mirror", "--study", "1", "--live", "--headset", "webxr",
         "--listen", f"127.0.0.1:{port}", "--token", TOKEN, "--config", config, "--out", out],
        stdout=log, stderr=subprocess.STDOUT)
    chrome = None

    def fail(why):
        print(f"check_session_page: {why}", file=sys.stderr)
        # What the mirror's window showed, for the log's reader.
        from PIL import ImageGrab
        ImageGrab.grab(xdisplay=os.environ["DISPLAY"]).save(os.path.join(work, "failed.png"))
        for p in (mirror, chrome):
            if p is not None and p.poll() is None:
                p.kill()
        log.flush()
        with open(os.path.join(work, "mirror.log")) as f:
            sys.stderr.write(f.read()[-3000:])
        sys.exit(1)

    found = subprocess.run(
        ["timeout", "180", "xdotool", "search", "--sync", "--name", "holospray mirror"],
        capture_output=True, text=True)
    if not found.stdout.strip():
        fail("the mirror's window never appeared")
    window = found.stdout.split()[0]
    chrome = subprocess.Popen(
        ["chromium", "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--window-size=800,600",
         f"--remote-debugging-port={devtools}",
         f"--user-data-dir={os.path.join(work, 'chromium-profile')}", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=open(os.path.join(work, "chromium.log"), "w"))
    target = None
    for _ in range(100):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{devtools}/json") as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages:
                target = pages[0]["webSocketDebuggerUrl"]
                break
        except OSError:
            pass
        time.sleep(0.2)
    if not target:
        fail("Chromium's DevTools never answered")
    cdp = websocket.create_connection(target, timeout=30, suppress_origin=True)
    ids = iter(range(1, 10**6))

    def call(method, **params):
        i = next(ids)
        cdp.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            m = json.loads(cdp.recv())
            if m.get("id") == i:
                if "error" in m:
                    fail(f"{method}: {m['error']}")
                return m["result"]

    def prompt():
        r = call("Runtime.evaluate", returnByValue=True,
                 expression="(document.getElementById('prompt') || {}).textContent || ''")
        return r["result"].get("value") or ""

    class Retry(Exception):
        pass

    def wait_for(what, test, seconds, quiet=False):
        seen = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if mirror.poll() is not None:
                fail(f"the mirror exited ({mirror.returncode}) waiting for {what}")
            p = prompt()
            if not seen or seen[-1] != p:
                seen.append(p)
            if test(p):
                return p
            time.sleep(0.2)
        if quiet:
            raise Retry
        fail(f"the page never showed {what}; it showed {seen}")

    call("Page.enable")
    call("Page.navigate",
         url=f"http://127.0.0.1:{port}/#token={TOKEN}&pose=" + ",".join(map(str, POSE)))
    p = wait_for("the welcome line", lambda p: p == WELCOME, 90)
    print(f"check_session_page: at the participant's step the page shows \u201c{p}\u201d")

    def sent():
        r = call("Runtime.evaluate", returnByValue=True,
                 expression="(window.holospray || {}).posesSent || 0")
        return r["result"].get("value") or 0

    n0, t0 = sent(), time.monotonic()
    time.sleep(3)
    rate = (sent() - n0) / (time.monotonic() - t0)
    print(f"check_session_page: the page sends {rate:.1f} poses a second (its frame rate)")

    def key(*args):
        subprocess.run(["xdotool", *args], check=True)
        time.sleep(0.4)

    key("windowfocus", "--sync", window)
    time.sleep(4)
    key("type", "--window", window, "--delay", "120", "LAB-1")
    key("key", "--window", window, "Return")
    key("key", "--window", window, "y")
    key("key", "--window", window, "Return")
    # A frame of the mirror that takes longer than the keys' spacing (a loaded machine's
    # software renderer) sees the id field's Return, Y and Return together: the field keeps
    # the keyboard for that frame and the form gets neither. A person then sees no consent
    # and presses Y and Enter again; so does this (at the calibration, Enter before the walk
    # is solved does nothing).
    for attempt in range(4):
        try:
            p = wait_for("the calibration's line", lambda p: p == CALIBRATING,
                         60 if attempt == 3 else 15, quiet=attempt < 3)
            break
        except Retry:
            print("check_session_page: the form has not gone on in 15 s; Y and Enter again")
            key("key", "--window", window, "y")
            time.sleep(1)
            key("key", "--window", window, "Return")
    print(f"check_session_page: at the calibration the page shows \u201c{p}\u201d")

    # The head slides 20 cm left and right without turning (a pair each 5 mm of it).
    def slide():
        start = time.monotonic()
        while not vrpn.stop:
            x = 0.2 * math.sin(1.5 * (time.monotonic() - start))
            vrpn.set("Head", to_z_up((x, *head[0][1:]), head[1]))
            time.sleep(1 / 120)

    threading.Thread(target=slide, daemon=True).start()
    # The page's viewer slides with it (its inline pose is the URL's, changed in place).
    call("Runtime.evaluate", expression=f"""
        const x0 = urlPose[0], t0 = performance.now();
        setInterval(() => {{ urlPose[0] = x0 + 0.2 * Math.sin(1.5 * (performance.now() - t0) / 1000); }}, 8);
    """)
    p = wait_for("a refusal of the walk", lambda p: p not in ("", WELCOME, CALIBRATING), 120)
    # Every refusal of a walk says what the head must do.
    if "head" not in p:
        fail(f"the page shows \u201c{p}\u201d, not a refusal of the walk")
    print(f"check_session_page: the walk of a head that does not turn is refused, and the page "
          f"shows \u201c{p}\u201d")
    with open(os.path.join(out, "session.json")) as f:
        s = json.load(f)
    step = s["steps"][s["cursor"]]
    if step["kind"] != "calibration" or s["calibrations"]:
        fail(f"the session moved on from the refused walk: {step}, {s['calibrations']}")
    with open(os.path.join(out, "participants.csv")) as f:
        if "LAB-1" not in f.read():
            fail("participants.csv has not the id typed in the mirror")
    mirror.send_signal(2)
    try:
        mirror.wait(timeout=60)
    except subprocess.TimeoutExpired:
        fail("the mirror did not close within 60 s of Ctrl-C")
    chrome.kill()
    vrpn.stop = True


if __name__ == "__main__":
    main()
