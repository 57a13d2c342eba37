#!/usr/bin/env python3
"""Motion to photon on the WebXR page: a tracked body moved by the test's VRPN server at known
times, until the page's pixels show it; with the page's prediction off and on.

`holospray live --headset webxr` takes the robot from a VRPN server written here (byte layouts
from VRPN's own sources: check_placement_live.py), which sends at 240 Hz a pose computed from
the epoch clock at the moment it is sent: the robot sweeps 0.3 m/s back and forth along x. The
page runs in headless Chromium inside an IWER-emulated Quest 3 (check_webxr_devices.py), its
viewer 0.6 m in front of the robot, and reads back, after each frame, one row of its framebuffer
through the robot: the drawn robot's column, with the epoch time it was read. The column is
turned into the drawn x by a calibration made first with the robot held still at known places;
the drawn x is then where the sweep was at some time, and the lag is the read time less that.
Only frames with the sweep straight for 0.2 s around them count (no turn-round in the window).
The lag is reported at the pixel (its read-back) and at the frame's predicted display time (the
read-back less the frame's own draw time): what the page predicts for, and what is asserted, as
the software renderer's speed is the shared machine's and no part of the page.

The read-back is the pixel's earliest moment, not a display's photon (there is no display:
SwiftShader draws into memory); a headset adds its compositor's time, which its predicted
display time covers. The page's clock and Python's are the same machine's epoch clock; their
offset is measured over DevTools (the fastest of 20 round trips) and taken out.

Writes latency.json (median, p95, frames, per run) and latency.png (the lag's distribution).
Usage: check_webxr_latency.py HOLOSPRAY_BIN WORKDIR
"""
import json, math, os, signal, subprocess, sys, time
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from browser import Chromium, start_live  # noqa: E402
from check_placement_live import VrpnServer, to_z_up  # noqa: E402
from check_webxr import free_port  # noqa: E402
from check_webxr_devices import inject  # noqa: E402

TOKEN = "ci-latency-token"
SPEED, HALF = 0.3, 0.15  # m/s, m: the sweep, x from -HALF to +HALF
Y, Z = 1.2, 0.0          # the robot's height and depth, mocap frame (y up)
VIEW = (0.0, 1.2, 0.6)   # the viewer, looking along -z
FRAME_60HZ_MS = 1000 / 60


class Robot(dict):
    """The VRPN server's poses: the robot where it is told to be, or sweeping (epoch time)."""

    def __init__(self):
        super().__init__({"Robot": None, "Bust": to_z_up((10.0, 0.0, 0.0), (0, 0, 0, 1))})
        self.still = 0.0
        self.sweep_from = None

    def __getitem__(self, name):
        if name != "Robot":
            return dict.__getitem__(self, name)
        x = self.still if self.sweep_from is None else sweep(time.time() - self.sweep_from)
        return to_z_up((x, Y, Z), (0.0, 0.0, 0.0, 1.0))

    def __iter__(self):
        return iter(["Robot", "Bust"])


def sweep(s):
    """x after `s` seconds of the sweep: a triangle wave, from 0 going +x."""
    leg = 2 * HALF / SPEED
    u = (s + leg / 2) % (2 * leg)
    return -HALF + SPEED * u if u < leg else HALF - SPEED * (u - leg)


def true_time(x, t_read, start):
    """When, near `t_read` (s after `start`), the sweep was at `x`: None unless the sweep is
    straight from 0.15 s before to 0.05 s after (one leg, one answer)."""
    leg = 2 * HALF / SPEED
    s0, s1 = t_read - 0.15, t_read + 0.05
    k0, k1 = math.floor((s0 + leg / 2) / leg), math.floor((s1 + leg / 2) / leg)
    if k0 != k1 or s0 < 0:
        return None
    begin = k0 * leg - leg / 2  # the leg's start, seconds into the sweep
    going_up = k0 % 2 == 0
    return begin + ((x + HALF) if going_up else (HALF - x)) / SPEED


def page_clock_offset(chrome):
    """The page's epoch clock less Python's, ms (the fastest of 20 round trips)."""
    best = None
    for _ in range(20):
        a = time.time() * 1000
        p = chrome.eval("performance.timeOrigin + performance.now()")
        b = time.time() * 1000
        if best is None or b - a < best[0]:
            best = (b - a, p - (a + b) / 2)
    return best[1]


def enter(chrome, url, row_of=None):
    chrome.call("Page.navigate", url="about:blank")
    time.sleep(0.3)
    chrome.call("Page.navigate", url=url)
    chrome.wait("window.holospray && holospray.joined && holospray.offered && holospray.clock",
                30, "the page joined and measured holospray's clock")
    chrome.eval("document.getElementById('enter').click()", gesture=True)
    xr = chrome.wait("holospray.xr", 10, "the session")
    assert xr["mode"] == "immersive-ar", xr
    chrome.eval(f"__xrDevice.position.set({VIEW[0]}, {VIEW[1]}, {VIEW[2]})")
    chrome.wait("holospray.camera && holospray.frames > 10", 20, "frames")
    cam = chrome.json("holospray.camera")
    row = cam["height"] // 2
    chrome.eval(f"holospray.probe = {{row: {row}}}; window.holosprayProbe = []")
    return cam


def samples(chrome, since_ms):
    got = chrome.json(f"holosprayProbe.filter(s => s.read > {since_ms})")
    return [s for s in got if s["n"] > 3]


def plot(path, runs):
    """The lags' cumulative distributions, one curve a run, with one 60 Hz frame marked."""
    from PIL import Image, ImageDraw
    w, h, left, bottom, top, right = 720, 400, 60, 50, 20, 20
    im = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(im)
    top_ms = 20 * math.ceil(max(max(l) for _, l, _ in runs) / 20)
    x = lambda ms: left + (w - left - right) * (ms + 20) / (top_ms + 20)
    y = lambda f: h - bottom - (h - bottom - top) * f
    d.rectangle([left, top, w - right, h - bottom], outline="black")
    for ms in range(-20, top_ms + 1, 20):
        d.line([x(ms), h - bottom, x(ms), h - bottom + 5], fill="black")
        d.text((x(ms) - 8, h - bottom + 8), str(ms), fill="black")
    for f in (0, 0.25, 0.5, 0.75, 1):
        d.line([left - 5, y(f), left, y(f)], fill="black")
        d.text((left - 35, y(f) - 6), f"{f:.2f}", fill="black")
    d.text((w / 2 - 120, h - 20), "lag of the drawn robot behind the real one, ms", fill="black")
    d.text((4, 4), "fraction of frames", fill="black")
    for k in range(0, int(h - bottom - top), 8):  # one 60 Hz frame, dashed
        d.line([x(FRAME_60HZ_MS), top + k, x(FRAME_60HZ_MS), top + k + 4], fill="grey")
    d.text((x(FRAME_60HZ_MS) + 4, y(0.1)), "one 60 Hz frame", fill="grey")
    for k, (name, lags, colour) in enumerate(runs):
        lags = sorted(max(-20.0, v) for v in lags)
        pts = [(x(v), y((i + 1) / len(lags))) for i, v in enumerate(lags)]
        d.line(pts, fill=colour, width=2)
        med = lags[len(lags) // 2]
        d.text((left + 10, top + 10 + 16 * k), f"{name}: median {med:.1f} ms", fill=colour)
    im.save(path)


def main():
    binary, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    robot = Robot()
    vrpn = VrpnServer({})
    vrpn.poses = robot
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
""")
    port = free_port()
    out = os.path.join(work, "live")
    env = dict(os.environ, XDG_CONFIG_HOME=os.path.join(work, "config"))
    holo, said = start_live(binary, work, ["--config", config, "--headset", "webxr", "--listen",
         f"127.0.0.1:{port}", "--token", TOKEN, "--duration", "300", "--no-record", "--out", out], env)
    chrome = Chromium(os.path.join(work, "chromium"), free_port(), size=(800, 600))
    results = {}
    try:
        chrome.call("Page.enable")
        chrome.call("Page.addScriptToEvaluateOnNewDocument", source=inject("IWER.metaQuest3"))
        base = f"http://127.0.0.1:{port}/#token={TOKEN}"
        # The pixel-to-x calibration: the robot held still at known places.
        enter(chrome, base)
        places, columns = np.linspace(-HALF, HALF, 7), []
        for x in places:
            robot.sweep_from, robot.still = None, float(x)
            time.sleep(0.6)
            t = time.time() * 1000 + page_clock_offset(chrome)
            time.sleep(0.4)
            cols = [s["x"] for s in samples(chrome, t)]
            assert len(cols) >= 3, f"the robot at x = {x} was not seen ({len(cols)} frames)"
            columns.append(float(np.median(cols)))
        fit = np.polyfit(columns, places, 1)
        residual = np.array(places) - np.polyval(fit, columns)
        print(f"calibration: {fit[0] * 1000:.3f} mm per pixel, residual "
              f"{np.abs(residual).max() * 1000:.2f} mm at most over {len(places)} places")
        assert np.abs(residual).max() < 0.002, residual
        for name, fragment in [("prediction off", "&predict=0"), ("prediction on", "")]:
            enter(chrome, base + fragment)
            offset = page_clock_offset(chrome)
            start = time.time()
            robot.sweep_from = start
            time.sleep(10.0)
            got = samples(chrome, (start + 0.5) * 1000 + offset)
            robot.sweep_from, robot.still = None, 0.0
            lags, at_display, draw, ages = [], [], [], []
            for s in got:
                t_read = (s["read"] - offset) / 1000 - start
                t_true = true_time(float(np.polyval(fit, s["x"])), t_read, 0.0)
                if t_true is not None:
                    lags.append((t_read - t_true) * 1000)
                    # The same frame's lag at its predicted display time (IWER: its start),
                    # the time the page draws for: without the renderer's own draw time.
                    at_display.append(lags[-1] - (s["read"] - s["frame"]))
                draw.append(s["read"] - s["frame"])
                ages.append((s["age"] or 0, s["arrived"] or 0))
            lags = np.array(lags)
            frames = len(got)
            fps = frames / 9.5
            r = {"frames": frames, "counted": len(lags), "fps": round(fps, 1),
                 "median_ms": round(float(np.median(lags)), 2),
                 "p95_ms": round(float(np.percentile(lags, 95)), 2),
                 "p5_ms": round(float(np.percentile(lags, 5)), 2),
                 "at_display_median_ms": round(float(np.median(at_display)), 2),
                 "at_display_p95_ms": round(float(np.percentile(at_display, 95)), 2),
                 "draw_median_ms": round(float(np.median(draw)), 2),
                 "age_at_frame_ms": round(float(np.median([a[0] for a in ages])), 2),
                 "age_on_arrival_ms": round(float(np.median([a[1] for a in ages])), 2),
                 "clock_rtt_ms": round(chrome.json("holospray.clock").get("rtt_ms"), 3)}
            results[name] = r
            results[name + " lags"] = [round(float(x), 2) for x in lags]
            results[name + " lags at display"] = [round(float(x), 2) for x in at_display]
            print(f"{name}: {r}")
    finally:
        chrome.close()
        holo.send_signal(signal.SIGINT)
        holo.stdout.read()
        holo.wait(timeout=120)
        vrpn.stop = True
    with open(os.path.join(work, "latency.json"), "w") as f:
        json.dump(results, f, indent=1)
    plot(os.path.join(work, "latency.png"),
         [("prediction off, at the pixel", results["prediction off lags"], (200, 60, 40)),
          ("prediction on, at the pixel", results["prediction on lags"], (30, 90, 200)),
          ("prediction off, at display time", results["prediction off lags at display"],
           (235, 160, 140)),
          ("prediction on, at display time", results["prediction on lags at display"],
           (140, 180, 235))])
    off, on = results["prediction off"], results["prediction on"]
    for r in (off, on):
        assert r["counted"] >= 50, f"too few frames counted: {r}"
    # What the page is asked to do: draw the body where it is at the frame's predicted display
    # time. The software renderer's own draw time after that (12-25 ms here, with the machine's
    # load) is no part of it: a headset's predicted display time includes its own.
    lag = on["at_display_median_ms"]
    assert abs(lag) < FRAME_60HZ_MS, f"with prediction the lag at display time is {lag} ms"
    assert on["at_display_median_ms"] < off["at_display_median_ms"] - FRAME_60HZ_MS, (on, off)
    assert on["median_ms"] < off["median_ms"], (on, off)
    print(f"motion to pixel: median {off['median_ms']} ms (p95 {off['p95_ms']}) without "
          f"prediction, {on['median_ms']} ms (p95 {on['p95_ms']}) with it; at the frames' display "
          f"time {off['at_display_median_ms']} and {on['at_display_median_ms']} ms; one 60 Hz "
          f"frame is {FRAME_60HZ_MS:.1f} ms")


if __name__ == "__main__":
    main()
