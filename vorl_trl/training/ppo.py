"""PPO for the reactive policy, shaped like TorchRL's sota-implementations/ppo.

One iteration reads top to bottom: collect `frames_per_batch` agent-frames -> GAE -> `epochs` passes of shuffled minibatches of robot-steps through
`ClipPPOLoss` -> clip gradients -> Adam step -> log (TensorBoard `train/`, `eval/`, `time/`,
metrics.json) -> checkpoint. Robots are batch entries: the data [B, T] with agents [B, T, N] is
flattened to B*T*N robot-steps for the update.
"""

from __future__ import annotations

import functools
import json
import logging
import signal
import sys
import threading
import time
from dataclasses import asdict, replace
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs.utils import ExplorationType
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tqdm import tqdm

from vorl_trl.env.world import World
from vorl_trl.errors import ConfigError
from vorl_trl.execution.loop import run_step
from vorl_trl.execution.policy import (
    GOAL_VEC,
    MASK,
    OBS,
    RNN,
    VALUE,
    EpomPolicy,
    make_actor_critic,
    policy_config_from_dict,
)
from vorl_trl.execution.rl_executor import RlExecutor
from vorl_trl.integrity import CorruptFile, load_verified, save_atomic
from vorl_trl.loggers import flat_params
from vorl_trl.training.config import TrainConfig, resume_checkpoint
from vorl_trl.training.envs import EPISODE_REWARD, make_goal_provider, make_train_env

AGENT_KEYS = dict(
    action=("agents", "action"),
    sample_log_prob=("agents", "action_log_prob"),
    value=("agents", "state_value"),
    advantage=("agents", "advantage"),
    value_target=("agents", "value_target"),
    reward=("agents", "reward"),
    done=("agents", "done"),
    terminated=("agents", "terminated"),
)
log = logging.getLogger(__name__)  # one line per iteration (a Hydra job's .log; not stdout)
# what the loss reads from a minibatch of robot-steps
LOSS_KEYS = (OBS, GOAL_VEC, MASK, AGENT_KEYS["action"], AGENT_KEYS["sample_log_prob"],
             AGENT_KEYS["advantage"], AGENT_KEYS["value_target"])  # fmt: skip


# ---------------------------------------------------------------------- checkpoints
def save_checkpoint(
    path: Path,
    net: EpomPolicy,
    optim: torch.optim.Optimizer,
    frames: int,
    iteration: int,
    cfg: TrainConfig,
) -> None:
    """weights, optimizer, counters and the config as plain containers (weights_only loadable),
    written atomically with a digest of its tensors (`vorl_trl.integrity`)."""
    save_atomic(
        {
            "policy": net.state_dict(),
            "optimizer": optim.state_dict(),
            "frames": int(frames),
            "iteration": int(iteration),
            "config": asdict(cfg),
            "policy_config": asdict(cfg.policy),
        },
        path,
    )


CHECKPOINT_KEYS = ("policy", "optimizer", "frames", "iteration", "policy_config")
WEIGHTS_KEYS = ("policy", "policy_config")  # what the shipped asset (no optimizer) holds too


def load_checkpoint(path: str | Path, keys: tuple[str, ...] = CHECKPOINT_KEYS) -> dict:
    """A training checkpoint, its digest verified and `keys` present (CorruptFile,
    FileNotFoundError, ...)."""
    ckpt = load_verified(path)
    missing = [k for k in keys if k not in ckpt]
    if missing:
        raise CorruptFile(f"checkpoint {path} is no vorl-train checkpoint (no {missing[0]!r} entry)")
    return ckpt


def load_weights(net: EpomPolicy, path: str | Path) -> None:
    """Policy weights from a vorl-train checkpoint or the shipped asset into `net`, whose
    config must be the checkpoint's (ConfigError otherwise), except that `net` may read more
    window channels (their first-layer weights start at zero: `grow_input_channels`)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"init_weights={str(path)!r} is not a file")
    ckpt = load_checkpoint(path, WEIGHTS_KEYS)
    saved = policy_config_from_dict(ckpt["policy_config"])
    # the weights fit whatever the window's reading of stale marks (a run may change it)
    ignored = {"stale_marks": None, "dynamic_trail": None}
    same_net = {**asdict(saved), **ignored} == {**asdict(net.cfg), **ignored}
    if not same_net or any(c not in net.cfg.channel_index for c in saved.channel_index):
        raise ConfigError(f"init_weights={str(path)!r} holds a policy {asdict(saved)}, the run's is {asdict(net.cfg)}")
    net.load_state_dict(_grown_policy(ckpt["policy"], saved.channel_index, net.cfg.channel_index))


_FIRST_CONV = "trunk.conv.0.weight"


def _grow_channels(t: torch.Tensor, old: list[int], new: list[int]) -> torch.Tensor:
    """A first-convolution tensor [C_out, len(old), 3, 3] laid out for channels `new`: the
    columns of `old` where they now sit, zeros for the new ones."""
    out = torch.zeros(t.shape[0], len(new), *t.shape[2:], dtype=t.dtype)
    out[:, [new.index(c) for c in old]] = t
    return out


def _grown_policy(policy: dict, old: list[int], new: list[int]) -> dict:
    if old == new:
        return policy
    return {**policy, _FIRST_CONV: _grow_channels(policy[_FIRST_CONV], old, new)}


def grow_input_channels(ckpt: dict, net: EpomPolicy, params: list[torch.Tensor]) -> dict:
    """A checkpoint whose network read fewer window channels than `net` (one saved before a
    channel existed) adapted to `net`: the first convolution's weights for the new channels,
    and their Adam moments, start at zero, so the resumed policy acts exactly as the saved one
    until PPO learns to use them. `params`: the optimizer's parameter list. Returns a copy."""
    old = policy_config_from_dict(ckpt["policy_config"]).channel_index
    new = net.cfg.channel_index
    if old == new:
        return ckpt
    if any(c not in new for c in old):
        raise ValueError(f"cannot resume: the checkpoint reads channels {old}, the net {new}")
    optimizer = {**ckpt["optimizer"], "state": dict(ckpt["optimizer"]["state"])}
    slot = next(i for i, q in enumerate(params) if q is net.trunk.conv[0].weight)
    if slot in optimizer["state"]:
        state = dict(optimizer["state"][slot])
        for name in ("exp_avg", "exp_avg_sq"):
            state[name] = _grow_channels(state[name], old, new)
        optimizer["state"][slot] = state
    return {**ckpt, "policy": _grown_policy(ckpt["policy"], old, new), "optimizer": optimizer}


# ---------------------------------------------------------------------- evaluation
@torch.no_grad()
def evaluate_policy(cfg: TrainConfig, net: EpomPolicy, world_offset: int = 0) -> dict[str, float]:
    """Deterministic rollouts (argmax) of `eval.num_envs` training-distribution worlds (the same
    ones each time with `eval.fixed_worlds`), the evaluator's loop (`vorl_trl.execution.loop`);
    docs/spec.md section 2 metrics averaged. With `eval.dynamic_obstacles`, `eval.num_envs` worlds
    at each count: the means over all, and `eval/success_rate_d<D>` per count."""
    counts = cfg.eval.dynamic_obstacles or [cfg.env.dynamic_obstacles]
    offset = 0 if cfg.eval.fixed_worlds else world_offset
    rows = [_evaluate_at(replace(cfg.env, dynamic_obstacles=int(d)), cfg, net, offset) for d in counts]
    out = {k: sum(r[k] for r in rows) / len(rows) for k in rows[0]}
    if cfg.eval.dynamic_obstacles:
        out.update({f"eval/success_rate_d{d}": r["eval/success_rate"] for d, r in zip(counts, rows, strict=True)})
    return out


def _evaluate_at(env_cfg, cfg: TrainConfig, net: EpomPolicy, world_offset: int) -> dict[str, float]:
    world = World(env_cfg, cfg.eval.num_envs, seed=cfg.eval.seed, device=cfg.device, world_offset=world_offset)
    goals = make_goal_provider(cfg.allocator, env_cfg)
    executor = RlExecutor(net=net, device=cfg.device)
    executor.reset(world)
    steps = cfg.eval.max_steps or world.T
    reached = torch.zeros((), device=world.device)
    for _ in range(steps):
        if bool(world.done.all()):
            break
        step = run_step(world, goals, executor)
        reached += (step.info.reached & step.active.unsqueeze(1)).sum()
    net.train()
    m = world.episode_metrics()
    robot_steps = (m["steps"].sum() * world.N).clamp_min(1)
    return {
        "eval/success_rate": m["success"].float().mean().item(),
        "eval/el_all": m["el_all"].float().mean().item(),
        "eval/coverage": m["coverage"].mean().item(),
        "eval/overlap": m["overlap"].mean().item(),
        "eval/collisions_per_robot_step": (m["collisions"].sum() / robot_steps).item(),
        "eval/goal_reach_rate": (reached / robot_steps).item(),
    }


def _save(cfg, ckpt_path: Path, net, optim, frames, iteration, row, best, periodic) -> dict | None:
    """An iteration's checkpoints: best.pt when evaluation `row` beats `best` (logger.keep_best),
    and when `periodic` last.pt, with a frames_<frames>.pt copy (logger.keep_checkpoints).
    Returns the best evaluation so far."""
    if cfg.logger.keep_best and "eval/success_rate" in row and _better(row, best):
        best = row
        save_checkpoint(ckpt_path.with_name("best.pt"), net, optim, frames, iteration, cfg)
    if periodic:
        save_checkpoint(ckpt_path, net, optim, frames, iteration, cfg)
        if cfg.logger.keep_checkpoints:
            save_checkpoint(ckpt_path.with_name(f"frames_{frames}.pt"), net, optim, frames, iteration, cfg)
    return best


def _best(evaluations: list[dict]) -> dict | None:
    """The best of `evaluations` by `_better` (the earliest of equals); None when empty."""
    best = None
    for row in evaluations:
        best = row if _better(row, best) else best
    return best


def _better(row: dict, best: dict | None) -> bool:
    """Whether evaluation `row` beats `best` for logger.keep_best: the higher success rate,
    then the lower el_all (an earlier evaluation wins a full tie)."""
    return best is None or (row["eval/success_rate"], -row["eval/el_all"]) > (
        best["eval/success_rate"], -best["eval/el_all"])


# ---------------------------------------------------------------------- training
def make_collector(cfg: TrainConfig, actor, start_frames: int, frames: int | None = None):
    """`Collector` (workers=1) or `MultiSyncCollector` for `frames` agent-frames (default: up to
    total_frames); frames counted in env batch entries (one world-step each) = agent-frames / N."""
    c, N = cfg.collector, cfg.env.robots
    frames = c.total_frames - start_frames if frames is None else frames
    offset = start_frames // N  # fresh world ids on resume
    env_fns = [
        functools.partial(
            make_train_env, cfg.env, cfg.policy, cfg.allocator, cfg.shaping.progress,
            c.num_envs, cfg.seed, offset + w * c.num_envs, cfg.device, cfg.shaping.metric,
            cfg.shaping.no_move,
        )
        for w in range(c.workers)
    ]  # fmt: skip
    kwargs = dict(
        frames_per_batch=c.frames_per_batch // N,
        # whole batches: the last one may overshoot total_frames
        total_frames=-(-frames // c.frames_per_batch)
        * c.frames_per_batch
        // N,
        device=cfg.device,
        exploration_type=ExplorationType.RANDOM,
        trust_policy=True,
        auto_register_policy_transforms=False,
    )
    if c.backend == "ray":
        return _ray_collector(cfg, env_fns, actor, kwargs)
    if c.workers == 1:
        # return_same_td: no clone of the whole batch per iteration (the loop reads a shallow
        # copy of the collector's buffer before the next rollout overwrites it)
        return Collector(env_fns[0](), actor, return_same_td=True, **kwargs)
    return MultiSyncCollector(env_fns, actor, cat_results="stack", **kwargs)


def _ray_collector(cfg: TrainConfig, env_fns: list, actor, kwargs: dict):
    """TorchRL's `RayCollector`: one `Collector` per worker as a Ray actor, in sync (each
    iteration stacks one batch of every worker: [workers, B, T])."""
    try:
        from torchrl.collectors.distributed import RayCollector
    except ImportError as err:  # pragma: no cover - ray is an optional extra
        raise RuntimeError("collector.backend=ray needs ray: pip install 'vorl-trl[ray]'") from err
    c = cfg.collector
    per_worker = dict(exploration_type=kwargs["exploration_type"], trust_policy=True,
                      auto_register_policy_transforms=False)  # fmt: skip
    init = {"address": c.ray_address, "ignore_reinit_error": True, "include_dashboard": False,
            "log_to_driver": False}  # fmt: skip
    if c.ray_address is None:
        init["num_cpus"] = c.workers * c.ray_cpus  # a local Ray sized for the workers
    return RayCollector(
        env_fns, actor, frames_per_batch=kwargs["frames_per_batch"],
        total_frames=kwargs["total_frames"], collector_class=Collector,
        collector_kwargs=per_worker, num_collectors=c.workers, sync=True,
        ray_init_config=init, remote_configs={"num_cpus": c.ray_cpus, "num_gpus": None},
    )  # fmt: skip


def collect(cfg: TrainConfig, actor, start_frames: int):
    """Yield collected batches until total_frames; with a curriculum, the collector's worlds
    are rebuilt with the next stage's obstacle count every `iterations_per_stage` batches."""
    stages = cfg.curriculum.dynamic_obstacles or [cfg.env.dynamic_obstacles]
    fpb, frames = cfg.collector.frames_per_batch, start_frames
    per_stage = cfg.curriculum.iterations_per_stage
    while frames < cfg.collector.total_frames:
        iteration = frames // fpb
        stage = stages[(iteration // per_stage) % len(stages)]
        left = per_stage - iteration % per_stage if len(stages) > 1 else 1 << 62
        stage_cfg = replace(cfg, env=replace(cfg.env, dynamic_obstacles=int(stage)))
        n = min(left * fpb, cfg.collector.total_frames - frames)
        collector = make_collector(stage_cfg, actor, frames, n)
        try:
            for data in collector:
                frames += data.numel() * cfg.env.robots
                yield data  # the caller updates the policy before the next batch is collected
                if cfg.collector.workers > 1 or cfg.collector.backend == "ray":
                    collector.update_policy_weights_()
        finally:  # also when the caller closes the generator
            collector.shutdown()


def train(cfg: TrainConfig, run_dir: str | Path) -> dict:
    """Run PPO; writes run_dir/{checkpoints/last.pt, metrics.json, tb/}. Returns the summary."""
    run_dir = start_run(cfg, run_dir)
    N, p = cfg.env.robots, cfg.ppo
    minibatch = min(p.minibatch_size, cfg.collector.frames_per_batch)

    net = EpomPolicy(cfg.policy).to(cfg.device)
    actor, critic, loss_module, gae, optim = _learner(net, p)

    frames, iteration, history = _restore(cfg, net, optim, run_dir)
    _set_lr(optim, p.lr)
    if frames >= cfg.collector.total_frames:
        return {"frames": frames, "iteration": iteration, "note": "nothing to do"}

    writer = open_writer(cfg.logger, run_dir, frames)
    ckpt_path = run_dir / "checkpoints" / "last.pt"
    saved = ckpt_path.is_file()
    bar = tqdm(total=cfg.collector.total_frames, initial=frames, unit="frame", unit_scale=True,
               disable=not cfg.logger.show_progress_bar(sys.stderr), dynamic_ncols=True)  # fmt: skip
    start_frames, wall0 = frames, time.perf_counter()
    best = _best([h for h in history if "eval/success_rate" in h])  # a resumed run's counts
    next_eval = _next_multiple(frames, cfg.eval.every_frames)
    next_ckpt = _next_multiple(frames, cfg.checkpoint_every())
    total_iters = (cfg.collector.total_frames - frames) // cfg.collector.frames_per_batch
    t_collect0 = time.perf_counter()
    signals = _Signals().install()
    batches = collect(cfg, actor, frames)
    while True:
        # ---- collect (a SIGTERM / Ctrl-C stops here at once: nothing was changed yet)
        data = _next_batch(batches, signals)
        if data is None:
            break
        t_collect = time.perf_counter() - t_collect0
        t_update0 = time.perf_counter()
        batch_frames = data.numel() * N
        frames += batch_frames
        iteration += 1
        if p.anneal_lr:
            _set_lr(optim, p.lr * (1.0 - (iteration - 1) / max(total_iters + iteration - 1, 1)))

        # ---- GAE on robot-level flags (the env gives ("agents", "done"/"terminated"))
        data = data.copy()  # new keys go to this copy, not into the collector's buffer
        with torch.no_grad():
            next_values(critic, data, minibatch)  # V(s_t) came with the data
            gae(data)
        row_values = _value_stats(data)
        flat = TensorDict({"agents": data.get("agents").reshape(-1)}, batch_size=[batch_frames])
        flat = flat.select(*LOSS_KEYS, *([RNN] if cfg.policy.gru else []))

        # ---- minibatch epochs (no host sync per minibatch: a non-finite loss or gradient
        # skips its step on the device, fused Adam's found_inf, and stops the run below)
        _value_head_only(net, iteration <= p.critic_warmup_iterations)
        stats, bad_loss, bad_grad = _update(loss_module, optim, flat, p, minibatch)
        if bool(bad_grad):  # one host sync per iteration
            signals.restore()
            batches.close()
            if writer is not None:
                writer.close()
            raise _diverged(bool(bad_loss), iteration, frames, ckpt_path if saved else None)
        t_update = time.perf_counter() - t_update0

        # ---- log
        row = _train_row(frames, iteration, stats, data, row_values, optim, wall0,
                         batch_frames, t_collect, t_update)  # fmt: skip
        done = frames >= cfg.collector.total_frames
        if done or (cfg.eval.every_frames and frames >= next_eval):
            t_eval0 = time.perf_counter()
            row.update(evaluate_policy(cfg, net, world_offset=iteration * cfg.eval.num_envs))
            row["time/eval_s"] = time.perf_counter() - t_eval0
            next_eval = _next_multiple(frames, cfg.eval.every_frames)
        history.append(row)
        _log_row(row, writer)
        _write_metrics(run_dir, cfg, history, frames, start_frames, wall0)
        periodic = done or frames >= next_ckpt
        best = _save(cfg, ckpt_path, net, optim, frames, iteration, row, best, periodic)
        if periodic:
            saved = True
            next_ckpt = _next_multiple(frames, cfg.checkpoint_every())
        bar.update(batch_frames)
        bar.set_postfix(
            reward=f"{row['train/reward']:.4f}", goals=f"{row['train/goal_reach_rate']:.3f}"
        )
        t_collect0 = time.perf_counter()
        if signals.received is not None:  # the iteration the signal came in is complete
            break

    signals.restore()
    batches.close()
    bar.close()
    if writer is not None:
        _write_hparams(writer, cfg, history)  # this sitting's end: the run's final state so far
        writer.close()
    save_checkpoint(ckpt_path, net, optim, frames, iteration, cfg)
    summary = _write_metrics(run_dir, cfg, history, frames, start_frames, wall0)
    return summary if signals.received is None else _interrupted(summary, signals.received)


def _learner(net: EpomPolicy, p) -> tuple:
    """(actor, critic, loss_module, gae, optim) of PPO on `net` with the PPO settings `p`."""
    actor, critic, value_head = make_actor_critic(net)
    # The loss's critic is the value head alone: it reads the hidden features that the actor
    # wrote into the minibatch when the loss evaluated the policy (one trunk pass, not two).
    loss_module = ClipPPOLoss(
        actor, value_head, clip_epsilon=p.clip_epsilon, entropy_coeff=p.entropy_coef,
        critic_coeff=p.critic_coef, loss_critic_type=p.loss_critic_type,
        normalize_advantage=p.normalize_advantage,
    )  # fmt: skip
    loss_module.set_keys(**AGENT_KEYS)
    # No value network inside GAE: V(s_t) comes with the data (the actor's value head) and the
    # loop computes V(s_t+1) once, so the trunk runs once per frame here.
    gae = GAE(gamma=p.gamma, lmbda=p.gae_lambda, value_network=None, average_gae=False)
    gae.set_keys(**{k: AGENT_KEYS[k] for k in ("advantage", "value_target", "value", "reward",
                                                "done", "terminated")})  # fmt: skip
    # fused: one kernel for all parameters (the per-tensor loop was ~7 % of an update)
    optim = torch.optim.Adam(loss_module.parameters(), lr=p.lr, fused=True)
    return actor, critic, loss_module, gae, optim


def _restore(cfg: TrainConfig, net: EpomPolicy, optim, run_dir: Path) -> tuple[int, int, list]:
    """(frames, iteration, history) to start from: `cfg.init_weights` / `cfg.resume` loaded into
    `net` and `optim` (a resumed run keeps the history points up to its checkpoint)."""
    frames, iteration, history = 0, 0, []
    if cfg.init_weights:
        load_weights(net, cfg.init_weights)
    if cfg.resume:
        ckpt = load_checkpoint(resume_checkpoint(cfg.resume))
        ckpt = grow_input_channels(ckpt, net, optim.param_groups[0]["params"])
        net.load_state_dict(ckpt["policy"])
        optim.load_state_dict(ckpt["optimizer"])
        frames, iteration = int(ckpt["frames"]), int(ckpt["iteration"])
        old = run_dir / "metrics.json"
        if old.is_file():
            history = [
                h for h in json.loads(old.read_text()).get("history", []) if h["frames"] <= frames
            ]
    return frames, iteration, history


def _update(loss_module, optim, flat: TensorDict, p, minibatch: int) -> tuple[dict, torch.Tensor, torch.Tensor]:
    """`p.epochs` epochs of minibatch steps on `flat`; (stats, bad_loss, bad_grad). No host sync
    per minibatch: a non-finite loss or gradient skips its step on the device (fused Adam's
    found_inf) and the caller stops the run."""
    batch_frames = flat.batch_size[0]
    stats: dict[str, list[torch.Tensor]] = {}
    bad_loss = torch.zeros((), dtype=torch.bool, device=flat.device)
    bad_grad = torch.zeros((), dtype=torch.bool, device=flat.device)
    for _ in range(p.epochs):
        for idx in torch.randperm(batch_frames, device=flat.device).split(minibatch):
            out = loss_module(flat[idx])
            loss = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            optim.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(
                loss_module.parameters(), p.max_grad_norm
            )
            nonfinite = ~(torch.isfinite(loss) & torch.isfinite(grad_norm))
            bad_loss |= ~torch.isfinite(loss)
            bad_grad |= nonfinite
            optim.found_inf = nonfinite.float()
            optim.step()
            for key in ("loss_objective", "loss_critic", "loss_entropy", "entropy",
                        "kl_approx", "clip_fraction", "explained_variance"):  # fmt: skip
                stats.setdefault(key, []).append(out[key].detach())
            stats.setdefault("grad_norm", []).append(grad_norm.detach())
    return stats, bad_loss, bad_grad


def _value_head_only(net: EpomPolicy, on: bool) -> None:
    """ppo.critic_warmup_iterations: while `on`, only the value head's parameters take gradients
    (trunk and policy head frozen; fused Adam skips a parameter without a gradient)."""
    for name, q in net.named_parameters():
        q.requires_grad_(not on or name.startswith("value_head."))


def _train_row(frames, iteration, stats, data, row_values, optim, wall0, batch_frames,
               t_collect, t_update) -> dict:  # fmt: skip
    """The iteration's logged row: losses, rollout and value statistics, learning rate, times."""
    row = {"frames": frames, "iteration": iteration}
    row.update({f"train/{k}": torch.stack(v).float().mean().item() for k, v in stats.items()})
    row["train/approx_kl"] = row.pop("train/kl_approx")
    row.update(_rollout_stats(data))
    row.update(row_values)
    row["train/lr"] = optim.param_groups[0]["lr"]
    row["time/collect_s"], row["time/update_s"] = t_collect, t_update
    row["time/frames_per_s"] = batch_frames / (t_collect + t_update)
    row["time/collect_frames_per_s"] = batch_frames / max(t_collect, 1e-9)
    row["time/update_frames_per_s"] = batch_frames / max(t_update, 1e-9)
    row["time/wall_s"] = time.perf_counter() - wall0
    return row


def _log_row(row: dict, writer) -> None:
    """One log line of the iteration's row, and its scalars to the run's logger (flushed)."""
    log.info(
        "iteration %d: frames=%d reward=%.4f goals=%.3f approx_kl=%.4f %.0f frames/s%s",
        row["iteration"], row["frames"], row["train/reward"], row["train/goal_reach_rate"],
        row["train/approx_kl"], row["time/frames_per_s"],
        f" eval_sr={row['eval/success_rate']:.3f}" if "eval/success_rate" in row else "",
    )  # fmt: skip
    if writer is not None:
        writer.log(row, row["frames"])  # flushed: a killed run loses no logged point


def _diverged(in_loss: bool, iteration: int, frames: int, kept: Path | None) -> TrainingDiverged:
    """The error of a non-finite loss (in_loss) or gradient; `kept`: the last good checkpoint."""
    what = "loss" if in_loss else "gradient"
    note = f"the last good checkpoint {kept} is kept" if kept else "no checkpoint was written yet"
    return TrainingDiverged(f"non-finite {what} at iteration {iteration} (frames {frames}): "
                            f"training stopped, this iteration not saved; {note}")  # fmt: skip


def _interrupted(summary: dict, received: int) -> dict:
    """The summary of a run a signal stopped."""
    return {**summary, "interrupted": signal.Signals(received).name, "signal": int(received)}


def _set_lr(optim, lr: float) -> None:
    for group in optim.param_groups:
        group["lr"] = lr


# ---------------------------------------------------------------------- helpers
def next_values(critic, data: TensorDict, chunk: int) -> None:
    """Write V(s_t+1) into ("next", "agents", "state_value") [*, T, N, 1] of collected `data`.

    Where the step did not end an episode, s_t+1 is the root observation of step t+1, whose
    value the actor wrote while collecting (same parameters): it is shifted over. The critic
    runs only on the other next-states (the rollout's last step and episode ends, where the
    collector reset the world), `chunk` robot-steps at a time.
    """
    T = data.shape[-1]
    value = data.get(VALUE)  # [*, T, N, 1]
    agents = data.get("next").get("agents")
    need = data.get(("next", "done")).reshape(-1, T).clone()  # [L, T]
    need[:, -1] = True
    out = torch.empty_like(value).view(-1, *value.shape[-3:])  # [L, T, N, 1]
    out[:, :-1] = value.reshape(out.shape)[:, 1:]
    picked = agents.reshape(-1, *agents.shape[-2:])[need]  # [K, N]
    flat = picked.reshape(-1)
    fresh = torch.cat(
        [
            critic(TensorDict({"agents": part}, batch_size=part.batch_size)).get(VALUE)
            for part in flat.split(chunk)
        ]
    )
    out[need] = fresh.view(*picked.shape, 1)
    agents.set(VALUE[1], out.view_as(value))


def _value_stats(data: TensorDict) -> dict[str, float]:
    """Mean and std of V(s_t), the value targets and the (unnormalised) GAE advantages."""
    row = {}
    for name, key in (("value", AGENT_KEYS["value"]), ("value_target", AGENT_KEYS["value_target"]),
                      ("advantage", AGENT_KEYS["advantage"])):  # fmt: skip
        x = data.get(key).float()
        row[f"train/{name}_mean"], row[f"train/{name}_std"] = x.mean().item(), x.std().item()
    return row


def _write_hparams(writer, cfg: TrainConfig, history: list[dict]) -> None:
    """The run's hyperparameters (the flattened config) with its last metrics (`loggers.RunLogger
    .hparams`: replacing an earlier sitting's), so that the jobs of a sweep compare in
    TensorBoard's HParams tab."""
    last = history[-1] if history else {}
    last_eval = next((h for h in reversed(history) if "eval/success_rate" in h), {})
    metrics = {k: v for k, v in {**last, **last_eval}.items()
               if k in ("train/reward", "train/episode_reward", "eval/success_rate", "eval/el_all")}
    writer.hparams(flat_params(asdict(cfg)), metrics, int(last.get("frames", 0)))


def _rollout_stats(data: TensorDict) -> dict[str, float]:
    """Per-robot reward, goal-reach rate (goals reached per robot-step) and finished episodes
    (their return, success and length in steps)."""
    nxt = data.get("next")
    reward = nxt.get(("agents", "reward"))
    row = {
        "train/reward": reward.mean().item(),
        "train/goal_reach_rate": nxt.get(("agents", "reached")).float().mean().item(),
    }
    done = nxt.get("done").squeeze(-1)  # [B, T]
    if bool(done.any()):
        ep_reward = nxt.get(EPISODE_REWARD)[done]  # [E, N, 1]
        row["train/episode_reward"] = ep_reward.mean().item()
        row["train/episode_success"] = nxt.get("terminated").squeeze(-1)[done].float().mean().item()
        row["train/episode_length"] = nxt.get("step_count").squeeze(-1)[done].float().mean().item()
        row["train/episodes"] = float(done.sum().item())
    return row


def _set_threads(n: int) -> None:
    """torch intra-op threads and the env's numba kernels' threads, on one libgomp team
    (env.threads.use_threads; both would otherwise stall at their barriers whenever another
    process holds a core)."""
    from vorl_trl.env.threads import use_threads

    use_threads(n, layer="omp")


def _next_multiple(frames: int, every: int) -> int:
    return (frames // every + 1) * every if every > 0 else 1 << 62


def start_run(cfg, run_dir: str | Path) -> Path:
    """The start of a training sitting (PPO and DQN alike): `cfg` validated, the threads set
    and torch's global generator seeded by `cfg.seed`. Returns run_dir as a Path."""
    cfg.validate()
    if cfg.threads:
        _set_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    return Path(run_dir)


def open_writer(logger_cfg, run_dir: Path, step: int):
    """The run's metric logger (`vorl_trl.loggers.RunLogger` of `logger.backend`, files in
    run_dir/tb), None with `logger.tensorboard=false`. A resumed run (`step` > 0: its
    checkpoint's step) drops the points the interrupted run logged after that checkpoint."""
    if not logger_cfg.tensorboard:
        return None
    from vorl_trl.loggers import RunLogger

    return RunLogger(logger_cfg.backend, run_dir, "tb", resume_step=step)


def _next_batch(batches, signals: _Signals) -> TensorDict | None:
    """The collector's next batch; None when it has ended or a signal stopped it."""
    signals.collecting = True
    try:
        return next(batches)
    except StopIteration:
        return None
    except Exception as err:
        if signals.stopped(err):
            return None
        raise
    finally:
        signals.collecting = False


class TrainingDiverged(RuntimeError):
    """A non-finite loss or gradient: the run stops, its last good checkpoint kept."""


class _Stop(Exception):
    """Raised by the signal handler while the collector runs."""


class _Signals:
    """SIGTERM / SIGINT during training: `received` is set; while `collecting`, the handler
    raises _Stop (the weights are untouched then); otherwise the iteration finishes first.
    A second signal interrupts at once (KeyboardInterrupt, no checkpoint)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.collecting = False
        self._old: dict = {}

    def install(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.received is not None:
            raise KeyboardInterrupt
        self.received = signum
        if self.collecting:
            raise _Stop

    def stopped(self, err: BaseException) -> bool:
        """Whether err comes from the handler's _Stop: itself, or an error that C code (a numba
        dispatcher the signal arrived in) raised because of it, _Stop in its cause chain."""
        while self.received is not None and err is not None:
            if isinstance(err, _Stop):
                return True
            err = err.__cause__ or err.__context__
        return False

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


def _write_metrics(
    run_dir: Path,
    cfg: TrainConfig,
    history: list[dict],
    frames: int,
    start_frames: int,
    wall0: float,
) -> dict:
    """metrics.json: the config, every iteration's row and a summary of the last one."""
    wall = time.perf_counter() - wall0
    last = history[-1] if history else {}
    summary = {
        "frames": frames,
        "frames_unit": "agent-frames (robot-steps)",
        "iterations": last.get("iteration", 0),
        "wall_s_this_sitting": wall,
        "frames_per_s_this_sitting": (frames - start_frames) / max(wall, 1e-9),
        "last": last,
    }
    last_eval = next((h for h in reversed(history) if "eval/success_rate" in h), None)
    if last_eval is not None:
        summary["last_eval"] = {k: v for k, v in last_eval.items() if k.startswith("eval/")}
    run_dir.mkdir(parents=True, exist_ok=True)
    payload = {"summary": summary, "config": asdict(cfg), "history": history}
    tmp = run_dir / "metrics.json.tmp"
    tmp.write_text(json.dumps(payload, indent=1))
    tmp.replace(run_dir / "metrics.json")
    return summary
