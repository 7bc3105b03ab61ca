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
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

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
from vorl_trl.loggers import flat_params
from vorl_trl.training.dqn_config import DqnTrainConfig
from vorl_trl.training.dqn_env import ACTION, MASK, OBS, POS, H, make_dqn_env, make_replay_items
from vorl_trl.training.ppo import _Signals, open_writer, start_run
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
class _Learner(NamedTuple):
    """What `build` returns: the online net, the loss's value module, the loss (with the
    target net), its target updater, the optimizer and its scheduler."""

    net: DhcNet
    value: TensorDictModule
    loss: DQNLoss
    updater: HardUpdate
    optim: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LRScheduler


@dataclass
class _Sitting:
    """What one sitting of `train` carries from batch to batch."""

    cfg: DqnTrainConfig
    run_dir: Path
    learner: _Learner
    rb: TensorDictPrioritizedReplayBuffer
    writer: Any  # TensorBoard SummaryWriter, or None
    signals: _Signals
    state: dict  # the checkpointed counters and curriculum stage
    history: list[dict]  # metrics.json's rows
    results: deque  # the curriculum window: episode successes of the least exploring worlds
    next_ckpt: int  # checkpoint when the update count reaches this
    wall0: float
    frames0: int
    stored: int = 0  # robot-transitions put into the replay buffer this sitting

    @property
    def ckpt_path(self) -> Path:
        return self.run_dir / "checkpoints" / "last.pt"

    def save(self) -> None:
        save_checkpoint(self.ckpt_path, self.learner.net, self.learner.loss, self.learner.optim,
                        self.learner.sched, self.state, self.cfg)  # fmt: skip

    def write_metrics(self) -> dict:
        return _write_metrics(self.run_dir, self.cfg, self.history, self.state, self.wall0, self.frames0)


def train(cfg: DqnTrainConfig, run_dir: str | Path) -> dict:
    """Run DQN; writes run_dir/{checkpoints/last.pt, metrics.json, tb/}. Returns the summary."""
    run_dir = start_run(cfg, run_dir)
    learner = _Learner(*build(cfg))
    state, history = _start_state(cfg, run_dir, learner)
    if state["frames"] >= cfg.collector.total_frames:
        return {**state, "note": "nothing to do"}
    rb = _replay_buffer(cfg)
    writer = open_writer(cfg.logger, run_dir, state["frames"])  # the scalars' step: frames
    actor = TensorDictModule(DhcActor(learner.net, epsilons(cfg), cfg.seed + state["batches"]),
                             in_keys=[OBS, POS, H, MASK], out_keys=[ACTION, ("next", *H)])  # fmt: skip
    every = cfg.logger.checkpoint_every_updates
    sit = _Sitting(cfg, run_dir, learner, rb, writer, _Signals(), state, history,
                   deque(state["stage_results"], maxlen=cfg.curriculum.window),
                   next_ckpt=(state["updates"] // every + 1) * every, wall0=time.perf_counter(),
                   frames0=state["frames"])  # fmt: skip
    sit.signals.install()
    stop = None
    while stop is None:
        stop = _run_stage(sit, actor)
    sit.signals.restore()
    sit.save()
    if writer is not None:  # this sitting's end: the run's final state so far
        last = sit.history[-1] if sit.history else {}
        metrics = {k: v for k, v in last.items() if k.startswith(("train/", "eval/"))}
        writer.hparams(flat_params(asdict(cfg)), metrics, state["frames"])
        writer.close()
    return {**sit.write_metrics(), "stopped": stop}


def _start_state(cfg: DqnTrainConfig, run_dir: Path, learner: _Learner) -> tuple[dict, list[dict]]:
    """(state, history) to start from: fresh counters, or `cfg.resume` loaded into the learner
    (a resumed run keeps the history rows up to its checkpoint)."""
    state = {"frames": 0, "updates": 0, "batches": 0, "stage": 0, "episodes": 0,
             "stage_results": [], "stage_log": []}  # fmt: skip
    history: list[dict] = []
    if cfg.resume:
        ckpt = load_checkpoint(cfg.resume)
        if ckpt["net_config"] != asdict(cfg.net):
            raise ConfigError(f"resume={cfg.resume}: the checkpoint's net {ckpt['net_config']} is not the run's")
        state = _restore(ckpt, learner.net, learner.loss, learner.optim, learner.sched)
        old = run_dir / "metrics.json"
        if old.is_file():
            history = [h for h in json.loads(old.read_text()).get("history", [])
                       if h["updates"] <= state["updates"]]  # fmt: skip
    return state, history


REPLAY_SEED_OFFSET = 7_919  # the replay sampler's stream, apart from the actor's exploration


def _replay_buffer(cfg: DqnTrainConfig) -> TensorDictPrioritizedReplayBuffer:
    """The prioritized replay of stored-state sequences (one item: one world, all its robots)."""
    d = cfg.dqn
    install_segment_trees()
    return TensorDictPrioritizedReplayBuffer(
        alpha=d.alpha, beta=d.beta, eps=1e-4, priority_key="td_error",
        storage=LazyTensorStorage(max(1, d.buffer_transitions // cfg.max_robots)),
        batch_size=cfg.items_per_batch,
        # its own stream: without a generator the sampler draws from numpy's global RNG, so a
        # run was not reproducible from its seed (a resumed sitting restarts this stream)
        generator=torch.Generator().manual_seed(cfg.seed + REPLAY_SEED_OFFSET),
    )  # fmt: skip


def _run_stage(sit: _Sitting, actor: TensorDictModule) -> str | None:
    """Batches of the current curriculum stage's worlds until the stage is passed (None) or
    the sitting ends (why: total_frames, max_wall_s, the signal's name)."""
    cfg, stage = sit.cfg, sit.state["stage"]
    env_cfg = stage_env_cfg(cfg, stage)
    B, T, N = cfg.collector.num_envs, cfg.collector.steps_per_batch, env_cfg.robots
    env = make_dqn_env(env_cfg, _allocator(cfg), B, cfg.seed, sit.state["batches"] * B,
                       cfg.net.obs_radius, cfg.net.hidden, cfg.reward, cfg.algo == "pico", cfg.device)  # fmt: skip
    collector = Collector(env, actor, frames_per_batch=B * T, total_frames=-1,
                          trust_policy=True, auto_register_policy_transforms=False)  # fmt: skip
    tail, stop, signals = None, None, sit.signals
    t_collect0 = time.perf_counter()
    signals.collecting = True
    try:
        for data in collector:
            signals.collecting = False
            t_collect = time.perf_counter() - t_collect0
            tail, advanced = _batch(sit, data.copy(), tail, N, t_collect)
            stop = _stop_reason(sit)
            if stop or advanced:
                break
            t_collect0 = time.perf_counter()
            signals.collecting = True
    except Exception as err:
        if not signals.stopped(err):
            raise
        stop = signal.Signals(signals.received).name
    finally:
        signals.collecting = False
        collector.shutdown()
    return stop


def _batch(sit: _Sitting, data: TensorDict, tail: TensorDict | None, N: int, t_collect: float):
    """One collected batch [B, T] of N robots: replay items, curriculum counts, updates, the
    logged row, the next stage, metrics.json and the checkpoint. Returns (the steps not yet cut
    into items, whether the stage was passed)."""
    cfg, state = sit.cfg, sit.state
    stage = state["stage"]
    state["frames"] += cfg.collector.num_envs * cfg.collector.steps_per_batch * N
    state["batches"] += 1
    tail = _store(sit, data, tail, N)
    _count_episodes(sit, data)
    t_update0 = time.perf_counter()
    parts_log = _updates(sit) if sit.stored >= cfg.dqn.learning_starts else {}
    t_update = time.perf_counter() - t_update0
    row = _row(state, data, sit.results, parts_log, t_collect, t_update, sit.wall0, sit.frames0,
               sit.learner.optim, len(sit.rb))  # fmt: skip
    sit.history.append(row)
    _log_batch(sit, row, stage)
    advanced = _next_stage(sit, stage)
    state["stage_results"] = list(sit.results)
    sit.write_metrics()
    if state["updates"] >= sit.next_ckpt:
        sit.save()
        sit.next_ckpt += cfg.logger.checkpoint_every_updates
    return tail, advanced


def _store(sit: _Sitting, data: TensorDict, tail: TensorDict | None, N: int) -> TensorDict:
    """Cut the steps not yet stored (`tail`) and `data` into replay items and store them;
    returns the steps left over."""
    d = sit.cfg.dqn
    hist = data if tail is None else torch.cat([tail, data], 1)
    items, consumed = make_replay_items(hist, d.seq_len, d.n_step, d.gamma, sit.cfg.max_robots,
                                        sit.cfg.algo == "pico")  # fmt: skip
    if items is not None:
        sit.rb.extend(items)
        sit.stored += items.shape[0] * N
    return hist[:, consumed:]


def _count_episodes(sit: _Sitting, data: TensorDict) -> None:
    """The curriculum window gets the successes of the episodes that ended in the least
    exploring worlds (the last `stat_share` of them); every ended episode is counted."""
    B = sit.cfg.collector.num_envs
    done = data.get(("next", "done")).squeeze(-1)  # [B, T]
    counted = done[B - max(1, round(sit.cfg.curriculum.stat_share * B)):]  # least epsilon
    success = data.get(("next", "terminated")).squeeze(-1)[B - counted.shape[0]:]
    sit.results.extend(bool(s) for s in success[counted].tolist())
    sit.state["episodes"] += int(done.sum())


def _updates(sit: _Sitting) -> dict[str, list[float]]:
    """`dqn.updates_per_batch` gradient steps on replay samples (priorities and target net
    updated); each step's loss parts, per name. RuntimeError on a non-finite loss or gradient."""
    (net, value, loss, updater, optim, sched), d = sit.learner, sit.cfg.dqn
    parts_log: dict[str, list[float]] = {}
    for _ in range(d.updates_per_batch):
        batch = sit.rb.sample()
        total, parts = loss_step(sit.cfg, value, loss, batch)
        optim.zero_grad(set_to_none=True)
        total.backward()
        gn = nn.utils.clip_grad_norm_(net.parameters(), d.grad_clip)
        if not bool(torch.isfinite(total) & torch.isfinite(gn)):
            raise RuntimeError(f"non-finite loss at update {sit.state['updates']}: stopped, the last checkpoint is kept")
        optim.step()
        sched.step()
        updater.step()
        sit.rb.update_tensordict_priority(batch)
        sit.state["updates"] += 1
        parts["grad_norm"] = gn.detach()
        for k, v in parts.items():
            parts_log.setdefault(k, []).append(float(v))
    return parts_log


def _log_batch(sit: _Sitting, row: dict, stage: int) -> None:
    """A log line every `logger.log_every` batches; the row's scalars to the run's logger."""
    state = sit.state
    if state["batches"] % sit.cfg.logger.log_every == 0:
        log.info("batch %d: stage %d updates %d frames %d reward %.4f pass %.2f",
                 state["batches"], stage, state["updates"], state["frames"],
                 row["train/reward"], row["train/stage_pass_rate"])  # fmt: skip
    if sit.writer is not None:
        sit.writer.log(row, state["frames"])  # flushed: a killed run loses no logged point


def _next_stage(sit: _Sitting, stage: int) -> bool:
    """Whether the curriculum passes on from `stage`: a full window with `pass_rate` successes
    (then the next stage is logged and the window emptied)."""
    c, state = sit.cfg.curriculum, sit.state
    if (stage + 1 < len(c.sizes) and len(sit.results) == c.window
            and sum(sit.results) >= c.pass_rate * c.window):  # fmt: skip
        state["stage"] = stage + 1
        state["stage_log"].append({"stage": stage + 1, "frames": state["frames"],
                                   "updates": state["updates"]})  # fmt: skip
        sit.results.clear()
        return True
    return False


def _stop_reason(sit: _Sitting) -> str | None:
    """Why the sitting ends after this batch (None: it goes on)."""
    if sit.state["frames"] >= sit.cfg.collector.total_frames:
        return "total_frames"
    if sit.cfg.max_wall_s is not None and time.perf_counter() - sit.wall0 >= sit.cfg.max_wall_s:
        return "max_wall_s"
    if sit.signals.received is not None:
        return signal.Signals(sit.signals.received).name
    return None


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
