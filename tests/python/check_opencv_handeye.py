"""holospray's calibration against OpenCV's robot-world/hand-eye calibration, a real peer.

Reads DIR/walks.json from `holospray calibrate --walks N --out DIR` (walks of holospray's second,
independent generator) and, for each walk, solves the walk's pairs at the true clock offset (the
clocks in sync) with `cv2.calibrateRobotWorldHandEye` (Shah's method). Both answers are scored
here with the same hologram error (the mean distance over the same 5 x 3 x 5 grid of the working
box). Asserts, on every walk, holospray's clock offset within 2 ms of the truth (and no fallback
to the clocks as known) and a hologram error no worse than OpenCV's with the clocks in sync plus
0.5 mm, and over the walks a median hologram error below OpenCV's.

The loop T_ho . P_h = P_r . T_ro is OpenCV's A X = Z B with A = P_h^-1 (world to camera: the
headset world into the optical centre), B = P_r^-1 (base to gripper: mocap into the marker),
X = T_ho^-1 (base to world) and Z = T_ro^-1 (gripper to camera).
"""

import csv
import json
import pathlib
import sys

import cv2
import numpy as np


def pose(row, k):
    p = np.array([float(v) for v in row[k : k + 3]])
    x, y, z, w = (float(v) for v in row[k + 3 : k + 7])
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, p
    return m


def hologram_error_mm(est, truth):
    d = truth @ np.linalg.inv(est)
    total = 0.0
    for i in range(5):
        for j in range(3):
            for k in range(5):
                p = np.array([-0.7 + 0.5 * i, 1.15 + 0.5 * j, -1.2 + 0.5 * k, 1.0])
                total += np.linalg.norm((d @ p - p)[:3])
    return 1000.0 * total / 75.0


def opencv_t_ho(pairs_csv):
    a_r, a_t, b_r, b_t = [], [], [], []
    with open(pairs_csv) as f:
        for row in list(csv.reader(f))[1:]:
            p_h, p_r = pose(row, 1), pose(row, 8)
            a, b = np.linalg.inv(p_h), np.linalg.inv(p_r)
            a_r.append(a[:3, :3])
            a_t.append(a[:3, 3].reshape(3, 1))
            b_r.append(b[:3, :3])
            b_t.append(b[:3, 3].reshape(3, 1))
    r_x, t_x, _r_z, _t_z = cv2.calibrateRobotWorldHandEye(
        a_r, a_t, b_r, b_t, method=cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH
    )
    x = np.eye(4)
    x[:3, :3], x[:3, 3] = r_x, t_x.ravel()
    return np.linalg.inv(x), len(a_r)


def main():
    out = pathlib.Path(sys.argv[1])
    walks = json.load(open(out / "walks.json"))
    failures, behind, ours_all, theirs_all = [], [], [], []
    print(f"{'walk':<12} {'motion':<12} {'Hz':>3} {'offset':>7} {'found':>7}  holospray mm  OpenCV Shah mm (in sync)")
    for w in walks:
        truth = np.array(w["true_t_ho"])
        ours = hologram_error_mm(np.array(w["t_ho"]), truth)
        t_ho_cv, n = opencv_t_ho(out / w["true_pairs_csv"])
        theirs = hologram_error_mm(t_ho_cv, truth)
        ours_all.append(ours)
        theirs_all.append(theirs)
        # With `--walks N --lab` the mocap's stamps are late by this on average: the offset to find.
        truth = w["true_offset_s"] + w.get("mocap_stamp_late_mean_s", 0.0)
        off_err = abs(w["clock_offset_s"] - truth)
        print(
            f"{w['name']:<12} {w['motion']:<12} {w['headset_hz']:>3.0f} {truth*1e3:>+7.1f} "
            f"{w['clock_offset_s']*1e3:>+7.2f}  {ours:>12.2f}  {theirs:>8.2f} ({n} pairs)"
        )
        if abs(ours - w["error_mm"]) > 1e-6:
            failures.append(f"{w['name']}: this script's error {ours} differs from holospray's {w['error_mm']}")
        if w["clock_note"] is not None or off_err > 0.002:
            failures.append(f"{w['name']}: offset {w['clock_offset_s']*1e3:+.2f} ms, truth {truth*1e3:+.1f} ({w['clock_note']})")
        if ours > theirs + 0.5:
            behind.append(f"{w['name']} ({w['motion']}): holospray {ours:.2f} mm, OpenCV Shah {theirs:.2f} mm")
    print(
        f"{len(walks)} walks: holospray median {np.median(ours_all):.2f} mm (worst {max(ours_all):.2f}), "
        f"OpenCV Shah with the clocks in sync median {np.median(theirs_all):.2f} mm (worst {max(theirs_all):.2f}); "
        f"holospray better on {sum(o < t for o, t in zip(ours_all, theirs_all))}"
    )
    for b in behind:
        failures.append(f"worse than OpenCV Shah + 0.5 mm: {b}")
    if np.median(ours_all) >= np.median(theirs_all):
        failures.append("holospray's median hologram error is not below OpenCV Shah's")
    if failures:
        print("\n".join(failures), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
