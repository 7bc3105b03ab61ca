#!/bin/bash
# A candidate policy by the ship rule (issue11-v20-rules.md), one core each. Run as
#   CK=<frames_F.pt> bash judge.sh                               (v20: seed 35000)
#   CK=<frames_41025536.pt> SEED=39000 R=/work/runs/judge20c bash judge.sh   (v20c)
set -u
cd /work/main
CK=${CK:-/work/runs/rl_policy_v20/checkpoints/frames_34013184.pt}
R=${R:-/work/runs/judge20}; mkdir -p $R
export OMP_NUM_THREADS=1
PY=.venv/bin/python
C="env.robots=4 runs=500 seed=${SEED:-35000} allocator=coupled"
(
  taskset -c 0 .venv/bin/vorl-eval executor=rl allocator=coupled env.size=40 env.robots=4 env.dynamic_obstacles=32 runs=100 seed=20000 executor.checkpoint=$CK progress=false hydra.run.dir=$R/accept > $R/accept.log 2>&1
  taskset -c 0 .venv/bin/vorl-probe env=train worlds=6 batches=8 every=8 'dynamic_obstacles=[32,128,256,448]' seed=5000 fit=vorl checkpoint=$CK hydra.run.dir=$R/probe_fit > $R/probe_fit.log 2>&1
  for D in 32 64 128; do
    taskset -c 0 $PY scripts/paired.py --common $C env.dynamic_obstacles=$D \
      --method "H0=executor=hybrid gate=warm_static executor.checkpoint=$CK gate.checkpoint=$R/probe_fit/gate_warm_vorl.pt" \
      --json $R/h_D$D.json > $R/h_D$D.log 2>&1
  done
) &
(
  for D in 32 64 128; do
    taskset -c 1 $PY scripts/paired.py --common $C env.dynamic_obstacles=$D \
      --method "A1=executor=astar gate=none" --method "R1=executor=rl gate=none executor.checkpoint=$CK" \
      --json $R/ar_D$D.json > $R/ar_D$D.log 2>&1
  done
  taskset -c 1 .venv/bin/vorl-probe env.dynamic_obstacles=64 worlds=150 checkpoint=$CK hydra.run.dir=$R/probe_D64 > $R/probe_D64.log 2>&1
  taskset -c 1 .venv/bin/vorl-probe env.dynamic_obstacles=128 worlds=100 checkpoint=$CK hydra.run.dir=$R/probe_D128 > $R/probe_D128.log 2>&1
) &
wait
for D in 32 64 128; do
  echo "== D=$D"; $PY scripts/paired.py --load $R/ar_D$D.json --load $R/h_D$D.json --ref A1 --ref R1 --json $R/pair_D$D.json
done
grep -h "success_rate\|SR" $R/accept.log | tail -3
