#!/usr/bin/env bash
# GPU figures: env agent-steps/s at B in {1024, 8192, 32768} and PPO
# agent-frames/s, all on one CUDA device, the CPU (numba) figure at B = 1024 beside them.
# On a CUDA machine:
#
#   make setup                              # installs the CPU torch: swap in a CUDA build first, e.g.
#   .venv/bin/pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128
#   scripts/gpu_bench.sh [OUT_DIR]          # about 5 minutes; one JSON line per figure in OUT_DIR
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
OUT=${1:-outputs/gpu_bench}
SECONDS_EACH=${SECONDS_EACH:-10}
mkdir -p "$OUT"
"$PY" -c "import torch; assert torch.cuda.is_available(), 'no CUDA device'; print(torch.cuda.get_device_name(0))" \
  | tee "$OUT/device.txt"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader >> "$OUT/device.txt" || true
uptime >> "$OUT/device.txt"

# env throughput: the torch world step, observation and goals on the device (40x40, 4 robots, 8 obstacles)
"$PY" -m vorl_trl.cli.bench --device cpu --batch 1024 --seconds "$SECONDS_EACH" | tail -1 | tee "$OUT/env_cpu_1024.json"
for B in 1024 8192 32768; do
  "$PY" -m vorl_trl.cli.bench --device cuda --batch "$B" --seconds "$SECONDS_EACH" | tail -1 | tee "$OUT/env_cuda_$B.json"
done
# 80x80, 16 robots, 32 obstacles: the larger evaluation setting
"$PY" -m vorl_trl.cli.bench --device cuda --size 80 --robots 16 --dynamic 32 --batch 8192 \
  --seconds "$SECONDS_EACH" | tail -1 | tee "$OUT/env_cuda_80x80_8192.json"

# PPO: conf/train.yaml's distribution (16 worlds x 64 robots) and a wider batch the GPU can use
"$PY" -m vorl_trl.cli.bench --mode train --iterations 6 --set device=cuda --set threads=2 \
  | tail -1 | tee "$OUT/train_cuda_16.json"
"$PY" -m vorl_trl.cli.bench --mode train --iterations 6 --set device=cuda --set threads=2 \
  --set collector.num_envs=128 --set collector.frames_per_batch=524288 --set ppo.minibatch_size=8192 \
  | tail -1 | tee "$OUT/train_cuda_128.json"
echo "figures in $OUT"
