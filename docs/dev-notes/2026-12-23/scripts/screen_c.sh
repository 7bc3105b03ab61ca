#!/bin/bash
set -u
cd /work/main
R=/work/runs/screen20c; mkdir -p $R
export OMP_NUM_THREADS=1
CK=/work/runs/rl_policy_v20/checkpoints
LIST=$(ls $CK | sed -n "s/frames_\([0-9]*\).pt/\1/p" | awk "\$1 > 34100000" | sort -n | tr "\n" " ")
screen() {  # core D
  args=()
  for F in $LIST; do args+=(--method "d$2_$F=executor=rl gate=none executor.checkpoint=$CK/frames_$F.pt"); done
  taskset -c $1 .venv/bin/python scripts/paired.py --common env.robots=4 runs=200 seed=38000 allocator=coupled env.dynamic_obstacles=$2 "${args[@]}" --json $R/D$2.json > $R/D$2.log 2>&1
}
( screen 0 32; screen 0 64 ) &
( screen 1 128 ) &
wait
