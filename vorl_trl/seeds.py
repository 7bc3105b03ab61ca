"""The seed streams of docs/spec.md section 6, each defined here once.

World k of a stream is a function of (seed, k) alone, so two streams with different seeds never
share a world; each stream numbers its worlds from 0. Evaluation seeds (the final tables) are
disjoint from everything that trains, fits or tunes: those stay below EVAL_SEED.
"""

from __future__ import annotations

TRAIN_SEED = 0  # PPO training worlds (`vorl-train seed=`)
PRETRAIN_SEED = 5_000  # gate fitting (`vorl-pretrain-gate`; the shipped warm gates)
TRAIN_EVAL_SEED = 6_000  # PPO's periodic deterministic evaluation (`vorl-train eval.seed=`)
EVAL_SEED = 10_000  # evaluation, the final tables (`vorl-eval seed=`)
DEV_SEED = 20_000  # design choices and tuning (`vorl-probe`, development runs)
