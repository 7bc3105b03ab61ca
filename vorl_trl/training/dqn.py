"""DHC and PICO trained from scratch with TorchRL: double dueling DQN, n-step returns,
prioritized replay of stored-state sequences, DHC's curriculum.

One iteration reads top to bottom: collect `steps_per_batch` steps of `num_envs` worlds with
the `Collector` (epsilon-greedy over the feasible moves, one epsilon per world as DHC's actors)
-> cut them into replay items (`make_replay_items`) -> `updates_per_batch` times: sample from
the `TensorDictPrioritizedReplayBuffer` -> `DQNLoss` (double DQN, Huber; dueling is the net's
head) (+ PICO's priority BCE) -> clip gradients -> Adam step -> priorities -> target update
(`HardUpdate`) -> log (TensorBoard `train/`, `time/`, metrics.json) -> checkpoint -> curriculum.
The replay buffer is not checkpointed: a resumed run refills `learning_starts` first.
"""

from __future__ import annotations

import json
import logging
import signal
import time
from collections import deque
from dataclasses import asdict, replace
from pathlib import Path

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer
from torchrl.objectives import DQNLoss, HardUpdate, ValueEstimators

from vorl_trl.errors import ConfigError
from vorl_trl.execution.dhc import DhcNet, masked_argmax
from vorl_trl.integrity import CorruptFile, load_verified, save_atomic
from vorl_trl.training.dqn_config import DqnTrainConfig
from vorl_trl.training.dqn_env import ACTION, MASK, OBS, POS, H, make_dqn_env, make_replay_items
from vorl_trl.training.ppo import _set_threads, _Signals, _writer
from vorl_trl.training.segment_tree import install as install_segment_trees

log = logging.getLogger(__name__)
KEYS = dict(action_value=("agents", "action_value"), action=ACTION,
            value=("agents", "chosen_action_value"), reward=("agents", "reward"),
            done=("agents", "done"), terminated=("agents", "terminated"), priority="td_error")  # fmt: skip


class DhcQ(nn.Module):
    """The loss's value network: a replay item's stored-state sequence -> Q of its last step
    [I, N, 5], the masked greedy action [I, N] and its value [I, N, 1]. PICO's priority logits of the online call
    are kept in `captured` (the loss runs the net three times: online, online on the next state,
    target; the first is the one with gradients)."""

    def __init__(self, net: DhcNet):
        super().__init__()
        self.net = net
        self.captured: list[torch.Tensor | None] = []

    def forward(self, obs, pos, h0, init, mask):
        q, logit = self.net.unroll(obs, pos, h0, init)
        self.captured.append(logit)
        action = masked_argmax(q, mask)
        return q, action, q.gather(-1, action.unsqueeze(-1))


class DhcActor(nn.Module):
    """The collector's policy: one step of every world, epsilon-greedy over S_{i,t} with a fixed
    epsilon per world [B] (DHC's actors: 0.4 ** (1 + 7 b / (B - 1)))."""

    def __init__(self, net: DhcNet, epsilon: torch.Tensor, seed: int):
        super().__init__()
        self.net = net
        self.register_buffer("epsilon", epsilon)
        self.gen = torch.Generator().manual_seed(seed)

    @torch.no_grad()
    def forward(self, obs, pos, h, mask):
        q, h_next, _, _ = self.net.step(obs, pos, h)
        greedy = masked_argmax(q, mask)
        u = torch.rand(mask.shape, generator=self.gen)  # [B, N, 5]
        rand = torch.where(mask, u, -1.0).argmax(-1)
        explore = torch.rand(greedy.shape, generator=self.gen) < self.epsilon.view(-1, 1)
        return torch.where(explore, rand, greedy), h_next


def epsilons(cfg: DqnTrainConfig) -> torch.Tensor:
    B, d = cfg.collector.num_envs, cfg.dqn
    i = torch.arange(B, dtype=torch.float64) / max(B - 1, 1)
    return (d.eps_base ** (1 + d.eps_alpha * i)).float()


def stage_env_cfg(cfg: DqnTrainConfig, stage: int):
    """The env of curriculum stage `stage`: its size and robots, dynamic obstacles by density."""
    c = cfg.curriculum
    size, robots = c.sizes[stage], c.robots[stage]
    dyn = int(round(c.dynamic_density * size * size))
    return replace(cfg.env, size=size, height=None, width=None, robots=robots,
                   dynamic_obstacles=dyn, max_steps=None)  # fmt: skip


def build(cfg: DqnTrainConfig):
    """net, loss (DQNLoss + value estimator keys), target updater, optimizer, scheduler."""
    net = DhcNet(cfg.net).to(cfg.device)
    value = TensorDictModule(
        DhcQ(net),
        in_keys=[("agents", "obs"), ("agents", "pos"), ("agents", "h0"), "init", ("agents", "action_mask")],
        out_keys=[KEYS["action_value"], ACTION, KEYS["value"]],
    )
    loss = DQNLoss(value, loss_function="smooth_l1", delay_value=True, double_dqn=True,
                   action_space="categorical", reduction="none",
                   use_prioritized_weights=False)  # fmt: skip  (weights applied in loss_step)
    loss.set_keys(**KEYS)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.dqn.gamma)
    loss._value_estimator.set_keys(steps_to_next_obs=("agents", "steps_to_next_obs"),
                                   reward=KEYS["reward"], done=KEYS["done"],
                                   terminated=KEYS["terminated"])  # fmt: skip
    updater = HardUpdate(loss, value_network_update_interval=cfg.dqn.target_update)
    optim = torch.optim.Adam(net.parameters(), lr=cfg.dqn.lr)
    sched = torch.optim.lr_scheduler.MultiStepLR(optim, cfg.dqn.lr_milestones, cfg.dqn.lr_decay)
    return net, value, loss, updater, optim, sched


def loss_step(cfg: DqnTrainConfig, value: TensorDictModule, loss: DQNLoss, batch: TensorDict):
    """The loss of one sampled batch [I] (writes its "td_error": |TD| max over real robots)
    and its parts."""
    value.module.captured.clear()
    out = loss(batch)
    valid = batch.get(("agents", "valid")).float()  # [I, N]
    w = batch.get("priority_weight", None)
    w = torch.ones(valid.shape[0]) if w is None else w
    td = (out["loss"] * w.view(-1, 1) * valid).sum() / valid.sum().clamp_min(1)
    total, parts = td, {"loss_td": td.detach()}
    logit = value.module.captured[0] if value.module.captured else None
    if cfg.algo == "pico" and logit is not None:
        ok = (batch.get(("agents", "label_valid")) & batch.get(("agents", "valid"))).float()
        bce = F.binary_cross_entropy_with_logits(logit, batch.get(("agents", "label")), reduction="none")
        prio = (bce * ok).sum() / ok.sum().clamp_min(1)
        total = total + cfg.dqn.priority_coef * prio
        parts["loss_priority"] = prio.detach()
        hit = ((logit > 0).float() == batch.get(("agents", "label"))).float()
        parts["priority_accuracy"] = (hit * ok).sum() / ok.sum().clamp_min(1)
    err = batch.get("td_error").squeeze(-1).clamp_min(0).sqrt() * valid  # DHC's |TD|
    batch.set("td_error", err.amax(-1).detach())
    return total, parts


# ---------------------------------------------------------------------- checkpoints
def save_checkpoint(path: Path, net, loss, optim, sched, state: dict, cfg: DqnTrainConfig) -> None:
    target = {k: v.detach().clone() for k, v in loss.target_value_network_params.flatten_keys(".").items()}
    save_atomic({"policy": net.state_dict(), "target": target, "optimizer": optim.state_dict(),
                 "scheduler": sched.state_dict(), "state": state, "config": asdict(cfg),
                 "net_config": asdict(cfg.net), "algo": cfg.algo}, path)  # fmt: skip


def load_checkpoint(path: str | Path) -> dict:
    ckpt = load_verified(path)
    missing = [k for k in ("policy", "target", "optimizer", "state", "net_config") if k not in ckpt]
    if missing:
        raise CorruptFile(f"{path} is no vorl-train-dhc checkpoint (no {missing[0]!r} entry)")
    return ckpt


def _restore(ckpt: dict, net, loss, optim, sched) -> dict:
    net.load_state_dict(ckpt["policy"])
    target = TensorDict(ckpt["target"], batch_size=[]).unflatten_keys(".")
    loss.target_value_network_params.update_(target)
    optim.load_state_dict(ckpt["optimizer"])
    sched.load_state_dict(ckpt["scheduler"])
    return dict(ckpt["state"])


# ---------------------------------------------------------------------- training
def train(cfg: DqnTrainConfig, run_dir: str | Path) -> dict:
    """Run DQN; writes run_dir/{checkpoints/last.pt, metrics.json, tb/}. Returns the summary."""
    cfg.validate()
    run_dir = Path(run_dir)
    if cfg.threads:
        _set_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    net, value, loss, updater, optim, sched = build(cfg)
    state = {"frames": 0, "updates": 0, "batches": 0, "stage": 0, "episodes": 0,
             "stage_results": [], "stage_log": []}  # fmt: skip
    history: list[dict] = []
    if cfg.resume:
        ckpt = load_checkpoint(cfg.resume)
        if ckpt["net_config"] != asdict(cfg.net):
            raise ConfigError(f"resume={cfg.resume}: the checkpoint's net {ckpt['net_config']} is not the run's")
        state = _restore(ckpt, net, loss, optim, sched)
        old = run_dir / "metrics.json"
        if old.is_file():
            history = [h for h in json.loads(old.read_text()).get("history", [])
                       if h["updates"] <= state["updates"]]  # fmt: skip
    if state["frames"] >= cfg.collector.total_frames:
        return {**state, "note": "nothing to do"}
    d, n_max = cfg.dqn, cfg.max_robots
    install_segment_trees()
    rb = TensorDictPrioritizedReplayBuffer(
        alpha=d.alpha, beta=d.beta, eps=1e-4, priority_key="td_error",
        storage=LazyTensorStorage(max(1, d.buffer_transitions // n_max)),
        batch_size=cfg.items_per_batch,
    )  # fmt: skip
    writer = _writer(run_dir, purge_step=state["updates"] + 1 if state["updates"] else None) if cfg.logger.tensorboard else None
    ckpt_path = run_dir / "checkpoints" / "last.pt"
    actor = TensorDictModule(DhcActor(net, epsilons(cfg), cfg.seed + state["batches"]),
                             in_keys=[OBS, POS, H, MASK], out_keys=[ACTION, ("next", *H)])  # fmt: skip
    wall0, frames0, stored = time.perf_counter(), state["frames"], 0
    results = deque(state["stage_results"], maxlen=cfg.curriculum.window)
    signals = _Signals().install()
    stop, next_ckpt = None, (state["updates"] // cfg.logger.checkpoint_every_updates + 1) * cfg.logger.checkpoint_every_updates
    while stop is None:
        stage = state["stage"]
        env_cfg = stage_env_cfg(cfg, stage)
        B, T, N = cfg.collector.num_envs, cfg.collector.steps_per_batch, env_cfg.robots
        env = make_dqn_env(env_cfg, _allocator(cfg), B, cfg.seed, state["batches"] * B,
                           cfg.net.obs_radius, cfg.net.hidden, cfg.reward, cfg.algo == "pico", cfg.device)  # fmt: skip
        collector = Collector(env, actor, frames_per_batch=B * T, total_frames=-1,
                              trust_policy=True, auto_register_policy_transforms=False)  # fmt: skip
        tail, advanced = None, False
        t_collect0 = time.perf_counter()
        signals.collecting = True
        try:
            for data in collector:
                signals.collecting = False
                t_collect = time.perf_counter() - t_collect0
                data = data.copy()
                state["frames"] += B * T * N
                state["batches"] += 1
                # ---- replay items
                hist = data if tail is None else torch.cat([tail, data], 1)
                items, consumed = make_replay_items(hist, d.seq_len, d.n_step, d.gamma, n_max,
                                                    cfg.algo == "pico")  # fmt: skip
                tail = hist[:, consumed:]
                if items is not None:
                    rb.extend(items)
                    stored += items.shape[0] * N
                # ---- curriculum bookkeeping
                done = data.get(("next", "done")).squeeze(-1)  # [B, T]
                counted = done[B - max(1, round(cfg.curriculum.stat_share * B)):]  # least epsilon
                success = data.get(("next", "terminated")).squeeze(-1)[B - counted.shape[0]:]
                for s in success[counted].tolist():
                    results.append(bool(s))
                state["episodes"] += int(done.sum())
                # ---- updates
                t_update0 = time.perf_counter()
                parts_log: dict[str, list] = {}
                if stored >= d.learning_starts:
                    for _ in range(d.updates_per_batch):
                        batch = rb.sample()
                        total, parts = loss_step(cfg, value, loss, batch)
                        optim.zero_grad(set_to_none=True)
                        total.backward()
                        gn = nn.utils.clip_grad_norm_(net.parameters(), d.grad_clip)
                        if not bool(torch.isfinite(total) & torch.isfinite(gn)):
                            raise RuntimeError(f"non-finite loss at update {state['updates']}: stopped, the last checkpoint is kept")
                        optim.step()
                        sched.step()
                        updater.step()
                        rb.update_tensordict_priority(batch)
                        state["updates"] += 1
                        parts["grad_norm"] = gn.detach()
                        for k, v in parts.items():
                            parts_log.setdefault(k, []).append(float(v))
                t_update = time.perf_counter() - t_update0
                # ---- log
                row = _row(state, data, results, parts_log, t_collect, t_update, wall0, frames0,
                           optim, len(rb))  # fmt: skip
                history.append(row)
                if state["batches"] % cfg.logger.log_every == 0:
                    log.info("batch %d: stage %d updates %d frames %d reward %.4f pass %.2f",
                             state["batches"], stage, state["updates"], state["frames"],
                             row["train/reward"], row["train/stage_pass_rate"])  # fmt: skip
                if writer is not None:
                    for key, v in row.items():
                        if "/" in key:
                            writer.add_scalar(key, v, state["frames"])
                    writer.flush()
                # ---- curriculum
                c = cfg.curriculum
                if (stage + 1 < len(c.sizes) and len(results) == c.window
                        and sum(results) >= c.pass_rate * c.window):  # fmt: skip
                    state["stage"] = stage + 1
                    state["stage_log"].append({"stage": stage + 1, "frames": state["frames"],
                                               "updates": state["updates"]})  # fmt: skip
                    results.clear()
                    advanced = True
                state["stage_results"] = list(results)
                _write_metrics(run_dir, cfg, history, state, wall0, frames0)
                if state["updates"] >= next_ckpt:
                    save_checkpoint(ckpt_path, net, loss, optim, sched, state, cfg)
                    next_ckpt += cfg.logger.checkpoint_every_updates
                if state["frames"] >= cfg.collector.total_frames:
                    stop = "total_frames"
                elif cfg.max_wall_s is not None and time.perf_counter() - wall0 >= cfg.max_wall_s:
                    stop = "max_wall_s"
                elif signals.received is not None:
                    stop = signal.Signals(signals.received).name
                if stop or advanced:
                    break
                t_collect0 = time.perf_counter()
                signals.collecting = True
        except _stop_types():
            stop = signal.Signals(signals.received).name if signals.received else "signal"
        finally:
            signals.collecting = False
            collector.shutdown()
    signals.restore()
    save_checkpoint(ckpt_path, net, loss, optim, sched, state, cfg)
    if writer is not None:
        writer.close()
    summary = _write_metrics(run_dir, cfg, history, state, wall0, frames0)
    return {**summary, "stopped": stop}


def _stop_types():
    from vorl_trl.training.ppo import _Stop

    return (_Stop,)


def _allocator(cfg: DqnTrainConfig):
    """The `allocator` option named by `cfg.allocator`, at its defaults (ConfigError if unknown)."""
    import vorl_trl.allocation  # noqa: F401 - registers the frontier allocators
    from vorl_trl.env.goals import ALLOCATORS

    return ALLOCATORS.config(cfg.allocator)()


def _row(state, data, results, parts, t_collect, t_update, wall0, frames0, optim, rb_len) -> dict:
    nxt = data.get("next")
    row = {"frames": state["frames"], "updates": state["updates"], "batches": state["batches"],
           "train/reward": nxt.get(("agents", "reward")).mean().item(),
           "train/goal_reach_rate": nxt.get(("agents", "reached")).float().mean().item(),
           "train/stage": float(state["stage"]),
           "train/stage_pass_rate": sum(results) / max(len(results), 1),
           "train/episodes": float(state["episodes"]), "train/lr": optim.param_groups[0]["lr"],
           "train/buffer_items": float(rb_len),
           "time/collect_s": t_collect, "time/update_s": t_update,
           "time/wall_s": time.perf_counter() - wall0}  # fmt: skip
    row.update({f"train/{k}": sum(v) / len(v) for k, v in parts.items()})
    done = nxt.get("done").squeeze(-1)
    if bool(done.any()):
        row["train/episode_success"] = nxt.get("terminated").squeeze(-1)[done].float().mean().item()
    row["time/frames_per_s"] = (state["frames"] - frames0) / max(row["time/wall_s"], 1e-9)
    return row


def _write_metrics(run_dir: Path, cfg: DqnTrainConfig, history, state, wall0, frames0) -> dict:
    wall = time.perf_counter() - wall0
    summary = {"frames": state["frames"], "frames_unit": "agent-frames (robot-steps)",
               "updates": state["updates"], "batches": state["batches"], "stage": state["stage"],
               "stage_log": state["stage_log"], "episodes": state["episodes"],
               "wall_s_this_sitting": wall,
               "frames_per_s_this_sitting": (state["frames"] - frames0) / max(wall, 1e-9),
               "last": history[-1] if history else {}}  # fmt: skip
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = run_dir / "metrics.json.tmp"
    tmp.write_text(json.dumps({"summary": summary, "config": asdict(cfg), "history": history}, indent=1))
    tmp.replace(run_dir / "metrics.json")
    return summary
