#!/usr/bin/env bash
# A wheel of the Python package that stands alone: the extension, and inside the package
# (laneplay/plugins/) the bundled plugins idm, stackelberg and onnx, the onnx plugin's bundled
# models (laneplay/plugins/models/) and laneplay-plugin-host, so an installed wheel runs with no
# clone beside it (docs/python.md, "A wheel that stands alone").
#
#   scripts/build-wheel.sh [--profile release|dev] [--out DIR]    (defaults: release, target/wheels)
#
# Needs maturin on PATH (or $MATURIN). The plugins are built by cargo with the same profile (the
# files laneplay's own build uses, so plugin checksums in logs agree) and staged in
# python/laneplay/plugins/ for maturin, then the stage is removed again, so a clone's
# `pip install ./python` keeps finding the plugins of its own target/ (they are not copies).
set -euo pipefail
cd "$(dirname "$0")/.."
profile=release
out=target/wheels
while [ $# -gt 0 ]; do
  case "$1" in
    --profile) profile="${2:?--profile needs release or dev}"; shift 2 ;;
    --out) out="${2:?--out needs a folder}"; shift 2 ;;
    *) echo "build-wheel.sh: unknown argument $1 (usage: build-wheel.sh [--profile release|dev] [--out DIR])" >&2; exit 2 ;;
  esac
done
case "$profile" in
  release) dir=target/release ;;
  dev) dir=target/debug ;;
  *) echo "build-wheel.sh: --profile is release or dev, not $profile" >&2; exit 2 ;;
esac
maturin="${MATURIN:-maturin}"
command -v "$maturin" >/dev/null || { echo "build-wheel.sh: maturin not found: pip install maturin (python/requirements-test.txt pins it)" >&2; exit 2; }

# The whole workspace, as the README's test command builds it: a build of only the plugins would
# resolve their dependencies' features differently and compile them all again.
cargo build --profile "$profile" --workspace
stage=python/laneplay/plugins
rm -rf "$stage"
trap 'rm -rf "$stage"' EXIT
mkdir -p "$stage/models"
for f in liblaneplay_idm.so liblaneplay_stackelberg.so liblaneplay_onnx.so laneplay-plugin-host; do
  cp "$dir/$f" "$stage/"
done
cp plugins/onnx/models/*.onnx "$stage/models/"
# Only this package's earlier wheels go: --out may be a folder that holds other files.
mkdir -p "$out"
rm -f "$out"/laneplay-*.whl
"$maturin" build --quiet --profile "$profile" --manifest-path python/Cargo.toml -o "$out"
