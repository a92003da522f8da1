#!/usr/bin/env bash
# The network update of the paper net at B = 4096 against the PyTorch CPU peer, in alternating
# rounds on this machine (peer, then `gridnav bench nn`): the same-run ratio that the WGSL
# targets (docs/BENCHMARKS.md) are stated in. On the 2-core VMs a rate can change by 1.5-2x
# within minutes, so a single pair says little; this prints every round and the median.
#
#   scripts/peer-ratio.sh [ROUNDS] [DEVICE]     (defaults: 3 rounds, software)
#
# PEERS: the peers folder (default ../shared/peers); PEERS_VENV: where its setup.sh made the
# venv (default /tmp/peers: `PEERS_VENV=/tmp/peers bash ../shared/peers/setup.sh`).
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
device=${2:-software}
peers=$(realpath -m "${PEERS:-../shared/peers}")
python=${PEERS_VENV:-/tmp/peers}/venv/bin/python
[[ "$rounds" =~ ^[1-9][0-9]*$ ]] || { echo "peer-ratio: ROUNDS must be a positive integer, got '$rounds'" >&2; exit 2; }
[ -f "$peers/torch_gru_ddqn.py" ] || { echo "peer-ratio: no torch_gru_ddqn.py in $peers (set PEERS)" >&2; exit 1; }
[ -x "$python" ] || { echo "peer-ratio: no venv at $python; make it with: PEERS_VENV=${PEERS_VENV:-/tmp/peers} bash $peers/setup.sh" >&2; exit 1; }
cargo build --release --quiet
gridnav=$PWD/target/release/gridnav
lscpu | sed -n 's/^Model name: *//p'
# the rounds, kept for the summary (a tee to /dev/stderr truncates a log that holds both streams)
rows=$(mktemp)
trap 'rm -f "$rows"' EXIT
echo "round peer_samples_per_s gridnav_${device}_samples_per_s ratio"
for i in $(seq "$rounds"); do
    peer=$(cd "$peers" && "$python" torch_gru_ddqn.py --cfg paper --seq 8 --batch 4096 --repeats 5 --threads 2 |
        python3 -c 'import sys, json
for l in sys.stdin:
    d = json.loads(l)
    if d.get("kind") == "train": print(round(d["samples_per_s"]))')
    ours=$("$gridnav" bench nn --device "$device" --quick --json |
        python3 -c 'import sys, json
for l in sys.stdin:
    d = json.loads(l)
    if d.get("net") == "paper" and d.get("B") == 4096: print(round(d["samples_per_s"]))')
    [ -n "$peer" ] && [ -n "$ours" ] || { echo "peer-ratio: round $i gave no rate (peer '$peer', gridnav '$ours')" >&2; exit 1; }
    echo "$i $peer $ours $(python3 -c "print(f'{$ours / $peer:.2f}')")"
done | tee "$rows"
python3 - "$rows" <<'PY'
import sys, statistics
rows = [l.split() for l in open(sys.argv[1]) if l[0].isdigit()]
r = sorted(float(x[3]) for x in rows)
print(f"ratio median {statistics.median(r):.2f}, range {r[0]:.2f}-{r[-1]:.2f} over {len(r)} rounds")
PY
