"""Training: PPO for the reactive policy (`ppo.train`, typed by `config.TrainConfig`), gate
warm-start fitting, and the training reward shaping as a TorchRL transform
(`ExplorationShaping`, usable on any `vorl_trl.env.make_env` env), and the action mask for
wrapped or batched envs (`FeasibleActionMask`)."""

from vorl_trl.training.transforms import ExplorationShaping, FeasibleActionMask

__all__ = ["ExplorationShaping", "FeasibleActionMask"]
