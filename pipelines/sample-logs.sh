#!/usr/bin/env bash
# Regenerate every sample log in sample_logs/ (logs, truth files, target presets, pictures).
# Usage: pipelines/sample-logs.sh [OUT_DIR]    (FG_AIRCRAFT: the FlightGear AI/Aircraft folder)
# The meshes come from the `val` split of pipelines/flightgear_aircraft.json; they are read, never
# copied into the repository. Same commands + same seeds -> byte-identical .mcap files.
set -euo pipefail
FG="${FG_AIRCRAFT:-/work/data/fg/usr/share/games/flightgear/AI/Aircraft}"
OUT="${1:-sample_logs}"
mkdir -p "$OUT"

# 1. side pass along the port side of an F-16 (the seed's case: about one side measured)
hfrecon simulate "$FG/f16/Models/f-16_lowpoly.ac" --out "$OUT/side_pass.mcap" --force \
  --trajectory side-pass --length 15 --standoff 9 --altitude 4 --speed 0.8 --pass-length 40 \
  --sonar-tilt-deg 20 --sonar-yaw-deg -70 --beams 256 --elevation-samples 6 \
  --seabed-size 80 --seed 0

# 2. orbit around a Cessna 172 lying slightly rolled and buried, heading 30 deg (multi-view)
hfrecon simulate "$FG/c172/Models/c172p.ac" --out "$OUT/orbit.mcap" --force \
  --trajectory orbit --length 8.3 --radius 10 --altitude 4 --speed 1.0 \
  --sonar-tilt-deg 20 --sonar-yaw-deg 90 --beams 160 --elevation-samples 6 \
  --target-yaw-deg 30 --target-roll-deg 4 --burial 0.2 --seabed-size 80 --seed 1

# 3. tiny: a few frames past a DR400, for unit tests (< 1 MB)
hfrecon simulate "$FG/DR400/Models/dr400.ac" --out "$OUT/tiny.mcap" --force \
  --trajectory side-pass --length 7 --standoff 6 --altitude 3 --speed 1.0 --pass-length 6 \
  --sonar-tilt-deg 20 --sonar-yaw-deg -75 --beams 64 --elevation-samples 4 \
  --seabed-size 40 --seabed-resolution 2 --surface-density 20 --seed 2

for log in side_pass orbit tiny; do
  python3 -m hfrecon.sim.picture "$OUT/$log.mcap" "$OUT/$log.png"
done
