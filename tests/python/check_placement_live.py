#!/usr/bin/env python3
"""The placement check on the live sources without hardware, end to end: `holospray live
--placement` against a VRPN server written here (byte layouts from VRPN's vrpn_Connection.C and
vrpn_Tracker.C, not from holospray's decoder) and the WebXR page in headless Chromium.

The page is the person's eyes: at each target the script reads the target the page received,
photographs the page and finds the hologram's magenta where the target's centre projects with
the page's own camera; then, as the person's hand, it has the VRPN server put the tracked cube
7 mm off the target and turned 15 mrad, and holds it still. holospray must record every target
with exactly that error (to 0.1 mm / 0.1 mrad) in placement.csv, say its verdict, and stop
after the last.

The check runs with --placement-unregistered: an inline page cannot walk a calibration, so the
hologram is drawn in the mocap frame (what the option is for).

Usage: check_placement_live.py HOLOSPRAY_BIN WORKDIR
"""
import base64, csv, io, json, math, os, re, socket, struct, subprocess, sys, threading, time
import urllib.request
import websocket
from PIL import Image

TOKEN = "ci-placement-token"
TARGETS = 3
OFFSET_M, TURN_RAD = 0.007, 0.015
DIRECTION = (0.6, 0.0, -0.8)  # of the offset, mocap frame (unit)
AXIS = (1 / 3, 2 / 3, 2 / 3)  # of the turn, mocap frame (unit)
# The viewer, mocap frame (the hologram is unregistered): above the table, looking down 50°.
PITCH = -50 * math.pi / 180
POSE = [0.5, 1.35, 0.45, math.sin(PITCH / 2), 0.0, 0.0, math.cos(PITCH / 2)]
# The hologram's magenta (opaque edges, a see-through fill), by hue: no other colour on the page
# has much more red and blue than green.
MAGENTA = lambda p: p[0] > 90 and p[0] - p[1] > 60 and p[2] - p[1] > 40


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


# --- VRPN, as vrpn_Endpoint::marshall_message lays a message out -----------------------------
def vrpn_message(t, sender, kind, payload):
    head = struct.pack(">IIIiiI", 24 + len(payload), int(t), int((t % 1) * 1e6), sender, kind, 0)
    body = head + payload
    return body + b"\0" * (-len(body) % 8)


def vrpn_name(name):
    return struct.pack(">I", len(name) + 1) + name.encode() + b"\0"


def pos_quat(p, q):  # vrpn_Tracker::encode_to: sensor, sensor again, position, quaternion xyzw
    return struct.pack(">ii7d", 0, 0, *p, *q)


class VrpnServer:
    """One client at a time; reports every device's pose at `rate` Hz (Z up, as Vicon's), on
    `port` (0: one the system picks)."""

    def __init__(self, devices, rate=240.0, port=0):
        self.poses = dict(devices)
        self.rate = rate
        self.lock = threading.Lock()
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.listen(1)
        self.port = self.sock.getsockname()[1]
        self.stop = False
        threading.Thread(target=self.serve, daemon=True).start()

    def close(self):
        """Stops serving: the listening socket and the client's connection close."""
        self.stop = True
        self.sock.close()

    def set(self, name, pose):
        with self.lock:
            self.poses[name] = pose

    def serve(self):
        while not self.stop:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            try:
                self.session(c)
            except OSError:
                pass
            c.close()

    def session(self, c):
        c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        c.sendall(b"vrpn: ver. 07.35  0".ljust(24, b"\0"))
        c.settimeout(2)
        theirs = b""
        while len(theirs) < 24:
            got = c.recv(24 - len(theirs))
            if not got:
                return
            theirs += got
        assert theirs.startswith(b"vrpn: ver. 07."), theirs
        clock = 1_700_000_000.0
        names = list(self.poses)
        hello = vrpn_message(clock, 4000, -3, b"127.0.0.1\0")
        for i, name in enumerate(names):
            hello += vrpn_message(clock, 10 + i, -1, vrpn_name(name))
        hello += vrpn_message(clock, 7, -2, vrpn_name("vrpn_Tracker Pos_Quat"))
        c.sendall(hello)
        c.setblocking(False)
        start, k = time.monotonic(), 0
        while not self.stop:
            t = clock + k / self.rate
            with self.lock:
                batch = b"".join(vrpn_message(t, 10 + i, 7, pos_quat(*self.poses[n]))
                                 for i, n in enumerate(names) if self.poses[n] is not None)
            c.sendall(batch)
            k += 1
            wait = start + k / self.rate - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            try:
                if c.recv(256) == b"":
                    return
            except BlockingIOError:
                pass


# --- small rigid-body maths, written here ---------------------------------------------------
def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def rotate(q, v):
    x, y, z, _ = qmul(qmul(q, (*v, 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def to_z_up(p, q):  # mocap frame (y up) to the server's z up: (x, y, z) → (x, −z, y)
    return (p[0], -p[2], p[1]), (q[0], -q[2], q[1], q[3])


def project(point, width, height):
    """Where the page's inline camera (its perspective(1.0, w/h) from POSE) draws `point`."""
    eye, q = POSE[:3], POSE[3:]
    rel = rotate((-q[0], -q[1], -q[2], q[3]), [point[i] - eye[i] for i in range(3)])
    f = 1 / math.tan(0.5)
    x_ndc = f / (width / height) * rel[0] / -rel[2]
    y_ndc = f * rel[1] / -rel[2]
    return (x_ndc + 1) / 2 * width, (1 - y_ndc) / 2 * height


def main():
    binary, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    vrpn = VrpnServer({
        "Robot": ((0.1, -0.2, 1.3), (0.0, 0.0, 0.0, 1.0)),
        "Bust": ((0.0, 0.5, 1.0), (0.0, 0.0, 0.0, 1.0)),
        "Cube": None,  # out of the cameras' view until the hand brings it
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

[placement]
object = "cube"
targets = {TARGETS}
""")
    port, devtools = free_port(), free_port()
    out = os.path.join(work, "live")
    env = dict(os.environ, XDG_CONFIG_HOME=os.path.join(work, "config"))
    holo = subprocess.Popen(
        [binary, "live", "--config", config, "--placement", "--placement-unregistered",
         "--headset", "webxr", "--listen", f"127.0.0.1:{port}", "--token", TOKEN,
         "--duration", "90", "--no-record", "--out", out,
         "--rerun", "save", os.path.join(work, "placement.rrd")],
        stdout=subprocess.PIPE, stderr=open(os.path.join(work, "live.log"), "w"), text=True,
        env=env)
    said = []
    while not said or "headset link" not in said[-1]:
        line = holo.stdout.readline()
        assert line, f"holospray did not start its link: {said!r}"
        said.append(line.strip())
    chrome = subprocess.Popen(
        ["chromium", "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--window-size=800,600",
         f"--remote-debugging-port={devtools}",
         f"--user-data-dir={os.path.join(work, 'chromium-profile')}", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=open(os.path.join(work, "chromium.log"), "w"))
    shots = {}
    try:
        page = None
        for _ in range(100):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{devtools}/json") as r:
                    pages = [t for t in json.load(r) if t.get("type") == "page"]
                if pages:
                    page = pages[0]["webSocketDebuggerUrl"]
                    break
            except OSError:
                pass
            time.sleep(0.2)
        assert page, "Chromium's DevTools never answered"
        cdp = websocket.create_connection(page, timeout=30, suppress_origin=True)
        ids = iter(range(1, 10**6))

        def call(method, **params):
            i = next(ids)
            cdp.send(json.dumps({"id": i, "method": method, "params": params}))
            while True:
                m = json.loads(cdp.recv())
                if m.get("id") == i:
                    assert "error" not in m, m
                    return m["result"]

        def page_state():
            r = call("Runtime.evaluate", expression="JSON.stringify(window.holospray || {})",
                     returnByValue=True)
            return json.loads(r["result"].get("value") or "{}")

        call("Page.enable")
        call("Page.navigate",
             url=f"http://127.0.0.1:{port}/#token={TOKEN}&pose=" + ",".join(map(str, POSE)))
        number, deadline = 0, time.monotonic() + 80
        while number < TARGETS:
            assert time.monotonic() < deadline, f"the page never showed target {number + 1}"
            state = page_state()
            assert not state.get("closed"), state.get("closed")
            target = state.get("target")
            if not target or target["number"] == number:
                time.sleep(0.05)
                continue
            number = target["number"]
            vrpn.set("Cube", None)  # picked up: out of view until placed (no hold meanwhile)
            assert target["of"] == TARGETS and target["size"] == [0.05, 0.05, 0.05], target
            assert state["registered"] is False, "no walk was made: unregistered"
            # What the wearer is asked to do, in view (it comes with the 2 Hz status).
            for _ in range(40):
                if f"target {number} of {TARGETS}" in page_state().get("prompt", ""):
                    break
                time.sleep(0.05)
            else:
                raise AssertionError(f"the page's prompt never named target {number}: {page_state().get('status')}")
            time.sleep(0.3)  # a few frames drawn with it
            shot = base64.b64decode(call("Page.captureScreenshot", format="png")["data"])
            with open(os.path.join(work, f"target{number}.png"), "wb") as f:
                f.write(shot)
            im = Image.open(io.BytesIO(shot)).convert("RGB")
            w, h = im.size
            hits = [(i % w, i // w) for i, p in enumerate(im.getdata()) if MAGENTA(p)]
            u, v = project(target["p"], w, h)
            assert len(hits) > 100, f"target {number}: {len(hits)} magenta pixels"
            cu = sum(x for x, _ in hits) / len(hits)
            cv = sum(y for _, y in hits) / len(hits)
            shots[number] = (len(hits), (round(cu), round(cv)), (round(u), round(v)))
            assert math.hypot(cu - u, cv - v) < 12, (number, shots[number])
            # The hand: 7 mm off, turned 15 mrad, then still.
            p = [target["p"][i] + OFFSET_M * DIRECTION[i] for i in range(3)]
            s, c = math.sin(TURN_RAD / 2), math.cos(TURN_RAD / 2)
            q = qmul((AXIS[0] * s, AXIS[1] * s, AXIS[2] * s, c), target["q"])
            vrpn.set("Cube", to_z_up(p, q))
        state = page_state()
        print("page:", {k: state.get(k) for k in ("targetsSeen", "posesSent", "seq")})
        assert state["targetsSeen"] == list(range(1, TARGETS + 1)), state["targetsSeen"]
        cdp.close()
    finally:
        chrome.terminate()
        chrome.wait(timeout=20)
    rest = holo.stdout.read()
    holo.wait(timeout=120)
    vrpn.stop = True
    assert holo.returncode == 0, f"holospray exited with {holo.returncode}"
    for n, (count, centre, want) in sorted(shots.items()):
        print(f"target {n}: {count} magenta pixels centred at {centre}, the target projects "
              f"to {want}")
    print(rest)
    assert "placement check done" in rest and "the placement check placed its last" in rest, rest
    with open(os.path.join(out, "placement.csv")) as f:
        rows = list(csv.DictReader(f))
    assert [int(r["target"]) for r in rows] == list(range(1, TARGETS + 1)), rows
    for r in rows:
        pos, ang = float(r["pos_err_mm"]), float(r["ang_err_mrad"])
        assert abs(pos - 7.0) < 0.1 and abs(ang - 15.0) < 0.1, r
        assert r["confirmed_by"] == "hold" and r["calib_pairs"] == "", r
    with open(os.path.join(out, "placement_summary.csv")) as f:
        summary = list(csv.DictReader(f))
    assert len(summary) == 1 and int(summary[0]["n"]) == TARGETS, summary
    assert summary[0]["meets"] == "true", summary
    # The Rerun log, read with Rerun's own tool: the object's box, each target's box, cleared
    # after the last.
    rrd = os.path.join(work, "placement.rrd")
    subprocess.run(["rerun", "rrd", "verify", rrd], check=True, capture_output=True)
    printed = subprocess.run(["rerun", "rrd", "print", rrd], check=True, capture_output=True,
                             text=True).stdout
    chunks = {}
    for line in printed.splitlines():
        m = re.match(r"^Chunk\([^)]*\) with (\d+) rows \([^)]*\) - (\S+) - data columns: \[(.*)\]$", line)
        if m:
            for col in m.group(3).split():
                key = (m.group(2), col)
                chunks[key] = chunks.get(key, 0) + int(m.group(1))
    boxes = {k: n for k, n in chunks.items() if "placement_target" in k[0] or "validation_object" in k[0]}
    print("rerun:", boxes)
    half = [n for (e, c), n in chunks.items() if e.endswith("placement_target") and "Boxes3D:half_sizes" in c]
    clears = [n for (e, c), n in chunks.items() if e.endswith("placement_target") and "Clear" in c]
    statics = [n for (e, c), n in chunks.items() if e.endswith("validation_object") and "Boxes3D:half_sizes" in c]
    assert sum(half) == TARGETS and sum(clears) >= 1 and sum(statics) == 1, boxes
    print(f"placement live: {TARGETS} targets shown in Chromium and placed over VRPN, each "
          f"recorded at {OFFSET_M * 1e3:.0f} mm / {TURN_RAD * 1e3:.0f} mrad: "
          + ", ".join(f"{float(r['pos_err_mm']):.3f} mm {float(r['ang_err_mrad']):.3f} mrad"
                      for r in rows))


if __name__ == "__main__":
    main()
