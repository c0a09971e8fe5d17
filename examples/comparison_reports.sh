#!/usr/bin/env bash
# Regenerates the comparison reports in reports/ (about 10 minutes on 2 cores).
# Reports count tracked runs. The pendulum's public grid uses DESIGN.md's thresholds
# as tolerances: holds a settled RMS error <= 1e-2, sines <= 0.05; the ball and beam
# the default (5 % of the reference's range, at least 1e-3).
set -euo pipefail
out=${1:-reports}
common=(--t-final 20 --dt 0.1 --h 0.01)
# Pendulum: DESIGN.md's public grid (holds and sines, seed gains) and a 50 x 50 hold map.
flatinput compare pendulum --reference c --x0 "y0,0,pi/2" \
  --values c=-0.75,-0.25,0.25,0.75 --values y0=-0.8,-0.3,0.2,0.6 --gains 2,6,4 "${common[@]}" \
  --tolerance 0 --tolerance-floor 1e-2 \
  --title "pendulum, public grid: holds" --out "$out/pendulum-holds"
flatinput compare pendulum --reference "A*sin(w*t)" --x0 "0,A*w,pi/2" \
  --tolerance 0 --tolerance-floor 0.05 \
  --values A=0.2,0.4,0.8 --values w=0.3,0.7,1.5 --gains 2,6,4 "${common[@]}" \
  --title "pendulum, public grid: sines" --out "$out/pendulum-sines"
flatinput compare pendulum --reference c --x0 "y0,0,pi/2" \
  --grid c=-0.9:0.9:50 --grid y0=-0.9:0.9:50 --gains 2,6,4 "${common[@]}" \
  --tolerance 0 --tolerance-floor 1e-2 \
  --title "pendulum, 50 x 50 hold map" --out "$out/pendulum-map"
# Ball and beam: the same kinds of cases (no public grid exists for it), poles at -1.
flatinput compare ballbeam --reference c --x0 "r0,0,0,0" \
  --values c=-0.3,-0.1,0.1,0.3 --values r0=-0.4,-0.15,0.05,0.35 --poles=-1,-1,-1,-1 \
  "${common[@]}" --title "ball and beam: holds" --out "$out/ballbeam-holds"
flatinput compare ballbeam --reference "A*sin(w*t)" --x0 "0,A*w,0,0" \
  --values A=0.1,0.2,0.4 --values w=0.3,0.7,1.5 --poles=-1,-1,-1,-1 "${common[@]}" \
  --title "ball and beam: sines" --out "$out/ballbeam-sines"
flatinput compare ballbeam --reference c --x0 "r0,0,0,0" \
  --grid c=-0.5:0.5:50 --grid r0=-0.5:0.5:50 --poles=-1,-1,-1,-1 "${common[@]}" \
  --title "ball and beam, 50 x 50 hold map" --out "$out/ballbeam-map"
