"""A lab without hardware, for the scripts that drive holospray on its live sources: the motion
capture (the VRPN server of check_placement_live.py, its bodies moving), the robot's firmware
(`holospray-robot-emu` on a pseudo-terminal, the trigger held) and the headset's browser (a
WebXR client on the page's WebSocket protocol, sending its head pose at 60 Hz on a clock of its
own). The person: a head walking and turning about three axes, the robot sweeping 30 cm in
front of the chest; the headset sees the head through a frame of its own (`T_HO`), the motion
capture the marker on it (`T_RO` from the optical centre). The motion and the frames are this
file's own, written apart from holospray's simulator.
"""
import json
import math
import subprocess
import threading
import time

import websocket

from check_placement_live import VrpnServer, free_port, qmul, rotate, to_z_up

TOKEN = "ci-lab-token"


# --- rigid motions as (position, quaternion xyzw), Y up (qmul, rotate, to_z_up: check_placement_live's)
def axis_angle(axis, angle):
    s = math.sin(angle / 2)
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2))


def compose(a, b):
    p = rotate(a[1], b[0])
    return ((a[0][0] + p[0], a[0][1] + p[1], a[0][2] + p[2]), qmul(a[1], b[1]))


def inverse(a):
    qi = (-a[1][0], -a[1][1], -a[1][2], a[1][3])
    p = rotate(qi, a[0])
    return ((-p[0], -p[1], -p[2]), qi)


# The headset's world frame in the motion capture's, and the marker on the headset.
T_HO = ((0.35, 0.05, -0.25), axis_angle((0, 1, 0), 0.6))
T_RO = ((0.01, -0.06, 0.07), axis_angle((1, 0, 0), 0.12))


def head(t):
    """The head's optical centre at `t`, mocap frame: walking about, turning, nodding, tilting."""
    p = (0.45 + 0.28 * math.sin(1.05 * t), 1.62 + 0.04 * math.sin(1.9 * t),
         0.85 + 0.22 * math.sin(0.8 * t + 0.3))
    q = qmul(qmul(axis_angle((0, 1, 0), 0.55 * math.sin(1.4 * t)),
                  axis_angle((1, 0, 0), 0.3 * math.sin(2.3 * t + 0.5))),
             axis_angle((0, 0, 1), 0.22 * math.sin(2.8 * t + 1.2)))
    return (p, q)


class Moving(dict):
    """The VRPN server's poses, each a function of the time since the lab started."""

    def __init__(self, t0, bodies):
        super().__init__(bodies)
        self.t0 = t0

    def __getitem__(self, name):
        f = dict.__getitem__(self, name)
        return f(time.monotonic() - self.t0) if callable(f) else f


class Lab:
    """The peers; the VRPN server reports at `rate` Hz, and a third body, the mannequin, at
    `mannequin` (a Z-up pose) when one is given."""

    def __init__(self, emulator_bin, rate=240.0, mannequin=None):
        self.t0 = time.monotonic()
        bodies = {
            # Z up, as the server reports: 30 cm in front of the chest, sweeping across it.
            "Robot": lambda t: ((0.08 * math.sin(2.0 * t), -0.3, 1.2 + 0.06 * math.sin(1.3 * t)),
                                (0.0, 0.0, 0.0, 1.0)),
            "Head": lambda t: to_z_up(*compose(head(t), inverse(T_RO))),
        }
        if mannequin is not None:
            bodies["Mannequin"] = mannequin
        self.mannequin = mannequin is not None
        self.vrpn = VrpnServer({}, rate=rate)
        self.vrpn.poses = Moving(self.t0, bodies)
        self.emu = subprocess.Popen([emulator_bin], stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE, text=True)
        ready = json.loads(self.emu.stdout.readline())
        assert ready["event"] == "ready", ready
        self.robot_port = ready["port"]
        threading.Thread(target=lambda: [None for _ in self.emu.stdout], daemon=True).start()
        self.emu.stdin.write("trigger 1\n")
        self.emu.stdin.flush()
        self.link_port = free_port()
        self.client = None
        self.stop = False

    def restart_vrpn(self, gap_s=1.0):
        """The VRPN server goes down and, `gap_s` later, a new one listens on the same port
        (its clock starting again, as a restarted server's may)."""
        poses, rate, port = self.vrpn.poses, self.vrpn.rate, self.vrpn.port
        self.vrpn.close()
        time.sleep(gap_s)
        self.vrpn = VrpnServer({}, rate=rate, port=port)
        self.vrpn.poses = poses

    def config(self):
        """The `[lab]` of holospray's configuration for these peers."""
        mannequin = """
[[lab.vrpn.bodies]]
body = "mannequin"
tracker = "Mannequin"
""" if self.mannequin else ""
        return f"""
[lab.vrpn]
server = "127.0.0.1:{self.vrpn.port}"
up = "z"

[[lab.vrpn.bodies]]
body = "robot"
tracker = "Robot"

[[lab.vrpn.bodies]]
body = "headset"
tracker = "Head"
{mannequin}
[lab.robot]
port = "{self.robot_port}"
baud = 115200
"""

    def headset(self):
        """The headset's browser joins the link (again, after a restart of holospray)."""
        self.client = threading.Thread(target=self._browse, daemon=True)
        self.client.start()

    def _browse(self):
        for _ in range(100):
            try:
                ws = websocket.create_connection(f"ws://127.0.0.1:{self.link_port}/link",
                                                 timeout=5, suppress_origin=True)
                break
            except OSError:
                time.sleep(0.2)
        else:
            return
        ws.send(json.dumps({"type": "hello", "version": 1, "token": TOKEN}))

        def drain():
            try:
                while True:
                    ws.recv()
            except Exception:
                return

        threading.Thread(target=drain, daemon=True).start()
        k, start = 0, time.monotonic()
        while not self.stop:
            t = time.monotonic() - self.t0
            p, q = compose(inverse(T_HO), head(t))
            try:
                # The browser's own clock: 5000 s ahead of the lab's.
                ws.send(json.dumps({"type": "pose", "t": 5000.0 + t, "p": list(p), "q": list(q)}))
            except Exception:
                return
            k += 1
            wait = start + k / 60.0 - time.monotonic()
            if wait > 0:
                time.sleep(wait)

    def close(self):
        self.stop = True
        self.vrpn.stop = True
        try:
            self.emu.stdin.write("quit\n")
            self.emu.stdin.flush()
        except OSError:
            pass
