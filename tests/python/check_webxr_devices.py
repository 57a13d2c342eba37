#!/usr/bin/env python3
"""The WebXR page on the headsets labs have, emulated by Meta's Immersive Web Emulation Runtime
(IWER, from npm: tests/webxr/package.json, installed by .ci/run with `npm ci`), in headless
Chromium against `holospray live --headset webxr`.

IWER replaces the browser's `navigator.xr` with an emulated device (injected before the page's
own script): its session modes, features and blend modes are the device's, and the page learns
them only through the WebXR API. Four devices, one Chromium each, one holospray for all:
- Quest 3 (IWER's own preset): immersive-ar (alpha-blend) in local-floor, with anchors;
- a HoloLens 2 as its Edge has offered it: immersive-vr only, with an additive display, and no
  local-floor granted (the page must fall back to local);
- a VR headset without passthrough (immersive-vr, opaque): refused, the mannequin would be
  hidden;
- a browser with WebXR but no immersive mode: the page says plainly that it cannot enter.
Checked from the page's own pixels (its framebuffer read back, RGBA, saved as PNGs): where it
enters, the background is transparent black and the mannequin is drawn in its colours (and,
the trial being in auto mode, the gantry's plan in its cyan); from
its HUD and state; and from holospray's side (headset_link.json: each page's report, logged).

Usage: check_webxr_devices.py HOLOSPRAY_BIN WORKDIR
"""
import base64, io, json, os, signal, subprocess, sys, time
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from browser import Chromium, start_live  # noqa: E402
from check_webxr import free_port  # noqa: E402

TOKEN = "ci-devices-token"
HERE = os.path.dirname(os.path.abspath(__file__))
IWER = os.path.join(HERE, "..", "webxr", "node_modules", "iwer", "build", "iwer.min.js")
# The viewer once inside, in the space the page was granted (unregistered: the mocap frame):
# 1.1 m in front of the mannequin's chest, looking at it (-Z).
VIEW = (0.0, 1.2, 1.1)

DEVICES = {
    "quest3": ("IWER.metaQuest3", "immersive-ar", "alpha-blend", "local-floor"),
    "hololens2": ("""{
        name: 'HoloLens 2 (Edge)', controllerConfig: undefined,
        supportedSessionModes: ['inline', 'immersive-vr'],
        supportedFeatures: ['viewer', 'local', 'unbounded'],
        supportedFrameRates: [60], isSystemKeyboardSupported: true, internalNominalFrameRate: 60,
        environmentBlendModes: {'immersive-vr': 'additive'}, interactionMode: 'world-space',
        userAgent: 'Mozilla/5.0 (Windows NT 10.0; ARM 64; HoloLens 2) Edg/120.0'}""",
                  "immersive-vr", "additive", "local"),
    "opaque-vr": ("{...IWER.metaQuest3, name: 'VR only', "
                  "supportedSessionModes: ['inline', 'immersive-vr']}", None, "opaque", None),
    "inline-only": ("{...IWER.metaQuest3, name: 'desktop', supportedSessionModes: ['inline']}",
                    None, None, None),
}


def inject(config):
    with open(IWER) as f:
        iwer = f.read()
    return iwer + f"""
;(function () {{
  const device = new IWER.XRDevice({config}, {{ stereoEnabled: false }});
  // At the origin of the device's world until the test moves it: a `local` space (made from
  // the viewer's pose when the page asks for it) then has the same origin as `local-floor`.
  device.position.set(0, 0, 0);
  device[IWER.P_DEVICE].updateViews();
  device.installRuntime({{ forceInstall: true }});
  window.__xrDevice = device;
}})();
"""


def pixels(data_url):
    png = base64.b64decode(data_url.split(",", 1)[1])
    return png, Image.open(io.BytesIO(png)).convert("RGBA")


def run_device(name, url, work, devtools):
    config, mode, blend, space = DEVICES[name]
    chrome = Chromium(os.path.join(work, name), devtools)
    try:
        chrome.call("Page.enable")
        chrome.call("Page.addScriptToEvaluateOnNewDocument", source=inject(config))
        chrome.call("Page.navigate", url=url)
        chrome.wait("window.holospray && holospray.joined && holospray.offered", 30,
                    f"{name}: the page joined and asked the device")
        device = chrome.eval("window.__xrDevice && __xrDevice.name")
        offered = chrome.json("holospray.offered")
        print(f"{name} ({device}): offered {offered}")
        if mode is None and blend is None:
            xr = chrome.wait("holospray.xr", 10, f"{name}: the page's report")
            hud = chrome.wait("document.getElementById('status').textContent.includes('cannot')"
                              " && document.getElementById('status').textContent", 5, "the HUD")
            shown = chrome.eval("getComputedStyle(document.getElementById('enter')).display")
            print(f"{name}: HUD '{hud}', button {shown}")
            assert xr["mode"] is None and "neither immersive-ar nor immersive-vr" in xr["note"], xr
            assert "cannot enter: the device offers neither" in hud and shown == "none", (hud, shown)
            return xr
        assert offered["mode"] == (mode or "immersive-vr"), offered
        # Enter as the wearer would (a click is a user gesture).
        chrome.eval("document.getElementById('enter').click()", gesture=True)
        xr = chrome.wait("holospray.xr", 10, f"{name}: the page's report")
        print(f"{name}: {xr}")
        if mode is None:
            assert xr["mode"] is None and xr["blend"] == blend and "hide" in xr["note"], xr
            return xr
        assert (xr["mode"], xr["blend"], xr["space"]) == (mode, blend, space), xr
        if name == "quest3":
            assert "anchors" in xr["features"], xr
        else:
            assert "local-floor refused" in xr["note"], xr
        chrome.eval(f"__xrDevice.position.set({VIEW[0]}, {VIEW[1]}, {VIEW[2]})")
        frames = chrome.json("holospray.frames")
        chrome.wait(f"holospray.frames > {frames + 10} && holospray.mesh > 0 && holospray.seq > 2",
                    30, f"{name}: frames drawn in the session")
        # The simulated person moves the robot about: the gantry's plan (a small block) and the
        # aim are looked for in up to 8 frames, 0.4 s apart.
        for attempt in range(8):
            chrome.eval("window.holosprayGrab = null; holospray.grab = true")
            png, im = pixels(chrome.wait("window.holosprayGrab", 20, f"{name}: the pixels"))
            px = list(im.getdata())
            plan = sum(p[3] == 255 and p[0] <= 60 and p[1] >= 180 and p[2] >= 220 for p in px)
            shown = chrome.json("[holospray.planShown, holospray.aimShown, holospray.statusDrawn]")
            if shown[0] and plan > 0 and shown[1]:
                break
            time.sleep(0.4)
        with open(os.path.join(work, f"{name}.png"), "wb") as f:
            f.write(png)
        w, h = im.size
        clear = sum(p == (0, 0, 0, 0) for p in px)
        white = sum(p[3] == 255 and min(p[:3]) >= 250 for p in px)
        target = sum(p[3] == 255 and max(p[:3]) - min(p[:3]) > 60 and p[0] < 100 for p in px)
        print(f"{name}: frame {attempt + 1}: auto's gantry plan drawn {shown[0]} ({plan} cyan px), "
              f"aim {shown[1]}, status '{shown[2]}'")
        assert shown[0] and plan > 0, "auto's gantry plan is not drawn"
        assert shown[1] and shown[2] == "automatic", shown
        corners = [im.getpixel(c) for c in [(0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1)]]
        print(f"{name}: {w}x{h} px: {clear} transparent black, {white} white (mannequin), "
              f"{target} target-coloured; corners {corners}")
        assert all(c == (0, 0, 0, 0) for c in corners), corners
        assert clear > 0.3 * w * h, "the background is not transparent"
        assert white > 2000 and target > 500, "the mannequin is not drawn in its colours"
        return xr
    finally:
        chrome.close()


def main():
    binary, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    if not os.path.exists(IWER):
        sys.exit(f"no IWER at {IWER}: install it with `npm ci --prefix tests/webxr`")
    port = free_port()
    out = os.path.join(work, "live")
    env = dict(os.environ, XDG_CONFIG_HOME=os.path.join(work, "config"))
    holo, said = start_live(binary, work, ["--mode", "auto", "--headset", "webxr", "--listen", f"127.0.0.1:{port}",
         "--token", TOKEN, "--duration", "300", "--no-record", "--out", out], env)
    url = f"http://127.0.0.1:{port}/#token={TOKEN}"
    reports = {}
    try:
        for name in DEVICES:
            reports[name] = run_device(name, url, work, free_port())
    finally:
        holo.send_signal(signal.SIGINT)
        holo.stdout.read()
        holo.wait(timeout=120)
    with open(os.path.join(out, "headset_link.json")) as f:
        log = [e["event"] for e in json.load(f)["log"]]
    said = [e for e in log if "enter" in e]
    print("holospray:", *said, sep="\n  ")
    for want in ["entered immersive-ar (alpha-blend) in local-floor, with local-floor, anchors",
                 "entered immersive-vr (additive) in local",
                 "cannot enter: immersive-ar is not offered and immersive-vr here is opaque",
                 "cannot enter: the device offers neither immersive-ar nor immersive-vr"]:
        assert any(want in e for e in said), f"holospray did not log '{want}'"
    print("webxr devices: Quest 3 enters AR, the HoloLens 2 see-through VR in local; the opaque "
          "VR headset and the inline-only browser are refused with the reason, on both sides")


if __name__ == "__main__":
    main()
