#!/usr/bin/env bash
# Run the paper presets (100 runs per setting) into outputs/paper/<preset>/, publish each into
# results/<preset>/ as the results of record (`vorl-results publish`), then regenerate the docs'
# result pages, their plots and the README's headline from results/ (`vorl-results docs`).
#   scripts/paper_results.sh                     # all six, one after the other
#   scripts/paper_results.sh table2 factory      # some of them
#   RUNS=20 EXTRA="device=cuda" scripts/paper_results.sh
#   PUBLISH=0 scripts/paper_results.sh table1    # run only; publish later by hand
# A scaled or selected run (EXTRA="experiment.scale=0.5") is refused by `vorl-results publish`
# unless PUBLISH_FLAGS=--partial. Each run dir also keeps table.md / table.tex, its plots,
# metrics.json and the configs.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
OUT=${OUT:-outputs/paper}
RUNS=${RUNS:-100}
PUBLISH=${PUBLISH:-1}
read -r -a extra <<< "${EXTRA:-}"
read -r -a publish_flags <<< "${PUBLISH_FLAGS:-}"
presets=("$@")
[ ${#presets[@]} -gt 0 ] || presets=(table1 table2 ablation_coupling allocator_scaling factory comm_robustness)

mkdir -p "$OUT"
for name in "${presets[@]}"; do
  start=$(date +%s)
  # a preset dir of an earlier (or killed) run is resumed: its finished settings are kept
  where="hydra.run.dir=$OUT/$name"
  [ -d "$OUT/$name/settings" ] && where="resume=$OUT/$name"
  "$BIN/vorl-eval" "+experiment=$name" "runs=$RUNS" "${extra[@]}" "$where"
  echo "$name: $(( $(date +%s) - start )) s wall" | tee -a "$OUT/timings.txt"
  if [ "$PUBLISH" = 1 ]; then
    "$BIN/vorl-results" publish "$OUT/$name" --preset "$name" "${publish_flags[@]}"
  fi
done

if [ "$PUBLISH" = 1 ]; then
  "$BIN/vorl-results" docs
fi
