#!/usr/bin/env bash
# OctoMap side-by-side for the fly0-edge ring-buffer occupancy map.
#
# 1. installs Debian's liboctomap-dev if its headers are missing;
# 2. builds the C++ harness (octomap_insert.cpp, g++ -O2);
# 3. writes two benchmark scans of the same synthetic scene with the Rust
#    example `write_scan`:
#      livox    20 000 Livox-Mid-360-like points (-7°..+52°, non-repetitive);
#      spinning 64 rings × 1024 columns over -16.6°..+16.6° (65 536 points,
#               an Ouster OS1-64; beams with no return are all-zero points);
# 4. times the Rust insert (example `insert_scan_timing`) and OctoMap's
#    OcTree(0.2) on each file, in this one run;
# 5. prints the medians and the ratios.
#
# Usage: bench/octomap/run.sh            (from anywhere)
# Env:   RUST_RUNS (50), OCTOMAP_RUNS (10), POINTS (20000), RINGS (64),
#        COLUMNS (1024), SEED (1), CARGO_TARGET_DIR (default
#        ~/.cache/fly0-target), OUT_DIR.
# The Rust insert is timed with trace_threads = 1 (the default) and 2.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$repo"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fly0-target}"
out="${OUT_DIR:-$CARGO_TARGET_DIR/octomap-bench}"
rust_runs="${RUST_RUNS:-50}"
octomap_runs="${OCTOMAP_RUNS:-10}"
points="${POINTS:-20000}"
rings="${RINGS:-64}"
columns="${COLUMNS:-1024}"
seed="${SEED:-1}"
mkdir -p "$out"

if [ ! -f /usr/include/octomap/octomap.h ]; then
  sudo=""
  if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
  echo "== installing liboctomap-dev"
  $sudo apt-get update -qq && $sudo apt-get install -y liboctomap-dev
fi

echo "== building the OctoMap harness"
g++ -O2 -std=c++17 -o "$out/octomap_insert" bench/octomap/octomap_insert.cpp -loctomap -loctomath

echo "== building the Rust examples"
cargo build --release -q -p fly0-edge --example write_scan --example insert_scan_timing
examples="$CARGO_TARGET_DIR/release/examples"
octomap_version="$(dpkg-query -W -f='${Version}' liboctomap-dev 2>/dev/null || echo '?')"

value() { # value KEY TEXT
  printf '%s\n' "$2" | grep '^RESULT' | tr ' ' '\n' | sed -n "s/^$1=//p"
}

summaries=()
bench() { # bench NAME WRITE_SCAN_ARGS...
  local name="$1"
  shift
  local scan="$out/$name.bin"
  echo "== scan $name"
  "$examples/write_scan" "$scan" "$@"
  echo "== Rust (fly0-edge OccupancyMap::insert_scan), trace_threads = 1"
  local rust1 rust2 octo
  rust1="$("$examples/insert_scan_timing" "$scan" "$rust_runs" 1)"
  echo "$rust1"
  echo "== Rust, trace_threads = 2"
  rust2="$("$examples/insert_scan_timing" "$scan" "$rust_runs" 2)"
  echo "$rust2"
  echo "== OctoMap $octomap_version (OcTree::insertPointCloud)"
  octo="$("$out/octomap_insert" "$scan" "$octomap_runs")"
  echo "$octo"
  summaries+=("$(awk -v name="$name" \
    -v r1f="$(value rust_fresh_median_ms "$rust1")" -v r1s="$(value rust_steady_median_ms "$rust1")" \
    -v r2f="$(value rust_fresh_median_ms "$rust2")" -v r2s="$(value rust_steady_median_ms "$rust2")" \
    -v of="$(value octomap_full_median_ms "$octo")" -v os="$(value octomap_steady_median_ms "$octo")" \
    -v oc="$(value octomap_clipped_median_ms "$octo")" 'BEGIN {
    printf "-- %s (medians in ms; ratio = OctoMap / Rust)\n", name
    printf "%-34s %10s %10s\n", "", "1 thread", "2 threads"
    printf "%-34s %10.3f %10.3f\n", "Rust, fresh map", r1f, r2f
    printf "%-34s %10.3f %10.3f\n", "Rust, steady state", r1s, r2s
    printf "%-34s %10.3f\n", "OctoMap, fresh tree (full rays)", of
    printf "%-34s %10.3f\n", "OctoMap, steady (full rays)", os
    printf "%-34s %10.3f\n", "OctoMap, fresh tree (clipped)", oc
    printf "ratio OctoMap full / Rust fresh      %9.1fx %9.1fx\n", of / r1f, of / r2f
    printf "ratio OctoMap steady / Rust steady   %9.1fx %9.1fx\n", os / r1s, os / r2s
    printf "ratio OctoMap clipped / Rust fresh   %9.1fx %9.1fx\n", oc / r1f, oc / r2f
  }')")
}

bench livox livox "$points" "$seed"
bench spinning spinning "$rings" "$columns" "$seed"

echo "== summary"
printf '%s\n' "${summaries[@]}"
