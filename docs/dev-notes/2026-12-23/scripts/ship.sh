#!/bin/bash
# Every figure that reads the reactive policy, rerun with the shipped policy and its gate (one core each):
# v20c as is (2026-12-23 21:27); v21-5.0M with prior 0.0 as R=/work/runs/ship22 bash ship.sh (23:04).
set -u
cd /work/main
R=${R:-/work/runs/ship20}; mkdir -p $R
export OMP_NUM_THREADS=1
PY=.venv/bin/python; EV=.venv/bin/vorl-eval
(
  s=$(date +%s)
  taskset -c 0 $EV +experiment=table1 'experiment.select=["VORL-A*","VORL-RL","VORL-EXPLORE","map=40x40, 4 robots"]' progress=false hydra.run.dir=$R/table1_40 > $R/table1_40.log 2>&1
  echo "table1_40 $(( $(date +%s) - s ))s" >> $R/walls.txt; s=$(date +%s)
  taskset -c 0 $EV +experiment=table2 progress=false hydra.run.dir=$R/table2 > $R/table2.log 2>&1
  echo "table2 $(( $(date +%s) - s ))s" >> $R/walls.txt; s=$(date +%s)
  taskset -c 0 $PY scripts/paired.py --common env.robots=4 runs=100 seed=10000 env.dynamic_obstacles=128 \
    --method 'A*=executor=astar allocator=coupled gate=none' --method 'RL=executor=rl allocator=coupled gate=none' \
    --method 'Hws=executor=hybrid allocator=coupled gate=warm_static' --ref 'A*' --ref RL --json $R/t2_alone.json > $R/t2_alone.log 2>&1
  echo "t2_alone $(( $(date +%s) - s ))s" >> $R/walls.txt; s=$(date +%s)
  taskset -c 0 $EV +experiment=ablation_coupling progress=false hydra.run.dir=$R/ablation > $R/ablation.log 2>&1
  echo "ablation $(( $(date +%s) - s ))s" >> $R/walls.txt; s=$(date +%s)
  taskset -c 0 $EV +experiment=factory progress=false hydra.run.dir=$R/factory > $R/factory.log 2>&1
  echo "factory $(( $(date +%s) - s ))s" >> $R/walls.txt; s=$(date +%s)
  taskset -c 0 $EV executor=rl allocator=coupled env.dynamic_obstacles=32 runs=100 progress=false hydra.run.dir=$R/rl_accept_eval > $R/rl_accept_eval.log 2>&1
  taskset -c 0 $EV executor=rl allocator=coupled env.dynamic_obstacles=32 runs=100 seed=20000 progress=false hydra.run.dir=$R/rl_accept_dev > $R/rl_accept_dev.log 2>&1
  echo "rl_accept $(( $(date +%s) - s ))s" >> $R/walls.txt
) &
(
  s=$(date +%s)
  taskset -c 1 $EV +experiment=table1 'experiment.select=["VORL-A*","VORL-RL","VORL-EXPLORE","map=80x80, 16 robots"]' progress=false hydra.run.dir=$R/table1_80 > $R/table1_80.log 2>&1
  echo "table1_80 $(( $(date +%s) - s ))s" >> $R/walls.txt; s=$(date +%s)
  for D in 32 64 128; do
    taskset -c 1 $PY scripts/paired.py --common env.robots=4 runs=500 seed=20000 allocator=coupled env.dynamic_obstacles=$D \
      --method 'A*=executor=astar gate=none' --method 'RL=executor=rl gate=none' --method 'Hws=executor=hybrid gate=warm_static' \
      --ref 'A*' --ref RL --json $R/dev_D$D.json > $R/dev_D$D.log 2>&1
  done
  echo "dev_acceptance $(( $(date +%s) - s ))s" >> $R/walls.txt; s=$(date +%s)
  taskset -c 1 $PY scripts/paired.py --common env.robots=4 runs=500 seed=20000 allocator=coupled env.dynamic_obstacles=128 \
    --load $R/dev_D128.json --method 'Hwa=executor=hybrid gate=warm_adapt' --method 'Hcs=executor=hybrid gate=cold_static' \
    --method 'Hca=executor=hybrid gate=cold_adapt' --ref Hws --json $R/adapt_D128.json > $R/adapt_D128.log 2>&1
  echo "adapt $(( $(date +%s) - s ))s" >> $R/walls.txt; s=$(date +%s)
  for D in 64 128; do
    taskset -c 1 $PY scripts/paired.py --common env.robots=4 runs=500 seed=20000 allocator=coupled env.dynamic_obstacles=$D \
      --load $R/dev_D$D.json --method 'Hpaper=executor=hybrid gate=warm_static gate.features=paper' --ref Hws --json $R/paper_D$D.json > $R/paper_D$D.log 2>&1
  done
  echo "paper_gate $(( $(date +%s) - s ))s" >> $R/walls.txt; s=$(date +%s)
  taskset -c 1 $EV +experiment=allocator_scaling 'experiment.select=[coupled]' progress=false hydra.run.dir=$R/alloc_scaling > $R/alloc_scaling.log 2>&1
  echo "alloc_scaling $(( $(date +%s) - s ))s" >> $R/walls.txt
) &
wait
echo done >> $R/walls.txt
