#!/bin/bash
# v22 step 4: the planner prior chosen on 500 fresh worlds (seed 43000), one core per density group.
# (C=candidate_v21/ was removed from the repository once shipped: its frames_5046272.pt and gate_warm_vorl.pt
#  are vorl_trl/assets/rl_policy.pt and gate_warm_vorl.pt byte for byte; in git at befc45c.)
set -u
cd /work/main
R=/work/runs/prior22; mkdir -p $R
export OMP_NUM_THREADS=1
PY=.venv/bin/python
C=docs/dev-notes/2026-12-23/candidate_v21
CK=$C/frames_5046272.pt; G=$C/gate_warm_vorl.pt
run() {  # core D
  args=(--method "A_D$2=executor=astar gate=none" --method "R_D$2=executor=rl gate=none executor.checkpoint=$CK")
  for P in -0.5 0.0 0.5 1.0 1.5; do
    args+=(--method "p${P}_D$2=executor=hybrid gate=warm_static executor.checkpoint=$CK gate.checkpoint=$G gate.prior=$P")
  done
  taskset -c $1 $PY scripts/paired.py --common env.robots=4 runs=500 seed=43000 allocator=coupled env.dynamic_obstacles=$2 \
    "${args[@]}" --json $R/D$2.json > $R/D$2.log 2>&1
}
( run 0 128 ) &
( run 1 32; run 1 64 ) &
wait
echo done > $R/done
