#!/usr/bin/env bash
# Every test, as CI runs it (`.ci/run` calls this and nothing else): installs what the tests
# need, builds the workspace, runs the Rust tests and then the Python tests. On a fresh machine
# this is the one command; the quick tier for working on the model is `cargo test --workspace`
# (README).
#
# What it installs, each only if missing: a C compiler (the C plugin and the ABI layout checks)
# and a single-node Slurm (tests/slurm.rs), from Debian's packages, which needs root; the Python
# environment of scripts/test-python.sh (target/py-venv, pinned), which also carries the official
# MCAP readers that tests/run_log.rs checks the log with. Without root, a missing package is
# reported and the tests that need it say they were skipped; under CI (CI set) they fail instead,
# so CI makes sure every part ran.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v cc >/dev/null; then
  if [ "$(id -u)" -eq 0 ]; then
    apt-get update -qq && apt-get install -y -qq gcc
  else
    echo "test.sh: a C compiler (cc) is missing and installing it needs root (apt-get install gcc)" >&2
  fi
fi
# Slurm and the Python environment are mostly downloads: they are installed while cargo builds.
mkdir -p target
setup_log="target/test-setup.log"
(
  # Without root it says why and goes on: tests/slurm.rs then says it was skipped (fails in CI).
  scripts/slurm-local.sh install || true
  # The Python environment: the Python tests' and the official MCAP readers, which
  # tests/run_log.rs checks the log with.
  scripts/test-python.sh --setup-only
) > "$setup_log" 2>&1 &
setup=$!
trap 'kill "$setup" 2>/dev/null || true' EXIT

cargo build --workspace
if ! wait "$setup"; then
  cat "$setup_log" >&2
  echo "test.sh: installing what the tests need failed (above; also in $setup_log)" >&2
  exit 1
fi
cat "$setup_log"
export LANEPLAY_PYTHON="$PWD/target/py-venv/bin/python"

# `full`: with the test binaries the quick tier (`cargo test --workspace`) leaves out.
cargo test --workspace --features laneplay-tests/full
scripts/test-python.sh
