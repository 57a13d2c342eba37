"""Drives a study session in the mirror's real window with X input (xdotool), to the end of the
first participant, and takes screenshots of the screen (Pillow's ImageGrab of the X display).

Run under a virtual display:
    xvfb-run -a -s "-screen 0 1280x720x24" python3 drive_mirror_study.py HOLOSPRAY_BIN OUT_DIR [SHOTS_DIR] [--kill] [--live]

The script reads where the session is from OUT_DIR/session.json (the session saves it after
every step) and does what the researcher would at each step, with the window's keys: the
participant's id typed into the form, Y for consent and Enter to save; Enter to accept the
walk once solved, to go on from the instruction and break screens, to start each trial; the
TLX's 15 pairs answered with 1 and 2, then Enter. The first scored trial is paused and resumed
with the panel's button, clicked where the panel draws it. Screenshots of the participant form,
the instruction screen, the paused trial, a scored trial under way and the TLX go in SHOTS_DIR
(default OUT_DIR/shots).

With --kill, the mirror is SIGKILLed 2 s into the second mode's second scored trial and started
again with --resume: every file of what was done before must be unchanged (each CSV's earlier
lines: in tlx.csv wherever the mode's name sorts them, in trials.csv without the TLX columns
that the mode's form fills later; the recordings byte for byte), the killed run kept as
interrupted with its row replayed from its cut recording, and its trial run again.

With --live, the session runs on the lab's sources (`mirror --study 1 --live --headset
webxr`): the motion capture from a VRPN server, the robot's firmware emulated on a
pseudo-terminal with its trigger held, and a headset's browser on the page's WebSocket, all
from lab_peers.py (holospray-robot-emu beside HOLOSPRAY_BIN); the walk is the wearer's real
motion, 200 pairs.

Exits non-zero, saying why, when a step does not move on in time, the window
dies, or the files do not hold what the session did.
"""

import csv
import json
import os
import subprocess
import sys
import time

from PIL import ImageGrab, ImageStat

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

BIN, OUT = sys.argv[1], sys.argv[2]
ARGS = [a for a in sys.argv[3:] if not a.startswith("--")]
SHOTS = ARGS[0] if ARGS else os.path.join(OUT, "shots")
os.makedirs(SHOTS, exist_ok=True)
LIVE = "--live" in sys.argv
CONFIG = os.path.join(OUT + "-short.toml")
with open(CONFIG, "w") as f:
    # 3 s trials and a short walk: the session of one participant in a few minutes.
    f.write("[sim]\nmax_duration_s = 3.0\n[calibration]\npairs = %d\n" % (200 if LIVE else 60))
LINK = []
if LIVE:
    import lab_peers

    lab = lab_peers.Lab(os.path.join(os.path.dirname(BIN), "holospray-robot-emu"))
    with open(CONFIG, "a") as f:
        f.write(lab.config())
    LINK = ["--live", "--headset", "webxr", "--listen", f"127.0.0.1:{lab.link_port}",
            "--token", lab_peers.TOKEN]

LOG = open(OUT + "-mirror.log", "w")
mirror = None
WINDOW = None


def start(resume):
    """The mirror on the session (resumed: `--resume`), and its window once it is drawn."""
    global mirror, WINDOW
    args = [BIN, "mirror", "--study", "1", "--seed", "3", "--config", CONFIG, "--out", OUT] + LINK
    mirror = subprocess.Popen(args + (["--resume"] if resume else []), stdout=LOG, stderr=subprocess.STDOUT)
    found = subprocess.run(
        ["timeout", "180", "xdotool", "search", "--sync", "--name", "holospray mirror"],
        capture_output=True,
        text=True,
    )
    if not found.stdout.strip():
        fail("the mirror's window never appeared")
    WINDOW = found.stdout.split()[0]
    xdo("windowfocus", "--sync", WINDOW)
    if LIVE:
        lab.headset()
    # The renderer compiles its pipelines in the first seconds.
    time.sleep(8)


def fail(why):
    print(f"drive_mirror_study: {why}", file=sys.stderr)
    try:
        # What the window showed, for the log's reader.
        ImageGrab.grab(xdisplay=os.environ["DISPLAY"]).save(OUT + "-failed.png")
    except OSError:
        pass
    if LIVE:
        lab.close()
    if mirror is not None and mirror.poll() is None:
        mirror.kill()
    LOG.flush()
    with open(OUT + "-mirror.log") as f:
        sys.stderr.write(f.read()[-4000:])
    sys.exit(1)


def xdo(*args):
    subprocess.run(["xdotool", *args], check=True)


def key(name):
    xdo("key", "--window", WINDOW, name)
    # A frame of the debug build on the software renderer is ~0.15 s: let it see the key.
    time.sleep(0.4)


def shot(name):
    path = os.path.join(SHOTS, name)
    img = ImageGrab.grab(xdisplay=os.environ["DISPLAY"])
    img.save(path)
    spread = max(ImageStat.Stat(img.convert("RGB")).stddev)
    if spread < 10:
        fail(f"{name} is nearly uniform (stddev {spread:.1f}): nothing drawn?")
    print(f"drive_mirror_study: wrote {path}")


def session():
    """The session as last saved (None while the file is being replaced or absent)."""
    try:
        with open(os.path.join(OUT, "session.json")) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def step():
    s = session()
    if s is None:
        return None, None
    if s["cursor"] >= len(s["steps"]):
        return s["cursor"], {"kind": "end", "participant": None}
    return s["cursor"], s["steps"][s["cursor"]]


def running(s):
    return any(a["status"] == "running" for a in s["attempts"])


def snapshot():
    """The files as they stand: each CSV's lines, each recording's bytes."""
    files = {}
    for name in ("trials.csv", "tlx.csv", "participants.csv"):
        with open(os.path.join(OUT, name)) as f:
            lines = f.read().splitlines()
        if name == "trials.csv":
            # A mode's rows gain its TLX once the form is in: compared without those columns.
            keep = [i for i, h in enumerate(lines[0].split(",")) if not h.startswith("tlx_")]
            lines = [",".join(c for i, c in enumerate(l.split(",")) if i in keep) for l in lines]
        files[name] = lines
    for name in os.listdir(os.path.join(OUT, "trials")):
        with open(os.path.join(OUT, "trials", name), "rb") as f:
            files[name] = f.read()
    return files


start(resume=False)
# SIGKILLed here: (the scored trial's plan index, seconds into it); None: not killed.
KILL = (4, 2.0) if "--kill" in sys.argv else None
killed = None

shots = set()
paused_once = False
# Where the panel draws the pause button during participant 1's first scored trial.
PAUSE_AT = (28, 92)
deadline = time.time() + 900
last, since = None, time.time()
while True:
    if mirror.poll() is not None:
        fail(f"the mirror exited ({mirror.returncode}) in the middle of the session")
    if time.time() > deadline:
        fail("the session did not end within 15 minutes")
    cursor, st = step()
    if st is None:
        time.sleep(0.2)
        continue
    if cursor != last:
        last, since = cursor, time.time()
    elif time.time() - since > 120 / (3 if os.environ.get("QUICK_FAIL") else 1):
        fail(f"step {cursor} ({st}) did not move on in 2 minutes")
    kind = st["kind"]
    if kind == "end" or st["participant"] != 0:
        break
    if kind == "participant":
        time.sleep(1)
        shot("participant.png")
        xdo("type", "--window", WINDOW, "--delay", "120", "LAB-1")
        time.sleep(0.5)
        key("Return")  # leaves the id field
        key("y")
        key("Return")
    elif kind == "calibration":
        # Accepted once solved: Enter before then does nothing.
        key("Return")
        time.sleep(0.6)
    elif kind == "instruction":
        if "instruction.png" not in shots:
            time.sleep(1)
            shot("instruction.png")
            shots.add("instruction.png")
        key("Return")
    elif kind in ("practice", "trial"):
        s = session()
        if not running(s):
            key("Return")
            time.sleep(0.5)
            continue
        if kind == "trial" and not paused_once:
            time.sleep(1.0)
            # The panel's pause button, clicked where the panel draws it at the window's
            # fixed 1280x720 layout (the first of the session's controls under the trial's
            # line); the session's record says whether it took.
            xdo("mousemove", "--window", WINDOW, str(PAUSE_AT[0]), str(PAUSE_AT[1]))
            xdo("click", "1")
            time.sleep(1.5)
            now = session()
            if not any(a.get("pauses", 0) > 0 for a in now["attempts"]):
                fail(f"the click at {PAUSE_AT} did not pause the trial")
            shot("paused.png")
            # The same button says resume now.
            xdo("click", "1")
            time.sleep(0.8)
            if session()["attempts"][-1].get("paused_since") is not None:
                fail("the second click did not resume the trial")
            paused_once = True
        if KILL and st.get("plan") == KILL[0] and killed is None:
            time.sleep(KILL[1])
            before = snapshot()
            name = [a for a in session()["attempts"] if a["status"] == "running"][0]["name"]
            before.pop(name + ".mcap", None)
            mirror.kill()
            mirror.wait()
            print(f"drive_mirror_study: killed the mirror (SIGKILL) {KILL[1]} s into {name}")
            killed = (name, before)
            start(resume=True)
            continue
        # The first scored trial of the second mode, well under way.
        if st.get("plan") == 3 and "trial.png" not in shots:
            time.sleep(3.5)
            shot("trial.png")
            shots.add("trial.png")
        time.sleep(0.3)
    elif kind == "tlx":
        if "tlx.png" not in shots:
            time.sleep(1)
        for k in range(15):
            key("1" if k % 3 else "2")
        if "tlx.png" not in shots:
            shot("tlx.png")
            shots.add("tlx.png")
        key("Return")
    elif kind == "break":
        key("Return")
    else:
        fail(f"step {kind} is not one this script knows")

# The first participant is done: close the window (Ctrl-C on the terminal closes it as the
# window's close button does).
mirror.send_signal(2)
try:
    mirror.wait(timeout=60)
except subprocess.TimeoutExpired:
    fail("the mirror did not close within 60 s of Ctrl-C")

if LIVE:
    lab.close()
s = session()
people = s["participants"]
if [p["info"]["id"] for p in people] != ["LAB-1"] or not people[0]["info"]["consent"]:
    fail(f"participants: {people}")
if len(s["forms"]) != 3:
    fail(f"{len(s['forms'])} TLX forms, not 3")
paused = [a for a in s["attempts"] if a.get("pauses", 0) > 0]
if len(paused) != 1 or paused[0]["paused_s"] <= 0:
    fail(f"the paused trial: {paused}")
with open(os.path.join(OUT, "trials.csv")) as f:
    rows = list(csv.DictReader(f))
practice = [r for r in rows if r["practice"] == "true"]
scored = [
    r
    for r in rows
    if r["practice"] == "false" and r["superseded"] == "false" and r["stop_reason"] != "interrupted"
]
if len(practice) != 3 or len(scored) != 9:
    fail(f"trials.csv has {len(practice)} practice and {len(scored)} scored rows, not 3 and 9")
if any(r["tlx_weighted"] == "" for r in scored):
    fail("a scored row has no TLX score")
if any(r["calibration_id"] != "1" for r in rows):
    fail("a row does not say it ran under calibration 1")
drops = None
if LIVE:
    # The walk solved from the wearer's motion, and the trials' bodies tracked throughout: a
    # drop-out is a body without a sample for mocap.max_gap_s (0.1 s) though the VRPN server
    # sends 240 per second (a frame's inputs put at one time and dropped as out of order).
    cal = s["calibrations"]
    if len(cal) != 1 or cal[0]["pairs"] < 180 or cal[0]["residual_mm"] > 1.0:
        fail(f"the walk's calibration: {cal}")
    drops = sum((r or {}).get("mocap_dropouts", 0) for a in s["attempts"] for r in a["results"][:1])
    if drops > 3:
        fail(f"{drops} drop-outs of the tracked bodies over the 12 trials")
recordings = os.listdir(os.path.join(OUT, "trials"))
if len(recordings) != 12 + (1 if killed else 0):
    fail(f"{len(recordings)} recordings")
if killed:
    name, before = killed
    after = snapshot()
    for f, old in before.items():
        new = after.get(f)
        if f == "tlx.csv":
            # Ordered by participant and mode name, not by time: every earlier line is kept.
            same = all(line in new for line in old)
        elif isinstance(old, list):
            same = new[: len(old)] == old
        else:
            same = new == old
        if not same:
            fail(f"{f} changed after the kill and --resume")
    cut = [r for r in rows if r["stop_reason"] == "interrupted"]
    if len(cut) != 1 or float(cut[0]["duration_s"]) <= 0:
        fail(f"the killed run's row: {cut}")
    again = [r for r in scored if r["stop_reason"] != "interrupted" and r["trial"] == cut[0]["trial"]]
    if not again:
        fail("the killed trial was not run again")
    print(
        f"drive_mirror_study: after the kill and --resume, {len(before) - 3} recordings and the "
        f"earlier rows of trials.csv, tlx.csv and participants.csv are byte-identical; {name} "
        f"is kept as interrupted ({float(cut[0]['duration_s']):.2f} s replayed) and ran again"
    )
print(
    f"drive_mirror_study: participant 1 done in the window: {len(practice)} practice and "
    f"{len(scored)} scored trials, 3 TLX forms, one pause of {paused[0]['paused_s']:.1f} s"
)
if LIVE:
    print(
        f"drive_mirror_study: on the lab's sources: the walk solved from {cal[0]['pairs']} pairs "
        f"(residual {cal[0]['residual_mm']:.2f} mm), {drops} drop-outs of the bodies in the trials"
    )
