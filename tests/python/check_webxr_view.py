#!/usr/bin/env python3
"""What the person sees beside the dose colours, in the WebXR page's pixels, at the steps of a
scripted session: the status line, the aim point with the spray's footprint ring, and in auto
mode the gantry's plan; and none of them where the configuration switches them off.

`holospray live --mode auto` takes the robot and the bust from the test's VRPN server
(check_placement_live.py's), the robot held still and aimed at the bust's chest; the page runs in
IWER's Quest 3 (check_webxr_devices.py) in headless Chromium, its viewer beside the robot. The
script's steps, each checked from the frame's own pixels (the framebuffer read back):
1. tracked and aimed: the status line reads "automatic" (its pixels equal the page's rendering
   of that text, pixel for pixel), and the ring and aim point are drawn (their yellow);
2. the robot's marker hidden from the cameras (the VRPN server stops sending it): the line reads
   "tracking lost: hold still", and no ring is drawn;
3. the robot seen again: "automatic" and the ring, again.
Then the same with `[view] status = false, aim_ring = false, gantry_plan = false`: neither
line nor ring; and each run's metrics.json says which were on.

Usage: check_webxr_view.py HOLOSPRAY_BIN WORKDIR
"""
import base64, io, json, os, signal, subprocess, sys, time
from PIL import Image, ImageChops

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from browser import Chromium, start_live  # noqa: E402
from check_placement_live import VrpnServer, to_z_up  # noqa: E402
from check_webxr import free_port  # noqa: E402
from check_webxr_devices import inject  # noqa: E402

TOKEN = "ci-view-token"
ROBOT = to_z_up((0.1, 1.2, 0.4), (0.0, 0.0, 0.0, 1.0))  # spraying along -z, at the chest
BUST = to_z_up((0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))
VIEW = (0.4, 1.2, 0.9)  # beside the robot, looking along -z
YELLOW = lambda p: p[3] == 255 and p[0] >= 200 and p[1] >= 200 and p[2] <= 80
CYAN = lambda p: p[3] == 255 and p[0] <= 60 and p[1] >= 180 and p[2] >= 220


def png(data_url):
    return Image.open(io.BytesIO(base64.b64decode(data_url.split(",", 1)[1]))).convert("RGBA")


def frame(chrome, work, name):
    chrome.eval("window.holosprayGrab = null; holospray.grab = true")
    im = png(chrome.wait("window.holosprayGrab", 20, f"{name}: the pixels"))
    im.save(os.path.join(work, f"{name}.png"))
    return im


def status_matches(chrome, im, line):
    """Whether the frame shows `line` where the page drew its status, pixel for pixel."""
    r = chrome.json("holospray.statusRect")
    want = png(chrome.eval(f"holosprayStatusImage({json.dumps(line)}, {r['px']})"))
    top = im.size[1] - r["y"] - r["h"]  # the rectangle's GL y is from the bottom
    got = im.crop((r["x"], top, r["x"] + r["w"], top + r["h"]))
    if got.size != want.size:
        return False, f"sizes {got.size} and {want.size}"
    diff = ImageChops.difference(got, want).getextrema()
    worst = max(hi for _, hi in diff)
    return worst <= 2, f"largest difference {worst} over {got.size[0]}x{got.size[1]} px"


def session(binary, work, view_off):
    os.makedirs(work, exist_ok=True)
    vrpn = VrpnServer({"Robot": ROBOT, "Bust": BUST})
    config = os.path.join(work, "lab.toml")
    with open(config, "w") as f:
        f.write(f"""[lab.vrpn]
server = "127.0.0.1:{vrpn.port}"
up = "z"

[[lab.vrpn.bodies]]
body = "robot"
tracker = "Robot"

[[lab.vrpn.bodies]]
body = "mannequin"
tracker = "Bust"
""" + ("""
[view]
status = false
aim_ring = false
gantry_plan = false
""" if view_off else ""))
    port = free_port()
    out = os.path.join(work, "live")
    env = dict(os.environ, XDG_CONFIG_HOME=os.path.join(work, "config"))
    holo, said = start_live(binary, work, ["--config", config, "--mode", "auto", "--headset", "webxr", "--listen",
         f"127.0.0.1:{port}", "--token", TOKEN, "--duration", "300", "--no-record", "--out", out], env)
    chrome = Chromium(os.path.join(work, "chromium"), free_port())
    seen = []
    try:
        chrome.call("Page.enable")
        chrome.call("Page.addScriptToEvaluateOnNewDocument", source=inject("IWER.metaQuest3"))
        chrome.call("Page.navigate", url=f"http://127.0.0.1:{port}/#token={TOKEN}")
        chrome.wait("window.holospray && holospray.joined && holospray.offered", 30, "joined")
        chrome.eval("document.getElementById('enter').click()", gesture=True)
        chrome.wait("holospray.xr && holospray.xr.mode", 10, "the session")
        chrome.eval(f"__xrDevice.position.set({VIEW[0]}, {VIEW[1]}, {VIEW[2]})")
        chrome.wait("holospray.frames > 10 && holospray.mesh > 0 && holospray.status", 30, "frames")
        steps = [("tracked", None, "automatic", True),
                 ("lost", lambda: vrpn.set("Robot", None), "tracking lost: hold still", False),
                 ("found", lambda: vrpn.set("Robot", ROBOT), "automatic", True)]
        for name, act, line, ring in steps:
            if act:
                act()
            if view_off:
                time.sleep(2.0)
            else:
                chrome.wait(f"holospray.statusDrawn === {json.dumps(line)} && "
                            f"holospray.aimShown === {json.dumps(ring)}", 20, f"{name}: '{line}'")
                time.sleep(0.3)  # a few frames drawn with it
            im = frame(chrome, work, f"{name}{'-off' if view_off else ''}")
            px = list(im.getdata())
            yellow, cyan = sum(map(YELLOW, px)), sum(map(CYAN, px))
            dark = sum(p == (20, 20, 20, 255) for p in px)
            drawn = chrome.json("[holospray.statusDrawn, holospray.aimShown, holospray.planShown]")
            print(f"{name}{' (view off)' if view_off else ''}: drawn {drawn}; {yellow} yellow "
                  f"(ring), {cyan} cyan (plan), {dark} status-box px")
            seen.append((name, yellow, cyan, dark))
            if view_off:
                assert drawn[0] is None and not drawn[1] and not drawn[2], drawn
                assert yellow == 0 and cyan == 0 and dark == 0, (yellow, cyan, dark)
                continue
            ok, how = status_matches(chrome, im, line)
            print(f"  the status line's pixels against '{line}' drawn by the page: {how}")
            assert ok, f"{name}: the frame does not show '{line}' ({how})"
            if ring:
                assert yellow >= 30, f"{name}: no ring ({yellow} yellow px)"
            else:
                assert yellow == 0, f"{name}: a ring with the robot lost ({yellow} yellow px)"
    finally:
        chrome.close()
        holo.send_signal(signal.SIGINT)
        holo.stdout.read()
        holo.wait(timeout=120)
        vrpn.stop = True
    with open(os.path.join(out, "metrics.json")) as f:
        view = json.load(f)["config"]["view"]
    print(f"metrics.json: view {view}")
    on = not view_off
    assert (view["status"], view["aim_ring"], view["gantry_plan"]) == (on, on, on), view
    return seen


def main():
    binary, work = sys.argv[1], sys.argv[2]
    session(binary, os.path.join(work, "on"), False)
    session(binary, os.path.join(work, "off"), True)
    print("webxr view: the status line and the ring in the page's pixels at each step; "
          "none with [view] off; metrics.json says which were on")


if __name__ == "__main__":
    main()
