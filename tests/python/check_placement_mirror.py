#!/usr/bin/env python3
"""The placement check in the mirror's window, as a researcher runs it: `holospray mirror
--live --placement` (under a virtual display) against the VRPN server of
check_placement_live.py, with a WebXR link. This script is the person: a headset client of the
link (the pairing token, as the page is) reads each target it is shown (the newest message:
a person sees the current frame, not a queue of old ones) and has the VRPN server put the
tracked cube there, a few millimetres off, then hold it still, for the first PLACED targets;
the next one it leaves shown, the cube put away, so the window's screenshot after --frames
frames (the trial keeps the wall clock's pace whatever the frame rate) shows the panel and a
target. Closing the window writes the trial's placement files, whose errors must be the offsets
the script used (to 0.1 mm).

Usage: check_placement_mirror.py HOLOSPRAY_BIN WORKDIR SHOT.png
"""
import csv, glob, json, math, os, socket, subprocess, sys, threading, time
import websocket
from PIL import Image
from check_placement_live import VrpnServer, free_port, to_z_up, MAGENTA

TOKEN = "ci-mirror-placement"
OFFSETS_MM = [3.0, 8.0, 5.0, 2.0, 6.0, 4.0, 7.0, 9.0, 1.0, 5.5]
PLACED = 4


def main():
    binary, work, shot = sys.argv[1], sys.argv[2], sys.argv[3]
    os.makedirs(work, exist_ok=True)
    vrpn = VrpnServer({
        "Robot": ((0.15, -0.35, 1.25), (0.0, 0.0, 0.0, 1.0)),
        "Bust": ((0.0, 0.5, 1.0), (0.0, 0.0, 0.0, 1.0)),
        "Cube": None,
    })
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

[[lab.vrpn.bodies]]
body = "cube"
tracker = "Cube"
""")
    port = free_port()
    out = os.path.join(work, "mirror")
    holo = subprocess.Popen(
        ["xvfb-run", "-a", "-s", "-screen 0 1280x720x24", binary, "mirror", "--config", config,
         "--live", "--placement", "--placement-unregistered", "--headset", "webxr",
         "--listen", f"127.0.0.1:{port}", "--token", TOKEN, "--no-record", "--out", out,
         "--screenshot", shot, "--frames", "480"],
        stdout=open(os.path.join(work, "mirror.log"), "w"), stderr=subprocess.STDOUT)
    placed = {}
    try:
        ws = None
        for _ in range(300):
            try:
                ws = websocket.create_connection(f"ws://127.0.0.1:{port}/link", timeout=5)
                break
            except OSError:
                time.sleep(0.1)
        assert ws, "the mirror's link never answered"
        ws.send(json.dumps({"type": "hello", "version": 1, "token": TOKEN}))
        newest = {"target": None, "closed": False}

        def read():
            # Every message as it comes; the person acts on the newest target.
            while True:
                try:
                    m = ws.recv()
                except Exception:
                    break
                if m == "":
                    break  # the link closed (the window went)
                if isinstance(m, str) and m:
                    m = json.loads(m)
                    if m.get("type") == "poses":
                        newest["target"] = m.get("target")
            newest["closed"] = True

        threading.Thread(target=read, daemon=True).start()
        shown, t0 = 0, time.monotonic()
        while holo.poll() is None and not newest["closed"]:
            target = newest["target"]
            if target and target["number"] != shown:
                shown = target["number"]
                vrpn.set("Cube", None)  # picked up
                if shown <= PLACED:
                    time.sleep(0.3)
                    d = OFFSETS_MM[(shown - 1) % len(OFFSETS_MM)] * 1e-3
                    p = [target["p"][0] + d, target["p"][1], target["p"][2]]
                    vrpn.set("Cube", to_z_up(p, target["q"]))
                    placed[shown] = d * 1e3
            # A client must speak: its pose, now and then (the page sends one every frame).
            try:
                ws.send(json.dumps({"type": "pose", "t": time.monotonic() - t0,
                                    "p": [0.5, 1.4, 0.5], "q": [0.0, 0.0, 0.0, 1.0]}))
            except Exception:
                break
            time.sleep(1 / 60)
        holo.wait(timeout=300)
    finally:
        if holo.poll() is None:
            holo.kill()
        vrpn.stop = True
    log = open(os.path.join(work, "mirror.log")).read()
    assert holo.returncode == 0, f"the mirror exited with {holo.returncode}:\n{log}"
    im = Image.open(shot).convert("RGB")
    magenta = sum(1 for p in im.getdata() if MAGENTA(p))
    print(f"mirror: screenshot {im.size}, {magenta} magenta pixels (the target); "
          f"targets shown {sorted(placed)}")
    assert magenta > 50, "no target in the mirror's view"
    files = glob.glob(os.path.join(out, "*-placement.csv"))
    assert len(files) == 1, (files, log)
    rows = list(csv.DictReader(open(files[0])))
    assert len(rows) == PLACED, (rows, log)
    for r in rows:
        want = placed[int(r["target"])]
        assert abs(float(r["pos_err_mm"]) - want) < 0.1 and float(r["ang_err_mrad"]) < 0.1, (r, want)
    print(f"mirror: {len(rows)} placements in {os.path.basename(files[0])}, each at the "
          f"offset the hand used: " + ", ".join(f"{float(r['pos_err_mm']):.2f} mm" for r in rows))


if __name__ == "__main__":
    main()
