#!/usr/bin/env bash
# OctoMap side-by-side for the fly0-edge ring-buffer occupancy map.
#
# 1. installs Debian's liboctomap-dev if its headers are missing;
# 2. builds the C++ harness (octomap_insert.cpp, g++ -O2);
# 3. writes the benchmark scan (20 000 Livox-Mid-360-like points of a fixed
#    synthetic scene) with the Rust example `write_scan`;
# 4. times the Rust insert (example `insert_scan_timing`) and OctoMap's
#    OcTree(0.2).insertPointCloud on that same file;
# 5. prints both medians and the ratios.
#
# Usage: bench/octomap/run.sh            (from anywhere)
# Env:   RUST_RUNS (50), OCTOMAP_RUNS (10), POINTS (20000), SEED (1),
#        CARGO_TARGET_DIR (default ~/.cache/fly0-target), OUT_DIR.
# The Rust insert is timed with trace_threads = 1 (the default) and 2.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$repo"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fly0-target}"
out="${OUT_DIR:-$CARGO_TARGET_DIR/octomap-bench}"
rust_runs="${RUST_RUNS:-50}"
octomap_runs="${OCTOMAP_RUNS:-10}"
points="${POINTS:-20000}"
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

echo "== writing the scan"
cargo run --release -q -p fly0-edge --example write_scan -- "$out/scan.bin" "$points" "$seed"

echo "== Rust (fly0-edge OccupancyMap::insert_scan), trace_threads = 1"
rust1="$(cargo run --release -q -p fly0-edge --example insert_scan_timing -- "$out/scan.bin" "$rust_runs" 1)"
echo "$rust1"
echo "== Rust, trace_threads = 2"
rust2="$(cargo run --release -q -p fly0-edge --example insert_scan_timing -- "$out/scan.bin" "$rust_runs" 2)"
echo "$rust2"

echo "== OctoMap $(dpkg-query -W -f='${Version}' liboctomap-dev 2>/dev/null || echo '?') (OcTree::insertPointCloud)"
octomap_out="$("$out/octomap_insert" "$out/scan.bin" "$octomap_runs")"
echo "$octomap_out"

value() { # value KEY TEXT
  printf '%s\n' "$2" | grep '^RESULT' | tr ' ' '\n' | sed -n "s/^$1=//p"
}
r1f="$(value rust_fresh_median_ms "$rust1")"
r1s="$(value rust_steady_median_ms "$rust1")"
r2f="$(value rust_fresh_median_ms "$rust2")"
r2s="$(value rust_steady_median_ms "$rust2")"
of="$(value octomap_full_median_ms "$octomap_out")"
os="$(value octomap_steady_median_ms "$octomap_out")"
oc="$(value octomap_clipped_median_ms "$octomap_out")"

echo "== summary (medians in ms; ratio = OctoMap / Rust)"
awk -v r1f="$r1f" -v r1s="$r1s" -v r2f="$r2f" -v r2s="$r2s" -v of="$of" -v os="$os" -v oc="$oc" 'BEGIN {
  printf "%-34s %10s %10s\n", "", "1 thread", "2 threads"
  printf "%-34s %10.3f %10.3f\n", "Rust, fresh map", r1f, r2f
  printf "%-34s %10.3f %10.3f\n", "Rust, steady state", r1s, r2s
  printf "%-34s %10.3f\n", "OctoMap, fresh tree (full rays)", of
  printf "%-34s %10.3f\n", "OctoMap, steady (full rays)", os
  printf "%-34s %10.3f\n", "OctoMap, fresh tree (clipped)", oc
  printf "ratio OctoMap full / Rust fresh      %9.1fx %9.1fx\n", of / r1f, of / r2f
  printf "ratio OctoMap steady / Rust steady   %9.1fx %9.1fx\n", os / r1s, os / r2s
  printf "ratio OctoMap clipped / Rust fresh   %9.1fx %9.1fx\n", oc / r1f, oc / r2f
}'
