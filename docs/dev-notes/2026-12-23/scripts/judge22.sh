#!/bin/bash
# v22 step 5: h1 and (b) on 500 fresh worlds (seed 44000); prior 0.0 chosen by step 4, 1.5 beside it for information.
# (C=candidate_v21/ was removed from the repository once shipped: its frames_5046272.pt and gate_warm_vorl.pt
#  are vorl_trl/assets/rl_policy.pt and gate_warm_vorl.pt byte for byte; in git at befc45c.)
set -u
cd /work/main
R=/work/runs/judge22; mkdir -p $R
export OMP_NUM_THREADS=1
PY=.venv/bin/python
C=docs/dev-notes/2026-12-23/candidate_v21
CK=$C/frames_5046272.pt; G=$C/gate_warm_vorl.pt
run() {  # core D hybrid?
  args=(--method "A_D$2=executor=astar gate=none" --method "R_D$2=executor=rl gate=none executor.checkpoint=$CK"
        --method "S_D$2=executor=rl gate=none")
  if [ "$3" = 1 ]; then for P in 0.0 1.5; do
    args+=(--method "p${P}_D$2=executor=hybrid gate=warm_static executor.checkpoint=$CK gate.checkpoint=$G gate.prior=$P")
  done; fi
  taskset -c $1 $PY scripts/paired.py --common env.robots=4 runs=500 seed=44000 allocator=coupled env.dynamic_obstacles=$2 \
    "${args[@]}" --json $R/D$2.json > $R/D$2.log 2>&1
}
( run 0 128 1; run 0 8 0 ) &
( run 1 32 1; run 1 64 1 ) &
wait
echo done > $R/done
