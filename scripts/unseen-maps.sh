#!/usr/bin/env bash
# Write the held-out evaluation set of issue 11: COUNT (default 200) random SIZE x SIZE maps
# (default 32) at COVERAGE (default 0.2) into DIR, from seeds 1000000 .. 1000000 + COUNT - 1.
# Training never draws map seeds this way (the generate block derives its seeds from the run
# seed by hashing, see src/agent/config.rs), so these maps are unseen by every run.
#   scripts/unseen-maps.sh DIR [COUNT] [SIZE] [COVERAGE]
set -euo pipefail
dir=${1:?usage: scripts/unseen-maps.sh DIR [COUNT] [SIZE] [COVERAGE]}
count=${2:-200}
size=${3:-32}
coverage=${4:-0.2}
bin=${GRIDNAV:-target/release/gridnav}
[ -x "$bin" ] || { echo "error: $bin not found: run cargo build --release (or set GRIDNAV)" >&2; exit 2; }
mkdir -p "$dir"
for i in $(seq 0 $((count - 1))); do
  "$bin" maps generate --size "$size" --coverage "$coverage" --seed $((1000000 + i)) --out "$dir/unseen-$i.map" >/dev/null
done
echo "$count maps ${size}x${size} at coverage $coverage in $dir"
