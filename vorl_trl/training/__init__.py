"""Training: PPO for the reactive policy (`ppo.train`, typed by `config.TrainConfig`), gate
warm-start fitting, and the training reward shaping as a TorchRL transform
(`ExplorationShaping`, usable on any `vorl_trl.env.make_env` env), and the action mask for
wrapped or batched envs (`FeasibleActionMask`). Imported on first use."""

from __future__ import annotations

from vorl_trl.lazy import lazy_exports

_EXPORTS = {
    "ExplorationShaping": "vorl_trl.training.transforms",
    "FeasibleActionMask": "vorl_trl.training.transforms",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
