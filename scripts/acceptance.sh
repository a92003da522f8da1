#!/usr/bin/env bash
# The training acceptance matrix (issue 5): every shipped paper map, from its scenario, for
# GRU-DDQN and the mlp DDQN baseline, under each preset, with configs/acceptance-<model>.toml
# (model: mlp, gru = 1 x 32 GRU over n = 4, paper = the paper's 3 x 8 GRU over n = 8; `default`:
# no config file, the bare `gridnav train` defaults).
# Each run is a normal `gridnav train` run folder; finished runs are skipped, so the script can
# be stopped and restarted. Writes OUT/acceptance.md (one row per run) at the end.
#
#   scripts/acceptance.sh OUT [DEVICE]        DEVICE: cpu (default), software, gpu, auto
#   env: MAPS="paper-10x10-10 ...", MODELS="mlp gru" (or paper, default), PRESETS="clearance shortest paper-2d",
#        GRIDNAV=path/to/gridnav (default target/release/gridnav),
#        EXTRA="--iterations 40000" (more `gridnav train` flags, after the config file)
set -euo pipefail
out=${1:?usage: scripts/acceptance.sh OUT_DIR [DEVICE]}
device=${2:-cpu}
bin=${GRIDNAV:-target/release/gridnav}
maps=${MAPS:-"paper-10x10-10 paper-10x10-20 paper-10x10-30 paper-20x20-10 paper-20x20-20 paper-20x20-30"}
models=${MODELS:-"mlp gru"}
presets=${PRESETS:-"clearance shortest paper-2d"}
mkdir -p "$out"
for preset in $presets; do
  for model in $models; do
    for map in $maps; do
      run="$out/$preset-$model-$map-$device"
      [ -f "$run/summary.json" ] && continue
      rm -rf "$run"
      echo "$(date +%T) $preset $model $map ($device)"
      config=(--config "configs/acceptance-$model.toml")
      [ "$model" = default ] && config=()
      "$bin" train "${config[@]}" --preset "$preset" \
        --map "maps/$map.map" --scen "maps/$map.map.scen" --device "$device" --out "$run" ${EXTRA:-} \
        > "$run.log" 2>&1 || echo "  failed: see $run.log"
    done
  done
done
python3 - "$out" > "$out/acceptance.md" <<'PY'
import glob, json, os, sys, tomllib
rows = []
for f in sorted(glob.glob(os.path.join(sys.argv[1], "*", "summary.json"))):
    s = json.load(open(f))
    c = tomllib.load(open(os.path.join(os.path.dirname(f), "config.toml"), "rb"))
    s["net"] = "DDQN (mlp)" if c["model"] == "mlp" else f"GRU-DDQN {c['layers']} x {c['hidden']}, n = {c['window']}"
    rows.append(s)
print("| preset | model | map | device | success | return regret | length ratio | optimal | VI optimum reaches goal | wall s | env steps | updates | stopped early |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
order = {"clearance": 0, "shortest": 1, "paper-2d": 2, "paper-3d": 3}
for s in sorted(rows, key=lambda s: (order.get(s["preset"], 9), s["net"], s["map"], s["device"])):
    regret, ratio = s["return_regret"], s["length_ratio"]
    ratio = float("nan") if ratio is None else ratio  # no success: no length ratio
    regret = 0.0 if abs(regret) < 5e-5 else regret  # -0.0000 from float rounding
    ok = regret <= 0.01 and (s["preset"] != "shortest" or (ratio == ratio and ratio <= 1.01))
    if s["preset"].startswith("paper"):
        ok = "n/a"
    else:
        ok = "**yes**" if ok and s["success_rate"] == 1.0 else "no"
    name = os.path.basename(s["map"]).removesuffix(".map")
    model = s["net"]
    print(f"| {s['preset']} | {model} | {name} | {s['device']} | {s['success_rate']:.0f} | {regret:.4f} | "
          f"{'-' if ratio != ratio else f'{ratio:.3f}'} | {ok} | {'yes' if s['optimum_reaches_goal'] else 'no'} | {s['wall_s']:.1f} | {s['env_steps']} | {s['updates']} | {str(s['stopped_early']).lower()} |")
PY
cat "$out/acceptance.md"
