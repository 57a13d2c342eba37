"""Checks a holospray Rerun log with Rerun's own tools (`rerun` from rerun-sdk on PyPI):
`rerun rrd verify` accepts it, and `rerun rrd print` shows the expected entities with row
counts that fit the trial's metrics.json. Used by .ci/run.

    python3 tests/python/check_rrd.py TRIAL.rrd metrics.json [--headset [--truth]] [--streamed]
        [--stale]

--headset: the run had a headset (poses, registration, calibration residuals); --truth: and
a simulated one, whose hologram error against the truth is logged (not in a replay).

--stale: the motion capture lost the robot during the trial: the events must say when it went
stale and when it was tracked again, in that order.

--streamed: the log came through a viewer's gRPC server (`rerun --save`), which writes no
footer; it is merged with `rerun rrd merge` (which decodes every chunk) before verifying.
"""
import json
import re
import subprocess
import sys
import tempfile
from collections import defaultdict

path, metrics_path = sys.argv[1], sys.argv[2]
flags = set(sys.argv[3:])
metrics = json.load(open(metrics_path))
config = metrics["config"]


def run(*args):
    r = subprocess.run(["rerun", *args], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"rerun {' '.join(args)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
    return r.stdout


if "--streamed" in flags:
    merged = tempfile.NamedTemporaryFile(suffix=".rrd", delete=False).name
    run("rrd", "merge", path, "-o", merged)
    path = merged
run("rrd", "verify", path)

rows = defaultdict(int)  # (entity, columns) -> rows
stores = []
line_re = re.compile(r"^Chunk\([^)]*\) with (\d+) rows \([^)]*\) - (\S+) - data columns: \[(.*)\]$")
for line in run("rrd", "print", path).splitlines():
    m = line_re.match(line)
    if m:
        rows[(m.group(2), m.group(3))] += int(m.group(1))
    elif line.strip().startswith("Recording,") or line.strip().startswith("Blueprint,"):
        stores.append(line.strip().rstrip(","))
entities = defaultdict(int)
for (e, cols), n in rows.items():
    entities[e] += n


def count(entity, column):
    return sum(n for (e, cols), n in rows.items() if e == entity and column in cols.split())


assert any(s.startswith("Recording") for s in stores) and any(s.startswith("Blueprint") for s in stores), stores
duration = metrics["duration_s"]
rr = config["rerun"]
problems = []


def expect_rate(entity, column, hz):
    n = count(entity, column)
    lo, hi = 0.9 * hz * duration, hz * (duration + 1.5) + 2
    if not lo <= n <= hi:
        problems.append(f"{entity} {column}: {n} rows, expected {lo:.0f}..{hi:.0f} at {hz} Hz over {duration:.1f} s")


for body in ("world/mannequin", "world/robot", "world/robot/nozzle"):
    expect_rate("/" + body, "Transform3D:translation", rr["transforms_hz"])
expect_rate("/world/particles", "Points3D:positions", rr["particles_hz"])
for s in ("score", "coverage", "mse_bbox", "gantry_offset_mm", "valve_open"):
    expect_rate(f"/plots/{s}", "Scalars:scalars", rr["scalars_hz"])
for column in ("Mesh3D:vertex_positions", "Mesh3D:triangle_indices", "Mesh3D:vertex_texcoords"):
    if count("/world/mannequin/mesh", column) != 1:
        problems.append(f"the mannequin mesh's {column} should be logged once (static)")
textures = count("/world/mannequin/mesh", "Mesh3D:albedo_texture_buffer")
if not 3 <= textures <= rr["dose_hz"] * (duration + 1.5) + 2:
    problems.append(f"{textures} dose textures for {duration:.1f} s at {rr['dose_hz']} Hz")
events = count("/events", "TextLog:text")
if events < 3:
    problems.append(f"{events} events (expected at least trial start, stop, finished)")
if count("/world/headset_world/headset/display", "Pinhole:image_from_camera") != 1:
    problems.append("no headset frustum (Pinhole)")
views = sum(1 for e in entities if re.match(r"^/view/[0-9a-f-]+$", e))
if views != 3 or "/viewport" not in entities:
    problems.append(f"the blueprint should have a viewport and 3 views, has {views}")
if "--headset" in flags:
    expect_rate("/world/headset_marker", "Transform3D:translation", rr["transforms_hz"])
    expect_rate("/world/headset_world/headset", "Transform3D:translation", rr["transforms_hz"])
    for s in ("residual_mm", "residual_mrad") + (("error_mm",) if "--truth" in flags else ()):
        if count(f"/plots/calibration/{s}", "Scalars:scalars") < 1:
            problems.append(f"no calibration {s}")
    if count("/world/headset_world", "Transform3D:translation") < 1:
        problems.append("no registered headset world frame")
    events_needed = 5  # start, collecting, solved, stop, finished
    if events < events_needed:
        problems.append(f"{events} events with the headset (expected {events_needed})")

if "--stale" in flags:
    text = run("rrd", "print", "-vvv", path)
    marks = re.findall(r"robot (stale|tracked again) at ([0-9.]+) s", text)
    marks = sorted(((float(t), kind) for kind, t in marks))
    kinds = [k for _, k in marks]
    if "stale" not in kinds or "tracked again" not in kinds:
        problems.append(f"no robot stale / tracked again events: {marks[:6]}")
    elif any(a == b for a, b in zip(kinds, kinds[1:])) or kinds[0] != "stale":
        problems.append(f"stale and tracked-again events out of turn: {marks[:10]}")
    else:
        print(f"rrd: the robot went stale {kinds.count('stale')} times, each followed by "
              f"'tracked again' (first at {marks[0][0]:.2f} s)")

if problems:
    sys.exit("rrd: " + path + ":\n  " + "\n  ".join(problems))
print(f"rrd: {sys.argv[1]}: verified; {len(entities)} entities, {sum(rows.values())} rows; "
      f"/world/robot {count('/world/robot', 'Transform3D:translation')} poses, "
      f"{textures} dose textures, {events} events")
