"""Training: PPO for the reactive policy (`ppo.train`, typed by `config.TrainConfig`), gate
warm-start fitting."""
