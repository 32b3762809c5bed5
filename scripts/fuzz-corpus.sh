#!/usr/bin/env bash
# Seed the cargo-fuzz corpus (fuzz/corpus/TARGET, not committed) from the bundled files: every
# scenario and sweep file, the golden logs, the bundled OpenDRIVE roads. The shard target starts from nothing: libFuzzer
# finds the JSON shape from the sweep files' text.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p fuzz/corpus/scenario fuzz/corpus/sweep_file fuzz/corpus/log fuzz/corpus/shard fuzz/corpus/opendrive
for f in scenarios/*.toml scenarios/paper/*.toml; do
  cp "$f" "fuzz/corpus/scenario/$(basename "$f")"
  cp "$f" "fuzz/corpus/sweep_file/$(basename "$f")"
done
cp tests/golden/*.mcap fuzz/corpus/log/
cp scenarios/roads/opendrive/*.xodr fuzz/corpus/opendrive/
echo "seeded fuzz/corpus from scenarios/, scenarios/roads/opendrive/ and tests/golden/"
