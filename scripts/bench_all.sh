#!/usr/bin/env bash
# One sitting of the README's performance figures, each beside its reference, in this order:
#   1. env throughput (vorl-bench, B = 1024, 40x40/4/8, defaults) beside POGEMA's random-action env
#   2. whole evaluations (scripts/bench_eval.py, 40x40/4 and 80x80/16) beside POGEMA's BatchAStarAgent
#   3. PPO training throughput (vorl-bench --mode train --set threads=2)
# and one summary line each at the end (with the load average before and after).
#
#   scripts/bench_all.sh /path/to/pogema_venv/bin/python [SECONDS]
#
# Run it on a quiet machine: every figure is wall-clock. The full JSON of each part goes to
# $OUT (default: a new temporary directory).
set -euo pipefail
POGEMA=${1:?usage: scripts/bench_all.sh POGEMA_PYTHON [SECONDS]}
SECONDS_EACH=${2:-10}
BIN=${BIN:-$(dirname "$0")/../.venv/bin}
OUT=${OUT:-$(mktemp -d -t bench_all_XXXX)}
load() { cut -d' ' -f1-3 /proc/loadavg; }

echo "bench_all: $(date -u +%FT%TZ) $(nproc) cores, load $(load), results in $OUT"
L0=$(load)
"$BIN/vorl-bench" --seconds "$SECONDS_EACH" --pogema-python "$POGEMA" | tee "$OUT/env.jsonl"
L1=$(load)
"$BIN/python" "$(dirname "$0")/bench_eval.py" --pogema-python "$POGEMA" --seconds "$((SECONDS_EACH * 2))" \
    | tee "$OUT/eval.jsonl"
L2=$(load)
"$BIN/vorl-bench" --mode train --iterations 6 --set threads=2 | tee "$OUT/train.jsonl"
L3=$(load)

"$BIN/python" - "$OUT" "$L0" "$L1" "$L2" "$L3" <<'EOF'
import json, sys
out, loads = sys.argv[1], sys.argv[2:]
last = lambda name: json.loads(open(f"{out}/{name}.jsonl").read().strip().splitlines()[-1])
env = last("env")
print(f"SUMMARY env   vorl-bench B={env['batch']} {env['size']}x{env['size']}/{env['robots']}/{env['dynamic']}: "
      f"{env['agent_steps_per_s']:,.0f} agent-steps/s, POGEMA {env['pogema_agent_steps_per_s']:,.0f}, "
      f"{env['speedup_vs_pogema']}x (load {loads[0]} -> {loads[1]})")
ev = last("eval")["results"]
refs = {r["size"]: r for r in ev if r.get("pipeline", "").startswith("pogema")}
parts = [f"{r['size']}:{r['pipeline']} {r['agent_steps_per_s']:,.0f} ({r.get('x_pogema_astar', '?')}x)"
         for r in ev if not r.get("pipeline", "").startswith("pogema")]
print("SUMMARY eval  agent-steps/s vs POGEMA A* "
      + ", ".join(f"{s}: {refs[s]['agent_steps_per_s']:,.0f}" for s in sorted(refs))
      + " | " + ", ".join(parts) + f" (load {loads[1]} -> {loads[2]})")
tr = last("train")
print(f"SUMMARY train vorl-bench --mode train threads=2: {tr['agent_frames_per_s']:,.0f} agent-frames/s "
      f"(collect {tr['collect_frames_per_s']:,.0f}/s, update {tr['update_frames_per_s']:,.0f}/s) "
      f"(load {loads[2]} -> {loads[3]})")
EOF
