"""The seed streams (docs/spec.md section 6): each command's default seed is its stream's, and no
two streams share a seed (world k of a stream is a function of (seed, k): equal seeds share
worlds)."""

from __future__ import annotations

from vorl_trl import seeds
from vorl_trl.cli.probe import ProbeConfig
from vorl_trl.evaluation.config import EvalConfig
from vorl_trl.training.config import TrainConfig
from vorl_trl.training.gate_pretrain import PretrainGateConfig


def test_seed_streams__are_distinct_and_below_evaluation():
    streams = [seeds.TRAIN_SEED, seeds.PRETRAIN_SEED, seeds.TRAIN_EVAL_SEED, seeds.EVAL_SEED, seeds.DEV_SEED]
    assert len(set(streams)) == len(streams)
    assert max(seeds.TRAIN_SEED, seeds.PRETRAIN_SEED, seeds.TRAIN_EVAL_SEED) < seeds.EVAL_SEED


def test_seed_streams__each_command_defaults_to_its_own():
    train = TrainConfig()
    defaults = {
        "train": train.seed, "train eval": train.eval.seed, "pretrain": PretrainGateConfig().seed,
        "eval": EvalConfig().seed, "probe": ProbeConfig().seed,
    }  # fmt: skip
    assert len(set(defaults.values())) == len(defaults), defaults
    assert defaults["eval"] == seeds.EVAL_SEED and defaults["pretrain"] == seeds.PRETRAIN_SEED
