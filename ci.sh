#!/usr/bin/env bash
# Fly0's test command: installs what the tests need, then checks formatting,
# lints with warnings as errors, and runs every test. CI (.ci/run) calls exactly
# this script; run it yourself before you push.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"

export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fly0-target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"

step() { printf '\n== %s\n' "$*"; }

step "tools"
if ! cargo nextest --version >/dev/null 2>&1; then
  cargo install cargo-nextest --locked
fi
for component in rustfmt clippy; do
  if ! cargo "${component/rustfmt/fmt}" --version >/dev/null 2>&1; then
    rustup component add "$component"
  fi
done

# zenohd, the router of the replica test (cloud/tests/zenohd_replicas.rs),
# from crates.io at the zenoh version of Cargo.lock, TCP and TLS transports; cargo
# skips the build when that version is installed already.
export FLY0_TOOLS="${FLY0_TOOLS:-$HOME/.cache/fly0-tools}"
zenoh_version="$(awk '/^name = "zenoh"$/ { getline; gsub(/[^0-9.]/, ""); print }' Cargo.lock)"
cargo install zenohd --version "=$zenoh_version" --locked --quiet \
  --no-default-features --features zenoh/transport_tcp,zenoh/transport_tls --root "$FLY0_TOOLS"
export FLY0_ZENOHD="$FLY0_TOOLS/bin/zenohd"

# systemd-analyze, which checks deploy/fly0-edge.service (edge/tests/systemd_unit.rs).
if ! command -v systemd-analyze >/dev/null 2>&1; then
  apt-get update -qq && apt-get install -y -qq --no-install-recommends systemd
fi

# Python clients for the cross-language tests, in a venv outside the clone.
export FLY0_VENV="${FLY0_VENV:-$HOME/.cache/fly0-venv}"
if [[ ! -x "$FLY0_VENV/bin/python" ]]; then
  python3 -m venv "$FLY0_VENV"
fi
"$FLY0_VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r tools/python-requirements.txt
export FLY0_PYTHON="$FLY0_VENV/bin/python"

# Property tests draw their cases from one fixed seed, so that a run is
# reproducible; set PROPTEST_RNG_SEED to another integer to explore other cases
# (a failing case is saved under proptest-regressions/ and replayed always).
export PROPTEST_RNG_SEED="${PROPTEST_RNG_SEED:-20261221}"

step "format"
cargo fmt --all -- --check

step "clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "edge core without I/O"
# The sans-I/O core and flight loop build without the service feature, and
# then pull in no async runtime, no zenoh, no CLI parser, no serial driver.
cargo check -p fly0-edge --no-default-features --locked
io_deps="$(cargo tree -p fly0-edge --no-default-features -e normal --prefix none --locked \
  | awk '{print $1}' | grep -E '^(zenoh|tokio|clap|serialport|tracing-subscriber|anyhow)$' | sort -u || true)"
if [[ -n "$io_deps" ]]; then
  echo "fly0-edge --no-default-features depends on I/O crates: $io_deps" >&2
  exit 1
fi

step "tests"
cargo nextest run --workspace --locked --no-fail-fast
cargo test --workspace --doc --locked
