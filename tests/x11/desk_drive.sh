#!/usr/bin/env bash
# Drives the mirror's robot from the desk with real X input (xdotool): the cursor goes onto
# the mannequin's chest and sweeps down it with Space held; the screenshot must show sprayed
# colours (a stripe down the target).
# Run under a display (xvfb-run). Usage: desk_drive.sh HOLOSPRAY_BIN OUT.png
set -u
bin="$1"
shot="$2"
"$bin" mirror --drive desk --no-record --no-headset --screenshot "$shot" --frames 220 &
pid=$!
# The window, once it exists (the search waits for it; bounded if the mirror fails).
w="$(timeout 180 xdotool search --sync --name "holospray mirror" | head -1)"
if [ -z "$w" ]; then
  echo "desk_drive: the mirror's window never appeared" >&2
  kill "$pid" 2>/dev/null
  exit 1
fi
xdotool windowfocus --sync "$w"
# The target on the chest in the default orbit view (the 3D view starts right of the 330 px
# panel); Space held while the cursor sweeps down it, then the hand stays at the bottom.
xdotool mousemove 780 230
sleep 1
xdotool keydown --window "$w" space
for y in $(seq 230 10 320); do
  kill -0 "$pid" 2>/dev/null || break
  xdotool mousemove 780 "$y"
  sleep 4
done
wait "$pid"
rc=$?
xdotool keyup space 2>/dev/null || true
exit "$rc"
