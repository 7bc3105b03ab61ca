"""PPO trainer on a tiny config: one iteration, checkpoints, resume, env wrappers."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from vorl_trl.env import EnvConfig, ExplorationEnv
from vorl_trl.errors import ConfigError
from vorl_trl.execution.policy import EpomPolicy, PolicyConfig, load_policy
from vorl_trl.training import ExplorationShaping
from vorl_trl.training.config import (
    CollectorConfig,
    LoggerConfig,
    PPOConfig,
    TrainConfig,
    TrainEvalConfig,
)
from vorl_trl.training.envs import make_train_env
from vorl_trl.training.ppo import _better, load_checkpoint, train

# the 7x7 window (R_obs = R_s = 3) and small convolutions these tests were written for
SMALL = {"obs_radius": 3, "conv_channels": [8, 16], "conv_strides": []}


def tiny_config(total_frames: int = 128, **more) -> TrainConfig:
    """4 worlds x 2 robots x 16 steps = 128 agent-frames per iteration."""
    more.setdefault("policy", PolicyConfig(**SMALL))
    return TrainConfig(
        env=EnvConfig(
            size=10, robots=2, dynamic_obstacles=1, p_occ=0.15, p_occ_max=0.3, max_steps=24
        ),
        collector=CollectorConfig(total_frames=total_frames, frames_per_batch=128, num_envs=4),
        ppo=PPOConfig(epochs=1, minibatch_size=64, lr=1e-3),
        eval=TrainEvalConfig(every_frames=0, num_envs=1, max_steps=8),
        logger=LoggerConfig(tensorboard=False, progress_bar=False),
        **more,
    )


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    summary = train(tiny_config(), run_dir)
    return run_dir, summary


def test_train__one_iteration_gives_finite_losses(first_run):
    run_dir, summary = first_run
    assert summary["frames"] == 128 and summary["iterations"] == 1
    row = json.loads((run_dir / "metrics.json").read_text())["history"][0]
    for key in ("loss_objective", "loss_critic", "loss_entropy", "approx_kl", "clip_fraction",
                "explained_variance", "grad_norm", "reward", "goal_reach_rate"):  # fmt: skip
        assert math.isfinite(row[f"train/{key}"]), key
    assert row["time/frames_per_s"] > 0 and "eval/success_rate" in row


def test_train__parameters_change(first_run):
    run_dir, _ = first_run
    cfg = tiny_config()
    torch.manual_seed(cfg.seed)  # the trainer's initialisation
    initial = EpomPolicy(cfg.policy).state_dict()
    trained = load_checkpoint(run_dir / "checkpoints" / "last.pt")["policy"]
    assert initial.keys() == trained.keys()
    assert any(not torch.equal(initial[k], trained[k]) for k in initial)


def test_train__checkpoint_reloads_identical_parameters(first_run):
    run_dir, _ = first_run
    path = run_dir / "checkpoints" / "last.pt"
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["frames"] == 128 and ckpt["iteration"] == 1
    json.dumps(ckpt["config"])  # plain containers only
    net = load_policy(path)
    for key, value in net.state_dict().items():
        assert torch.equal(value, ckpt["policy"][key])


def test_train__resume_continues_frames_and_optimizer(first_run, tmp_path):
    run_dir, _ = first_run
    first = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    summary = train(tiny_config(256, resume=str(run_dir / "checkpoints" / "last.pt")), tmp_path)
    second = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert summary["frames"] == 256 and second["frames"] == 256 and second["iteration"] == 2
    steps = [s["step"] for s in (first, second) for s in [s["optimizer"]["state"][0]]]
    assert float(steps[1]) == float(steps[0]) + 2  # 2 more minibatches on the same Adam state


def test_train__resume_grows_a_new_input_channel_with_zero_weights(tmp_path):
    from vorl_trl.execution.policy import PolicyConfig

    old_dir = tmp_path / "old"
    train(tiny_config(128, policy=PolicyConfig(**SMALL, visited=False)), old_dir)
    old = load_checkpoint(old_dir / "checkpoints" / "last.pt")
    assert old["policy"]["trunk.conv.0.weight"].shape[1] == 6
    cfg = tiny_config(256, resume=str(old_dir / "checkpoints" / "last.pt"))
    cfg.ppo.lr = 0.0  # the resumed step leaves the weights as loaded
    train(cfg, tmp_path / "new")
    new = load_checkpoint(tmp_path / "new" / "checkpoints" / "last.pt")
    w_old, w_new = old["policy"]["trunk.conv.0.weight"], new["policy"]["trunk.conv.0.weight"]
    assert w_new.shape[1] == 7 and new["frames"] == 256
    assert torch.equal(w_new[:, :6], w_old) and not w_new[:, 6].any()


def test_train_config__rejects_partial_env_steps():
    cfg = tiny_config()
    cfg.collector.frames_per_batch = 100  # not a multiple of 4 worlds x 2 robots
    with pytest.raises(ConfigError, match="frames_per_batch"):
        cfg.validate()
    with pytest.raises(ConfigError, match="seeds"):
        tiny_config(seed=10_000).validate()
    bad = tiny_config()
    bad.collector.backend = "slurm"
    with pytest.raises(ConfigError, match="collector.backend='slurm': use local or ray"):
        bad.validate()
    bad = tiny_config()
    bad.shaping.progress = float("nan")
    with pytest.raises(ConfigError, match="shaping.progress"):
        bad.validate()


def test_train_env__progress_term_is_manhattan_progress_to_the_held_goal():
    cfg = EnvConfig(size=12, robots=3, dynamic_obstacles=2)
    plain, shaped = (
        ExplorationEnv(cfg, 2, seed=3),
        shaped_env(cfg, 2, seed=3, progress=0.5, metric="manhattan"),
    )
    td_p, td_s = plain.reset(), shaped.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(10):
        action = torch.randint(0, 5, (2, 3), generator=gen)
        pos, goal = shaped.world.robot_pos.clone(), shaped.world.goals.clone()
        td_p["agents", "action"], td_s["agents", "action"] = action, action
        out_p, out_s = plain.step(td_p)["next"], shaped.step(td_s)["next"]
        gain = (goal - pos).abs().sum(-1) - (goal - shaped.world.robot_pos).abs().sum(-1)
        gain = gain * (goal[..., 0] >= 0)
        extra = out_s["agents", "reward"] - out_p["agents", "reward"]
        assert torch.allclose(extra.squeeze(-1), 0.5 * gain.float())
        td_p, td_s = out_p, out_s


def test_train_env__bfs_progress_rewards_the_detour_around_a_wall():
    # Robot (6, 4), goal (6, 6) behind a wall in column 5 (gaps at rows 0 and 11). The shortest
    # path goes down (12 cells) rather than up (14); in Manhattan terms both are a step away.
    from vorl_trl.env.dynamics import FREE, OCCUPIED, UNKNOWN

    cfg = EnvConfig(size=12, robots=1, dynamic_obstacles=0, p_occ=0.0)
    static = torch.zeros(12, 12, dtype=torch.bool)
    static[1:11, 5] = True
    gains = {}
    for metric in ("bfs", "manhattan"):
        env = shaped_env(cfg, 1, seed=0, progress=0.5, metric=metric)
        for action, name in ((1, "up"), (2, "down"), (3, "left"), (4, "right")):
            env.reset()
            env.world.place(robot_pos=[[[6, 4]]], static=static)
            known = torch.where(static, OCCUPIED, FREE).to(torch.int8)
            known[:, 11] = UNKNOWN  # a frontier remains: the world is not done
            env.world.known = known.unsqueeze(0).clone()
            env.world.refresh()
            env.world.goals[:] = torch.tensor([[[6, 6]]])
            td = TensorDict({"agents": {"action": torch.tensor([[action]])}}, [1])
            out = env.step(td)["next", "agents", "reward"].item()
            gains[metric, name] = round((out - shaped_base(cfg, action != 4)) / 0.5)
    assert [gains["bfs", a] for a in ("up", "down", "left", "right")] == [-1, 1, -1, 0]
    assert [gains["manhattan", a] for a in ("up", "down", "left", "right")] == [-1, -1, -1, 0]


def shaped_env(cfg: EnvConfig, batch: int, seed: int, **shaping):
    """The env with the training shaping transform (`.world`: the base env's, by delegation)."""
    return TransformedEnv(ExplorationEnv(cfg, batch, seed=seed), ExplorationShaping(**shaping))


def test_shaping__no_move_term_and_frozen_finished_worlds():
    cfg = EnvConfig(size=12, robots=3, dynamic_obstacles=2, max_steps=4)
    plain, shaped = ExplorationEnv(cfg, 2, seed=3), shaped_env(cfg, 2, 3, progress=0.0, no_move=-0.5)
    td_p, td_s = plain.reset(), shaped.reset()
    stay = torch.zeros(2, 3, dtype=torch.long)
    for t in range(6):
        active = ~shaped.world.done.clone()
        td_p["agents", "action"], td_s["agents", "action"] = stay, stay
        out_p, out_s = plain.step(td_p)["next"], shaped.step(td_s)["next"]
        extra = (out_s["agents", "reward"] - out_p["agents", "reward"]).squeeze(-1)
        assert torch.allclose(extra, -0.5 * active.float().unsqueeze(1).expand(2, 3)), t
        td_p, td_s = out_p, out_s
    assert shaped.world.done.all()  # the last steps were on finished worlds: no term
    with pytest.raises(RuntimeError, match="ExplorationEnv"):
        from torchrl.envs import SerialEnv

        TransformedEnv(SerialEnv(1, lambda: ExplorationEnv(cfg, 1)), ExplorationShaping()).rollout(2)


def shaped_base(cfg: EnvConfig, moved: bool) -> float:
    """The env's own reward of a step without collision or goal (RewardConfig)."""
    r = cfg.reward
    return r.step + (0.0 if moved else r.no_move)


def test_train_env__redraws_worlds_explored_at_reset():
    # 6 robots on a crowded 6x6 map see the whole free component at t = 0 in most draws
    cfg = EnvConfig(size=6, robots=6, dynamic_obstacles=0, p_occ=0.4)
    assert ExplorationEnv(cfg, 8, seed=0).world.done.any()  # the situation exists
    env = make_train_env(cfg, PolicyConfig(**SMALL), None, 0.05, 8, 0)
    td = env.reset()
    assert env.world is env.base_env.world
    assert not td["done"].any() and not env.world.done.any()


def collect_tiny(gru: bool, frames: int):
    """One batch of `frames` env steps from 3 worlds of 10x10, 2 robots, 6-step episodes (so
    the batch holds resets), collected by a fresh policy; returns (data, critic)."""
    from torchrl.collectors import Collector

    from vorl_trl.execution.policy import PolicyConfig, make_actor_critic
    from vorl_trl.training.envs import make_train_env

    pc = PolicyConfig(**SMALL, gru=gru)
    env = make_train_env(
        EnvConfig(size=10, robots=2, dynamic_obstacles=1, max_steps=6), pc, None, 0.05, 3, 0
    )
    actor, critic, _ = make_actor_critic(EpomPolicy(pc))
    collector = Collector(env, actor, frames_per_batch=frames, total_frames=frames,
                          trust_policy=True, auto_register_policy_transforms=False)  # fmt: skip
    data = next(iter(collector))
    collector.shutdown()
    return data, critic


def test_train_env__gru_state_carries_over_steps_and_resets_with_the_world():
    data, _ = collect_tiny(gru=True, frames=30)
    h, h_next = data["agents", "rnn_h"], data["next", "agents", "rnn_h"]  # [B, T, N, hidden]
    done = data["next", "done"].squeeze(-1)[:, :-1]  # [B, T-1]
    assert h[:, 0].abs().max() == 0 and h_next.abs().max() > 0
    assert torch.equal(h[:, 1:][~done], h_next[:, :-1][~done])
    assert done.any() and h[:, 1:][done].abs().max() == 0


@pytest.mark.parametrize("gru", [False, True])
def test_next_values__shifted_values_equal_the_critic_on_every_next_state(gru):
    from vorl_trl.training.ppo import next_values

    data, critic = collect_tiny(gru, frames=45)
    assert data["next", "done"].any()  # resets inside the rollout: the unshifted case
    with torch.no_grad():
        next_values(critic, data, chunk=7)
        expected = critic(data["next"].clone())["agents", "state_value"]
    got = data["next", "agents", "state_value"]
    assert got.shape == expected.shape == (3, 15, 2, 1)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


def test_export__writes_a_loadable_slim_checkpoint_json_and_curve(first_run, tmp_path):
    from vorl_trl.training.export import export_run

    run_dir, _ = first_run
    pt = export_run(run_dir, "vorl-train ...", tmp_path, acceptance={"sr": 0.5})
    ckpt = torch.load(pt, weights_only=True)
    assert "optimizer" not in ckpt and ckpt["frames"] == 128
    info = json.loads(pt.with_suffix(".json").read_text())
    assert info["command"] == "vorl-train ..." and info["acceptance"] == {"sr": 0.5}
    assert (tmp_path / "rl_policy_curve.png").stat().st_size > 0
    assert load_policy(pt).cfg.obs_radius == 3


def test_export__a_kept_checkpoint_ships_with_the_record_of_its_frames(tmp_path):
    from vorl_trl.training.export import export_run

    logger = LoggerConfig(tensorboard=False, progress_bar=False, keep_checkpoints=True,
                          checkpoint_every_frames=128)  # fmt: skip
    run_dir = tmp_path / "run"
    train(replace(tiny_config(total_frames=128 * 3), logger=logger), run_dir)
    kept = run_dir / "checkpoints" / "frames_256.pt"
    pt = export_run(run_dir, "vorl-train ...", tmp_path / "out", checkpoint=kept)
    shipped = torch.load(pt, weights_only=True)
    assert shipped["frames"] == 256 and shipped["iteration"] == 2
    torch.testing.assert_close(shipped["policy"], load_checkpoint(kept)["policy"])
    info = json.loads(pt.with_suffix(".json").read_text())
    assert info["frames"] == info["last"]["frames"] == 256  # not the run's last row (384)
    last = export_run(run_dir, "vorl-train ...", tmp_path / "out_last")
    assert json.loads(last.with_suffix(".json").read_text())["last"]["frames"] == 384


def test_curriculum__worlds_cycle_through_the_obstacle_counts(monkeypatch):
    from vorl_trl.training import ppo
    from vorl_trl.training.config import CurriculumConfig

    seen = []
    real = ppo.make_train_env

    def recording(env_cfg, *args, **kwargs):
        seen.append(env_cfg.dynamic_obstacles)
        return real(env_cfg, *args, **kwargs)

    monkeypatch.setattr(ppo, "make_train_env", recording)
    cfg = tiny_config(total_frames=128 * 5,
                      curriculum=CurriculumConfig(dynamic_obstacles=[1, 3], iterations_per_stage=2))
    cfg.validate()
    net = EpomPolicy(cfg.policy)
    actor, _, _ = ppo.make_actor_critic(net)
    batches = list(ppo.collect(cfg, actor, 0))
    assert len(batches) == 5 and seen == [1, 3, 1]  # 2 + 2 + 1 iterations
    # resuming at iteration 3 continues inside the second stage
    seen.clear()
    assert len(list(ppo.collect(cfg, actor, 128 * 3))) == 2 and seen == [3, 1]


def test_init_weights__start_from_a_checkpoint_with_fresh_counters(first_run, tmp_path):
    run_dir, _ = first_run
    summary = train(tiny_config(init_weights=str(run_dir / "checkpoints" / "last.pt")), tmp_path)
    assert summary["frames"] == 128
    with pytest.raises(ConfigError, match="init_weights"):
        train(tiny_config(init_weights=str(tmp_path / "missing.pt")), tmp_path / "b")


def test_init_weights__the_shipped_asset_loads(tmp_path):
    """The asset holds weights and config but no optimizer: init_weights must take it."""
    from vorl_trl.execution.policy import default_checkpoint
    from vorl_trl.training.ppo import load_weights

    shipped = load_policy()
    net = EpomPolicy(shipped.cfg)
    load_weights(net, default_checkpoint())
    for (name, a), b in zip(shipped.state_dict().items(), net.state_dict().values(), strict=True):
        assert torch.equal(a, b), name
    # a run may start from them with another reading of stale marks; not with another network
    load_weights(EpomPolicy(PolicyConfig(**{**shipped.cfg.__dict__, "stale_marks": "passable"})), default_checkpoint())
    with pytest.raises(ConfigError, match="holds a policy"):
        load_weights(EpomPolicy(PolicyConfig(**{**shipped.cfg.__dict__, "hidden": 64})), default_checkpoint())
    # nor can a net that reads fewer channels start from them
    with pytest.raises(ConfigError, match="holds a policy"):
        load_weights(EpomPolicy(PolicyConfig(**{**shipped.cfg.__dict__, "visited": False})), default_checkpoint())


def test_init_weights__a_net_reading_the_trail_channel_starts_as_the_shipped_one():
    from vorl_trl.execution.policy import default_checkpoint
    from vorl_trl.training.ppo import load_weights

    shipped = load_policy()
    net = EpomPolicy(PolicyConfig(**{**shipped.cfg.__dict__, "dynamic_trail": True}))
    load_weights(net, default_checkpoint())
    assert net.cfg.channel_index == [*shipped.cfg.channel_index, 7]
    gen = torch.Generator().manual_seed(0)
    obs = (torch.rand(6, 8, 11, 11, generator=gen) < 0.3).float()
    goal, mask = torch.rand(6, 2, generator=gen) * 2 - 1, torch.ones(6, 5, dtype=torch.bool)
    # the new channel's weights are zero: the same actions and values, whatever it holds
    for a, b in zip(net(obs, goal, mask)[:2], shipped(obs[:, :7], goal, mask)[:2], strict=True):
        assert torch.allclose(a, b)
    assert not net.trunk.conv[0].weight[:, 7].any()


def test_train__a_trail_policy_gets_the_trail_channel(tmp_path):
    summary = train(tiny_config(128, policy=PolicyConfig(**SMALL, dynamic_trail=True)), tmp_path)
    assert summary["frames"] == 128
    ckpt = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert ckpt["policy"]["trunk.conv.0.weight"].shape[1] == 8


def test_evaluate_policy__fixed_worlds_meet_the_same_worlds_and_counts_report_apart():
    from vorl_trl.training.ppo import evaluate_policy

    cfg = tiny_config()
    cfg.eval = TrainEvalConfig(num_envs=3, max_steps=8, dynamic_obstacles=[0, 3])
    torch.manual_seed(0)
    net = EpomPolicy(cfg.policy)
    fresh = [evaluate_policy(cfg, net, world_offset=k) for k in (0, 40)]
    assert fresh[0]["eval/coverage"] != fresh[1]["eval/coverage"]  # other worlds
    cfg.eval.fixed_worlds = True
    fixed = [evaluate_policy(cfg, net, world_offset=k) for k in (0, 40)]
    assert fixed[0] == fixed[1] == fresh[0]
    assert {"eval/success_rate_d0", "eval/success_rate_d3"} <= fixed[0].keys()
    cfg.eval.dynamic_obstacles = [3]
    one = evaluate_policy(cfg, net)
    cfg.eval.dynamic_obstacles = [0]
    zero = evaluate_policy(cfg, net)
    assert fixed[0]["eval/coverage"] == pytest.approx((one["eval/coverage"] + zero["eval/coverage"]) / 2)


def test_train__keep_best_and_keep_checkpoints(tmp_path):
    cfg = tiny_config(512)
    cfg.eval = TrainEvalConfig(every_frames=128, num_envs=2, max_steps=24, fixed_worlds=True)
    cfg.logger = LoggerConfig(tensorboard=False, progress_bar=False, keep_best=True,
                              keep_checkpoints=True, checkpoint_every_frames=256)  # fmt: skip
    train(cfg, tmp_path)
    names = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert names == ["best.pt", "frames_256.pt", "frames_512.pt", "last.pt"]
    rows = [h for h in json.loads((tmp_path / "metrics.json").read_text())["history"]
            if "eval/success_rate" in h]  # fmt: skip
    assert len(rows) == 4
    top = max(rows, key=lambda r: (r["eval/success_rate"], -r["eval/el_all"], -r["frames"]))
    best = load_checkpoint(tmp_path / "checkpoints" / "best.pt")
    assert best["frames"] == top["frames"]
    if top["frames"] in (256, 512):  # best.pt holds the weights of that evaluation's checkpoint
        kept = load_checkpoint(tmp_path / "checkpoints" / f"frames_{top['frames']}.pt")
        assert all(torch.equal(best["policy"][k], kept["policy"][k]) for k in best["policy"])
    # the rule: the higher SR, then the lower el_all; a full tie keeps the earlier
    row = lambda sr, el: {"eval/success_rate": sr, "eval/el_all": el}  # noqa: E731
    assert _better(row(0.5, 90), row(0.25, 10)) and _better(row(0.5, 9), row(0.5, 10))
    assert not _better(row(0.5, 11), row(0.5, 10)) and not _better(row(0.5, 10), row(0.5, 10))
    with pytest.raises(ConfigError, match="keep_best=true needs eval.fixed_worlds"):
        replace(tiny_config(), logger=LoggerConfig(keep_best=True)).validate()
    with pytest.raises(ConfigError, match="eval.dynamic_obstacles must be >= 0"):
        replace(tiny_config(), eval=TrainEvalConfig(dynamic_obstacles=[-1])).validate()


def test_critic_warmup__only_the_value_head_moves_until_it_ends(first_run, tmp_path):
    run_dir, _ = first_run
    start = load_checkpoint(run_dir / "checkpoints" / "last.pt")["policy"]

    def run(total_frames: int, warmup: int, name: str) -> dict:
        cfg = tiny_config(total_frames, init_weights=str(run_dir / "checkpoints" / "last.pt"))
        cfg.ppo = replace(cfg.ppo, critic_warmup_iterations=warmup)
        train(cfg, tmp_path / name)
        return load_checkpoint(tmp_path / name / "checkpoints" / "last.pt")["policy"]

    def moved(after: dict) -> set[str]:
        return {k for k in start if not torch.equal(start[k], after[k])}

    value = {"value_head.weight", "value_head.bias"}
    assert moved(run(256, 2, "warm")) == value  # two iterations, both warm-up
    after = moved(run(384, 2, "then"))  # a third iteration updates everything
    assert value < after and any(k.startswith("policy_head.") for k in after)
    assert any(k.startswith("trunk.") for k in after)
    with pytest.raises(ConfigError, match="critic_warmup_iterations"):
        cfg = tiny_config()
        cfg.ppo = replace(cfg.ppo, critic_warmup_iterations=-1)
        cfg.validate()
