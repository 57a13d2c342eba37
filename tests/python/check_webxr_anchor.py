#!/usr/bin/env python3
"""Anchors keep the registration across sessions: a WebXR session walked and registered, left
and entered again, gets its registration back from the headset's spatial anchor without a walk;
with the anchor moved by 5 cm, the restored registration is refused on its check.

`holospray live` takes the headset's marker (and the robot and bust) from the test's VRPN server
(check_placement_live.py's), moving as lab_peers.py's head does; the page runs in headless
Chromium on an IWER Quest 3 (check_webxr_devices.py) whose head follows the same motion
(`T_HO⁻¹ · head(t)`, set at each XR frame's start from the epoch clock both sides share). The
emulated Quest 3 grants `local` only (IWER's `local-floor` is its global space, the same in every
session; `local` starts at the head's pose at entry, so each session has a frame of its own, as a
device's may). Steps:
1. enter, walk: holospray registers the headset; the page makes an anchor, and holospray keeps
   the registration with it (anchors.json in the test's config folder);
2. leave, enter again (the head elsewhere, so a new frame): the page restores its anchor and
   holospray takes the registration back after its check, with no walk;
3. leave, move the anchor 5 cm in IWER's store of persistent anchors (where the device keeps
   it), enter again: the check refuses it (about 50 mm off), and a walk registers the headset.
Checked from holospray's log (headset_link.json) and the page's state.

Usage: check_webxr_anchor.py HOLOSPRAY_BIN WORKDIR
"""
import json, os, signal, subprocess, sys, time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from browser import Chromium, start_live  # noqa: E402
from check_placement_live import VrpnServer, to_z_up  # noqa: E402
from check_webxr import free_port  # noqa: E402
from check_webxr_devices import IWER  # noqa: E402
from lab_peers import T_HO, T_RO, compose, head, inverse  # noqa: E402

TOKEN = "ci-anchor-token"
PAIRS = 150
IWER_KEY = "@immersive-web-emulation-runtime/persistent-anchors"


class Lab(dict):
    """The VRPN server's poses; the head's from the epoch clock less `t0`."""

    def __init__(self, t0):
        super().__init__({"Robot": None, "Bust": None, "Head": None})
        self.t0 = t0

    def __getitem__(self, name):
        if name == "Head":
            return to_z_up(*compose(head(time.time() - self.t0), inverse(T_RO)))
        if name == "Robot":
            return to_z_up((0.1, 1.2, 0.4), (0.0, 0.0, 0.0, 1.0))
        return to_z_up((0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def walker(t0):
    """IWER's Quest 3 without local-floor, its head set at each frame's start to T_HO⁻¹·head(t)
    (lab_peers.py's head, the same formula)."""
    (hp, hq) = inverse(T_HO)
    with open(IWER) as f:
        iwer = f.read()
    return iwer + f"""
;(function () {{
  const config = {{ ...IWER.metaQuest3, name: 'Quest 3 (local only)',
    supportedFeatures: IWER.metaQuest3.supportedFeatures.filter(f => f !== 'local-floor') }};
  const device = new IWER.XRDevice(config, {{ stereoEnabled: false }});
  device.position.set(0, 0, 0);
  device[IWER.P_DEVICE].updateViews();
  device.installRuntime({{ forceInstall: true }});
  window.__xrDevice = device;
  const qmul = (a, b) => [a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
                          a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
                          a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
                          a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2]];
  const rotate = (q, v) => qmul(qmul(q, [...v, 0]), [-q[0], -q[1], -q[2], q[3]]).slice(0, 3);
  const aa = (axis, angle) => [axis[0] * Math.sin(angle / 2), axis[1] * Math.sin(angle / 2),
                               axis[2] * Math.sin(angle / 2), Math.cos(angle / 2)];
  const head = t => [[0.45 + 0.28 * Math.sin(1.05 * t), 1.62 + 0.04 * Math.sin(1.9 * t),
                      0.85 + 0.22 * Math.sin(0.8 * t + 0.3)],
                     qmul(qmul(aa([0, 1, 0], 0.55 * Math.sin(1.4 * t)),
                               aa([1, 0, 0], 0.3 * Math.sin(2.3 * t + 0.5))),
                          aa([0, 0, 1], 0.22 * Math.sin(2.8 * t + 1.2)))];
  const inv = [{list(hp)}, {list(hq)}];
  const start = device[IWER.P_DEVICE].onFrameStart;
  device[IWER.P_DEVICE].onFrameStart = frame => {{
    const t = (performance.timeOrigin + frame.predictedDisplayTime) / 1000 - {t0!r};
    const [p, q] = head(t), r = rotate(inv[1], p);
    device.position.set(inv[0][0] + r[0], inv[0][1] + r[1], inv[0][2] + r[2]);
    device.quaternion.set(...qmul(inv[1], q));
    start(frame);
  }};
}})();
"""


def main():
    binary, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    t0 = time.time()
    vrpn = VrpnServer({})
    vrpn.poses = Lab(t0)
    config = os.path.join(work, "lab.toml")
    with open(config, "w") as f:
        f.write(f"""[calibration]
pairs = {PAIRS}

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
    port = free_port()
    out = os.path.join(work, "live")
    config_home = os.path.join(work, "config")
    env = dict(os.environ, XDG_CONFIG_HOME=config_home)
    holo, said = start_live(binary, work, ["--config", config, "--headset", "webxr", "--listen",
         f"127.0.0.1:{port}", "--token", TOKEN, "--duration", "300", "--no-record", "--out", out], env)
    chrome = Chromium(os.path.join(work, "chromium"), free_port())
    store = os.path.join(config_home, "holospray", "anchors.json")
    times = {}
    try:
        chrome.call("Page.enable")
        chrome.call("Page.addScriptToEvaluateOnNewDocument", source=walker(t0))
        chrome.call("Page.navigate", url=f"http://127.0.0.1:{port}/#token={TOKEN}")
        chrome.wait("window.holospray && holospray.joined && holospray.offered", 30, "joined")

        def enter(name):
            chrome.wait("!holospray.xr", 10, f"{name}: out of the last session")
            chrome.eval("document.getElementById('enter').click()", gesture=True)
            xr = chrome.wait("holospray.xr && holospray.xr.mode && holospray.xr", 10, name)
            assert xr["space"] == "local" and "anchors" in xr["features"], xr
            chrome.wait("holospray.registered === false", 5, f"{name}: the old registration dropped")
            return time.monotonic()

        def leave():
            chrome.eval("__xrDevice.activeSession.end()")

        start = enter("first session")
        chrome.wait("holospray.registered", 90, "the walk registered the headset")
        times["walk"] = time.monotonic() - start
        anchor = chrome.wait("holospray.anchor", 10, "the page's anchor")
        assert not anchor["restored"], anchor
        for _ in range(100):
            kept = json.load(open(store))["anchors"] if os.path.exists(store) else []
            if any(a["uuid"] == anchor["id"] for a in kept):
                break
            time.sleep(0.1)
        else:
            raise AssertionError(f"holospray kept no registration with anchor {anchor['id']}")
        print(f"first session: registered {times['walk']:.1f} s after entering (a walk of "
              f"{PAIRS} pairs); anchor {anchor['id'][:8]} kept in {store}")

        leave()
        time.sleep(1.0)
        start = enter("second session")
        restored = chrome.wait("holospray.anchor && holospray.anchor.restored && holospray.anchor",
                               10, "the anchor restored")
        assert restored["id"] == anchor["id"], restored
        chrome.wait("holospray.registered", 30, "the registration restored")
        times["restore"] = time.monotonic() - start
        print(f"second session: registered again {times['restore']:.1f} s after entering")

        leave()
        time.sleep(1.0)
        moved = chrome.eval(f"""(() => {{
            const all = JSON.parse(localStorage.getItem({json.dumps(IWER_KEY)}));
            all[{json.dumps(anchor['id'])}][12] += 0.05;
            localStorage.setItem({json.dumps(IWER_KEY)}, JSON.stringify(all));
            return all[{json.dumps(anchor['id'])}][12]; }})()""")
        print(f"the anchor moved 5 cm along x in IWER's store (x now {moved:.3f} m)")
        start = enter("third session")
        chrome.wait("holospray.anchor && holospray.anchor.restored", 10, "the moved anchor")
        chrome.wait("holospray.line && holospray.line.includes('walk')", 20, "the refusal")
        refused_at = time.monotonic() - start
        registered = chrome.json("holospray.registered")
        assert not registered, "registered from the moved anchor"
        chrome.wait("holospray.registered", 90, "the walk after the refusal")
        times["walk again"] = time.monotonic() - start
        print(f"third session: refused {refused_at:.1f} s after entering; the walk registered "
              f"{times['walk again']:.1f} s after entering")
    finally:
        chrome.close()
        holo.send_signal(signal.SIGINT)
        holo.stdout.read()
        holo.wait(timeout=120)
        vrpn.stop = True
    with open(os.path.join(out, "headset_link.json")) as f:
        log = [e["event"] for e in json.load(f)["log"] if e["event"].startswith("calibration:")]
    print("holospray:", *log, sep="\n  ")
    kept = [i for i, l in enumerate(log) if "registration kept with the headset's anchor" in l]
    back = [i for i, l in enumerate(log) if "registration restored from the headset's anchor" in l]
    refused = [i for i, l in enumerate(log) if "refused" in l]
    assert kept and back and refused, log
    assert kept[0] < back[0] < refused[0], log
    rms = float(log[refused[0]].split("refused: ")[1].split(" mm")[0])
    assert 40 <= rms <= 60, f"the moved anchor's registration is {rms} mm off, not about 50"
    assert times["restore"] < times["walk"], times
    print(f"anchors: the registration came back in {times['restore']:.1f} s without a walk "
          f"(the walk took {times['walk']:.1f} s); the anchor moved 5 cm was refused, {rms:.1f} mm off")


if __name__ == "__main__":
    main()
