#!/usr/bin/env bash
# The mesh recorder checked against what is known exactly (docs/format.md, "Recording real
# scenes"): record synth_s04 and synth_s05 (the R2R-CE val_unseen scenes) from the GLBs of
# their synthetic scenes, compare each with its bundled capture (`vln bench record`: navmap
# IoU, RGB within 2/255, depth error, nodes per second), then run the oracle agent, ETPNav
# with both stages oracle, and ETPNav with the trained waypoint predictor and the oracle
# planner on val_unseen over both sets of captures (`vln ablate`: SR/SPL of each and the
# paired differences). Everything goes under target/record-check/.
#   bash scripts/record_check.sh            # record, then evaluate
#   KEEP=1 bash scripts/record_check.sh     # reuse recordings already there
set -euo pipefail
cd "$(dirname "$0")/.."
vln=${VLN:-target/release/vln}
out=target/record-check
mkdir -p "$out/scenes"
for s in synth_s04 synth_s05; do
  if [[ -z "${KEEP:-}" || ! -f "$out/$s/$s.r2r-ce.mcap" ]]; then
    "$vln" bench record --plan configs/synth.toml --scene "$s" --reference "episodes/scenes/$s.r2r-ce.mcap" --out "$out/$s"
  fi
  ln -sf "../$s/$s.r2r-ce.mcap" "$out/scenes/"
done
"$vln" episodes validate episodes/r2r-ce/val_unseen.mcap --scenes "$out/scenes"
for agent in oracle etpnav_oracle etpnav_oracle_planner; do
  "$vln" ablate --config "configs/ablate_recorded_$agent.toml" --out "$out/ablations"
done
