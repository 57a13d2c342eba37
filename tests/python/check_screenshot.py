#!/usr/bin/env python3
"""Checks a screenshot of the mirror from its pixels: the panels are there (the left panel's
fill with text on it, the plots below), the mannequin (the dry skin's white) and the target
colours (blue: dry target; green: at its dose) in the 3D view.

Usage: check_screenshot.py SHOT.png [--min-target N] [--min-sprayed N]

--min-sprayed: at least N samples of sprayed colours (a target turning green, red where
overdosed) in the 3D view: with a trial started dry, these reach the screen only through the
mirror's partial texture uploads.
The colours are the scheme's (src/domain/colour.rs); the mirror draws the mannequin unlit and
without tonemapping, so they reach the screen as defined.
"""
import sys
from PIL import Image

PANEL_W, PLOTS_H = 330, 190  # plugins/mirror/src/panels.rs (logical px; the scale is 1 here)
WHITE, BLUE, GREEN = (255, 255, 255), (40, 110, 240), (40, 180, 70)
EGUI_PANEL = (27, 27, 27)  # egui's dark theme panel fill

def near(c, ref, tol=8):
    return all(abs(a - b) <= tol for a, b in zip(c, ref))

def main():
    path = sys.argv[1]
    min_target = int(sys.argv[sys.argv.index("--min-target") + 1]) if "--min-target" in sys.argv else 200
    im = Image.open(path).convert("RGB")
    w, h = im.size
    px = im.load()
    problems = []
    if (w, h) != (1280, 720):
        problems.append(f"the window is {w}×{h}, not 1280×720")
    view = [px[x, y] for x in range(PANEL_W, w, 2) for y in range(0, h - PLOTS_H, 2)]
    panel = [px[x, y] for x in range(0, PANEL_W, 2) for y in range(0, h, 2)]
    plots = [px[x, y] for x in range(PANEL_W, w, 2) for y in range(h - PLOTS_H + 4, h, 2)]
    white = sum(near(c, WHITE, 4) for c in view)
    blue = sum(near(c, BLUE) for c in view)
    green = sum(near(c, GREEN) for c in view)
    # The target scale runs blue → green (→ red when overdosed): saturated, little red.
    target = sum(max(c) - min(c) > 60 and c[0] < 100 for c in view)
    sprayed = sum((c[1] > c[0] + 40 and c[1] > c[2] + 20) or (c[0] > 150 and c[1] < 130 and c[2] < 130)
                  for c in view)
    min_sprayed = int(sys.argv[sys.argv.index("--min-sprayed") + 1]) if "--min-sprayed" in sys.argv else 0
    fill = sum(c == EGUI_PANEL for c in panel) / len(panel)
    text = sum(min(c) > 150 for c in panel)
    plot_lines = sum(max(c) - min(c) > 60 for c in plots)  # coloured series lines
    print(f"{path}: 3D view: {white} white, {target} target-coloured ({blue} dry blue, "
          f"{green} green at T), {sprayed} sprayed (samples of 1 in 4 px); "
          f"left panel {fill:.0%} panel fill, {text} text px; plots {plot_lines} coloured px")
    if white < 3000:
        problems.append(f"no mannequin: {white} white samples in the 3D view (want ≥ 3000)")
    if target < min_target:
        problems.append(f"no target colours: {target} samples between blue and green (want ≥ {min_target})")
    if sprayed < min_sprayed:
        problems.append(f"no spray on the mannequin: {sprayed} samples of sprayed colours (want ≥ {min_sprayed})")
    if fill < 0.6 or text < 100:
        problems.append(f"no side panel: {fill:.0%} of it egui's panel fill, {text} text pixels")
    if plot_lines < 50:
        problems.append(f"no plots: {plot_lines} coloured pixels under the view")
    if problems:
        print("\n".join("  " + p for p in problems), file=sys.stderr)
        sys.exit(1)

main()
