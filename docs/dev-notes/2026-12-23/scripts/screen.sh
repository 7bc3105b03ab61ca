#!/bin/bash
# Screen kept checkpoints as VORL-RL (v20b as is; v20c: SEED=38000 R=/work/runs/screen20c LIST="<the 14 frame counts above 34.1M>")
set -u
cd /work/main
R=${R:-/work/runs/screen20}; mkdir -p $R
export OMP_NUM_THREADS=1
CK=/work/runs/rl_policy_v20/checkpoints
LIST=${LIST:-"24051712 25034752 26017792 27000832 28049408 29032448 30015488 31064064 32047104 33030144 34013184"}
screen() {  # core D
  args=()
  for F in $LIST; do args+=(--method "d$2_$F=executor=rl gate=none executor.checkpoint=$CK/frames_$F.pt"); done
  taskset -c $1 .venv/bin/python scripts/paired.py --common env.robots=4 runs=200 seed=${SEED:-36000} allocator=coupled env.dynamic_obstacles=$2 "${args[@]}" --json $R/D$2.json > $R/D$2.log 2>&1
}
( screen 0 32; screen 0 64 ) &
( screen 1 128 ) &
wait
