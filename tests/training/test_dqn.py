"""`vorl-train-dhc` (DHC / PICO by TorchRL DQN): replay items, reward, labels, one update,
checkpoint round trip, the CLI contract with resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from vorl_trl.execution.dhc import DhcExecutor, DhcNetConfig, load_dhc_net
from vorl_trl.training.dqn import _restore, build, loss_step, save_checkpoint
from vorl_trl.training.dqn_config import (
    CurriculumConfig,
    DhcRewardConfig,
    DqnCollectorConfig,
    DqnConfig,
    DqnLoggerConfig,
    DqnTrainConfig,
)
from vorl_trl.training.dqn_env import dhc_reward, implicit_priority_labels, make_replay_items
from vorl_trl.training.segment_tree import MinTree, SumTree

REPO = Path(__file__).resolve().parents[2]
TINY_NET = ["net.cnn_channels=8", "net.res_blocks=1", "net.hidden=16", "net.comm_dim=8"]
TINY = [*TINY_NET, "dqn.seq_len=1", "dqn.batch_size=16", "dqn.learning_starts=64",
        "dqn.buffer_transitions=2048", "dqn.target_update=4", "curriculum.sizes=[10]",
        "curriculum.robots=[2]", "collector.num_envs=2", "collector.steps_per_batch=8",
        "logger.checkpoint_every_updates=8"]  # fmt: skip


def _cfg(algo: str = "dhc", seq_len: int = 1) -> DqnTrainConfig:
    return DqnTrainConfig(
        algo=algo,
        net=DhcNetConfig(cnn_channels=8, res_blocks=1, hidden=16, comm_dim=8, priority=algo == "pico"),
        dqn=DqnConfig(seq_len=seq_len, batch_size=8, learning_starts=0, buffer_transitions=512),
        curriculum=CurriculumConfig(sizes=[10], robots=[2]),
        collector=DqnCollectorConfig(num_envs=2, steps_per_batch=8),
        logger=DqnLoggerConfig(tensorboard=False),
    )


def _hist(T: int, reward: list[float], done_at: list[int], N: int = 1, hidden: int = 4) -> TensorDict:
    """Synthetic collected steps of one world: obs/pos/h carry the step index t."""
    t = torch.arange(T, dtype=torch.float32)

    def per_step(x, *shape, dtype=torch.float32):
        return x.view(1, T, *([1] * len(shape))).expand(1, T, *shape).to(dtype)

    done = torch.zeros(1, T, 1, dtype=torch.bool)
    done[0, done_at] = True
    step_count = torch.zeros(1, T, 1, dtype=torch.long)
    for i in range(1, T):
        step_count[0, i] = 0 if done[0, i - 1] else step_count[0, i - 1] + 1
    agents = {"dhc_obs": per_step(t, N, 6, 9, 9, dtype=torch.uint8), "pos": per_step(t, N, 2, dtype=torch.long),
              "dhc_h": per_step(t, N, hidden), "action": per_step(t % 5, N, dtype=torch.long),
              "action_mask": torch.ones(1, T, N, 5, dtype=torch.bool)}  # fmt: skip
    nxt = {"dhc_obs": per_step(t + 100, N, 6, 9, 9, dtype=torch.uint8), "pos": per_step(t + 100, N, 2, dtype=torch.long),
           "dhc_h": per_step(t + 100, N, hidden), "action_mask": torch.ones(1, T, N, 5, dtype=torch.bool),
           "reward": torch.tensor(reward).view(1, T, 1, 1).expand(1, T, N, 1)}  # fmt: skip
    return TensorDict(
        {"agents": TensorDict(agents, [1, T, N]), "step_count": step_count,
         "next": TensorDict({"agents": TensorDict(nxt, [1, T, N]), "done": done, "terminated": done.clone()}, [1, T])},
        [1, T],
    )  # fmt: skip


def test_replay_items__n_step_returns_bootstrap_and_padding():
    hist = _hist(5, [1.0, 2.0, 3.0, 4.0, 5.0], done_at=[2])
    items, consumed = make_replay_items(hist, seq_len=1, n_step=2, gamma=0.5, n_max=3, labels=False)
    assert items.shape == (4,) and consumed == 4  # t = 0..3 (t = 4 needs step 5)
    a, n = items["agents"], items["next", "agents"]
    assert torch.allclose(n["reward"][:, 0, 0], torch.tensor([2.0, 3.5, 3.0, 6.5]))
    assert a["steps_to_next_obs"][:, 0, 0].tolist() == [2, 2, 1, 2]
    # the bootstrap state is the "next" entry of step t + k - 1, with the state after that step
    assert n["obs"][:, 0, 0, 0, 0, 0].tolist() == [101, 102, 102, 104]
    assert n["h0"][:, 0, 0].tolist() == [101, 102, 102, 104]
    assert n["terminated"][:, 0, 0].tolist() == [False, True, True, False]
    assert a["obs"][:, 0, 0, 0, 0, 0].tolist() == [0, 1, 2, 3] and a["h0"][:, 0, 0].tolist() == [0, 1, 2, 3]
    # robots padded to n_max: invalid and out of everyone's view
    assert a["valid"].tolist() == [[True, False, False]] * 4
    assert (a["pos"][:, 1:] < -1000).all()


def test_replay_items__sequences_restart_at_episode_starts():
    hist = _hist(6, [0.0] * 6, done_at=[1])
    items, consumed = make_replay_items(hist, seq_len=3, n_step=1, gamma=0.9, n_max=1, labels=False)
    assert items.shape == (4,) and consumed == 4  # t = 2..5; steps 4, 5 are the next windows' past
    assert items["agents", "obs"][:, 0, :, 0, 0, 0].tolist() == [[0, 1, 2], [1, 2, 3], [2, 3, 4], [3, 4, 5]]
    assert items["init"].tolist()[0] == [True, False, True]  # step 2 starts the second episode
    # the shifted window ends on the "next" entry of step t
    assert items["next", "agents", "obs"][:, 0, :, 0, 0, 0].tolist()[0] == [1, 2, 102]


def test_dhc_reward__published_values():
    cfg = DhcRewardConfig()
    action = torch.tensor([[0, 0, 1, 2, 3]])
    moved = torch.tensor([[False, False, True, False, True]])
    on_goal = torch.tensor([[True, False, False, False, False]])
    reached = torch.tensor([[False, False, False, False, True]])
    r = dhc_reward(cfg, action, moved, on_goal, reached)
    assert torch.allclose(r, torch.tensor([[0.0, -0.075, -0.075, -0.5, 3.0]]))


def test_pico_labels__progress_in_the_planners_joint_move_is_priority():
    from tests.hand_worlds import hand_world

    # (1, 5) unknown: a frontier keeps the episode going, off every path
    world = hand_world(["......", "#####?"], robots=[(0, 0), (0, 2), (0, 5)], goals=[(0, 3), (0, 0), (0, 5)])
    assert not world.done.any()

    class Planner:  # robot 0 moves right (closer), robot 1 waits, robot 2 stays on its goal
        def act(self, w):
            from vorl_trl.execution.base import ExecOutput

            return ExecOutput(torch.tensor([[4, 0, 0]]), torch.zeros(1, 3, dtype=torch.int8))

    label, ok = implicit_priority_labels(world, Planner())
    assert label.tolist() == [[1.0, 0.0, 1.0]] and ok.all()


def test_segment_trees__match_a_reference():
    g = torch.Generator().manual_seed(0)
    s, m = SumTree(50, torch.float64), MinTree(50, torch.float64)
    idx = torch.arange(30)
    vals = torch.rand(30, generator=g, dtype=torch.float64) + 0.01
    s[idx], m[idx] = vals, vals
    assert s.query(0, 30) == pytest.approx(float(vals.sum())) and m.query(0, 30) == float(vals.min())
    mass = torch.rand(200, generator=g, dtype=torch.float64) * float(vals.sum())
    csum = vals.cumsum(0)
    ref = torch.tensor([int((csum >= x).nonzero()[0]) for x in mass])
    assert torch.equal(s.scan_lower_bound(mass), ref)


@pytest.mark.parametrize("algo", ["dhc", "pico"])
def test_dqn__one_update_changes_parameters_and_checkpoint_reloads_identically(algo, tmp_path):
    torch.manual_seed(0)
    cfg = _cfg(algo).validate()
    net, value, loss, updater, optim, sched = build(cfg)
    hist = _hist(12, [float(i % 3) for i in range(12)], done_at=[6], N=2, hidden=16)
    hist["agents", "dhc_obs"] = (torch.rand(hist["agents", "dhc_obs"].shape) < 0.3).to(torch.uint8)
    hist["next", "agents", "dhc_obs"] = (torch.rand(hist["agents", "dhc_obs"].shape) < 0.3).to(torch.uint8)
    hist["agents", "pos"] = torch.randint(0, 10, hist["agents", "pos"].shape)
    hist["next", "agents", "pos"] = torch.randint(0, 10, hist["agents", "pos"].shape)
    if algo == "pico":
        hist["agents", "priority_label"] = torch.randint(0, 2, (1, 12, 2)).float()
        hist["agents", "label_valid"] = torch.ones(1, 12, 2, dtype=torch.bool)
    items, _ = make_replay_items(hist, 1, 2, 0.99, 2, algo == "pico")
    before = {k: v.clone() for k, v in net.state_dict().items()}
    total, parts = loss_step(cfg, value, loss, items)
    optim.zero_grad()
    total.backward()
    optim.step()
    sched.step()
    changed = [k for k, v in net.state_dict().items() if not torch.equal(v, before[k])]
    assert "encoder.0.weight" in changed and "adv.weight" in changed and "gru.weight_ih" in changed
    assert ("priority_head.weight" in changed) == (algo == "pico")
    assert items["td_error"].shape == (items.shape[0],) and (items["td_error"] >= 0).all()
    # checkpoint -> a fresh build: same weights, target net, optimizer and outputs
    path = tmp_path / "last.pt"
    state = {"frames": 5, "updates": 1, "batches": 1, "stage": 0, "episodes": 0, "stage_results": [], "stage_log": []}
    save_checkpoint(path, net, loss, optim, sched, state, cfg)
    torch.manual_seed(1)
    net2, value2, loss2, _, optim2, sched2 = build(cfg)
    from vorl_trl.training.dqn import load_checkpoint

    assert _restore(load_checkpoint(path), net2, loss2, optim2, sched2) == state
    for k, v in net.state_dict().items():
        assert torch.equal(v, net2.state_dict()[k]), k
    assert torch.equal(loss.target_value_network_params["module", "net", "adv", "weight"],
                       loss2.target_value_network_params["module", "net", "adv", "weight"])
    assert optim2.state_dict()["state"][0]["step"] == optim.state_dict()["state"][0]["step"]
    with torch.no_grad():
        q1 = value(items.clone())["agents", "action_value"]
        q2 = value2(items.clone())["agents", "action_value"]
    assert torch.equal(q1, q2)
    # and the executor loads it as its network
    ex = DhcExecutor(checkpoint=path) if algo == "dhc" else None
    assert ex is None or torch.equal(ex.net.adv.weight, net.adv.weight)
    assert torch.equal(load_dhc_net(path, algo).adv.weight, net.adv.weight)


def test_replay_buffer__samples_follow_the_run_seed_not_numpy_global_state():
    import numpy as np

    from vorl_trl.training.dqn import _replay_buffer

    def draws(seed: int, numpy_seed: int) -> list[int]:
        rb = _replay_buffer(replace(_cfg("dhc"), seed=seed).validate())
        rb.extend(TensorDict({"x": torch.arange(64.0), "td_error": torch.rand(64, generator=torch.Generator().manual_seed(3))}, [64]))
        np.random.seed(numpy_seed)
        return rb.sample()["index"].tolist()

    assert draws(0, 1) == draws(0, 2)  # fails when the buffer has no generator
    assert draws(0, 1) != draws(5, 1)


def _run_cli(*overrides: str, run_dir: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "vorl_trl.cli.train_dhc", *overrides, f"hydra.run.dir={run_dir}"]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, cwd=run_dir.parent)


def test_train_dhc_cli__smoke_then_resume_continues_the_counters(tmp_path):
    run_dir = tmp_path / "run"
    proc = _run_cli(*TINY, "collector.total_frames=320", run_dir=run_dir)
    assert proc.returncode == 0, proc.stderr[-2000:]
    ckpt = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)
    s1 = ckpt["state"]
    assert s1["frames"] == 320 and s1["batches"] == 10 and s1["updates"] > 0
    assert {"policy", "target", "optimizer", "scheduler", "state", "config", "net_config"} <= ckpt.keys()
    assert proc.stdout.splitlines()[-1].startswith("vorl-train-dhc 0.1.0: algo=dhc frames=320")
    assert (run_dir / "tb").is_dir() and (run_dir / "config.yaml").is_file()
    # the same dir again without resume is refused; with resume the counters continue
    again = _run_cli(*TINY, "collector.total_frames=320", run_dir=run_dir)
    assert again.returncode == 2 and "resume=" in again.stderr
    proc = _run_cli(*TINY, "collector.total_frames=640", f"resume={run_dir}", run_dir=run_dir)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s2 = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)["state"]
    assert s2["frames"] == 640 and s2["batches"] == 20 and s2["updates"] > s1["updates"]
    history = json.loads((run_dir / "metrics.json").read_text())["history"]
    assert [h["batches"] for h in history] == list(range(1, 21))
    bad = _run_cli(*TINY[1:], "net.cnn_channels=4", "collector.total_frames=960", f"resume={run_dir}", run_dir=run_dir)
    assert bad.returncode == 2 and "net" in bad.stderr.splitlines()[-1]


def test_train_dhc_cli__bad_input_fails_with_one_line(tmp_path):
    proc = _run_cli("dqn.gama=0.9", run_dir=tmp_path / "r")
    assert proc.returncode == 2 and "valid keys of dqn" in proc.stderr.splitlines()[-1]
    proc = _run_cli("algo=pico", run_dir=tmp_path / "r")
    assert proc.returncode == 2 and "net.priority" in proc.stderr.splitlines()[-1]


def test_dqn_config__validates():
    from vorl_trl.errors import ConfigError

    with pytest.raises(ConfigError, match="dqn.n_step"):
        replace(_cfg(), dqn=DqnConfig(n_step=0)).validate()
    with pytest.raises(ConfigError, match="curriculum"):
        replace(_cfg(), curriculum=CurriculumConfig(sizes=[10, 20], robots=[1])).validate()
