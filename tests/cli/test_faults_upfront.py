"""Faults found before any work: every loaded tensor (policy, gate, MATS-LP prior, DQN weights,
a resumed or `init_weights=` checkpoint) checked finite and of its network's shapes and dtypes,
and every field of every command (`vorl-probe` and `vorl-pretrain-gate` on the same footing as
the others) validated before the run dir exists. Each case: exit 2, one line naming the file and
the tensor (or the field), no traceback, no run dir. The CLIs run in-process."""

from __future__ import annotations

import sys
from dataclasses import asdict
from pathlib import Path

import pytest
import torch

from vorl_trl.cli import evaluate as eval_cli
from vorl_trl.cli import pretrain_gate as gate_cli
from vorl_trl.cli import probe as probe_cli
from vorl_trl.cli import train as train_cli
from vorl_trl.cli import train_dhc as dhc_cli
from vorl_trl.execution.dhc import default_checkpoint as dhc_checkpoint
from vorl_trl.execution.policy import EpomPolicy, PolicyConfig, default_checkpoint
from vorl_trl.integrity import save_atomic

TINY = ["env=tiny", "runs=2", "progress=false"]
ASSETS = default_checkpoint().parent
TRAIN = ["env.size=16", "env.robots=4", "env.dynamic_obstacles=2", "collector.total_frames=1024",
         "collector.frames_per_batch=1024", "collector.num_envs=4", "logger.progress_bar=false"]  # fmt: skip
PROBE = ["env.size=12", "env.robots=2", "env.dynamic_obstacles=2", "worlds=1", "progress=false"]


def _policy(**change) -> dict:
    ckpt = torch.load(default_checkpoint(), map_location="cpu", weights_only=True)
    return {"policy": dict(ckpt["policy"]), "policy_config": ckpt["policy_config"], **change}


def _files(tmp: Path) -> dict[str, Path]:
    f: dict[str, Path] = {}
    first = "trunk.conv.0.weight"

    def policy(name: str, edit) -> None:
        ckpt = _policy()
        edit(ckpt["policy"])
        f[name] = save_atomic(
            ckpt, tmp / f"{name}.pt"
        )  # a valid digest: only the new checks see it

    policy("nan_policy", lambda p: p[first].view(-1)[3:5].fill_(float("nan")))
    policy(
        "inf_policy",
        lambda p: p.__setitem__(
            "head.bias" if "head.bias" in p else first,
            p.get("head.bias", p[first]).clone().fill_(float("inf")),
        ),
    )
    policy("shape_policy", lambda p: p.__setitem__(first, p[first][:, :, :2, :2].clone()))
    policy("dtype_policy", lambda p: p.__setitem__(first, p[first].double()))
    policy("list_policy", lambda p: p.__setitem__(first, p[first].tolist()))
    policy("missing_policy", lambda p: p.pop(first))
    policy("extra_policy", lambda p: p.__setitem__("trunk.extra.weight", torch.zeros(3)))

    gate = torch.load(ASSETS / "gate_warm_vorl.pt", map_location="cpu", weights_only=True)

    def gate_file(name: str, **entries) -> None:
        f[name] = save_atomic({"w": gate["w"], "b": gate["b"], "features": gate["features"],
                               "meta": {}, **entries}, tmp / f"{name}.pt")  # fmt: skip

    gate_file("nan_gate", w=torch.full_like(gate["w"], float("nan")))
    gate_file("short_gate", w=gate["w"][:5].clone())
    gate_file("int_gate", w=gate["w"].round().int())
    gate_file("list_gate", b=[0.5])
    gate_file("wide_bias_gate", b=torch.zeros(2))
    gate_file("inf_bias_gate", b=torch.tensor(float("-inf")))

    prior = _policy()
    prior["policy"][first] = prior["policy"][first].clone().fill_(float("nan"))
    f["nan_prior"] = save_atomic(prior, tmp / "nan_prior.pt")

    dhc = torch.load(dhc_checkpoint("dhc"), map_location="cpu", weights_only=True)
    dhc.pop("digest", None)
    key = next(k for k, v in dhc["policy"].items() if v.is_floating_point() and v.dim() > 1)
    f["nan_dhc"] = save_atomic({**dhc, "policy": {**dhc["policy"], key: dhc["policy"][key] * float("nan")}},
                               tmp / "nan_dhc.pt")  # fmt: skip
    f["shape_dhc"] = save_atomic({**dhc, "policy": {**dhc["policy"], key: dhc["policy"][key][:1].clone()}},
                                 tmp / "shape_dhc.pt")  # fmt: skip
    f["config_dhc"] = save_atomic(
        {**dhc, "net_config": {**dhc["net_config"], "wings": 2}}, tmp / "config_dhc.pt"
    )

    # a vorl-train checkpoint (weights, optimizer, counters, config) whose weights are NaN
    net = EpomPolicy(PolicyConfig())
    state = {k: v.clone() for k, v in net.state_dict().items()}
    state[first].fill_(float("nan"))
    f["nan_resume"] = save_atomic({"policy": state, "optimizer": torch.optim.Adam(net.parameters()).state_dict(),
                                   "frames": 1024, "iteration": 1, "config": {"seed": 0},
                                   "policy_config": asdict(net.cfg)}, tmp / "nan_resume.pt")  # fmt: skip
    small = EpomPolicy(PolicyConfig(hidden=16))
    f["small_weights"] = save_atomic({"policy": small.state_dict(), "policy_config": asdict(small.cfg)},
                                     tmp / "small_weights.pt")  # fmt: skip
    f["text"] = tmp / "text.pt"
    f["text"].write_text("not a checkpoint\n")
    return f


# (command, arguments, words the one line must hold); {name}: a file of `_files`
CASES = [
    # ---- loaded tensors: finite, shapes, dtypes, types (one line naming the file and the tensor)
    (
        "eval",
        [*TINY, "executor=rl", "executor.checkpoint={nan_policy}"],
        ["nan_policy.pt", "trunk.conv.0.weight", "non-finite"],
    ),
    (
        "eval",
        [*TINY, "executor=rl", "executor.checkpoint={inf_policy}"],
        ["inf_policy.pt", "non-finite"],
    ),
    (
        "eval",
        [*TINY, "executor=rl", "executor.checkpoint={shape_policy}"],
        ["shape_policy.pt", "trunk.conv.0.weight", "shape"],
    ),
    (
        "eval",
        [*TINY, "executor=rl", "executor.checkpoint={dtype_policy}"],
        ["dtype_policy.pt", "trunk.conv.0.weight", "float64"],
    ),
    (
        "eval",
        [*TINY, "executor=rl", "executor.checkpoint={list_policy}"],
        ["list_policy.pt", "trunk.conv.0.weight", "not a tensor"],
    ),
    (
        "eval",
        [*TINY, "executor=rl", "executor.checkpoint={missing_policy}"],
        ["missing_policy.pt", "trunk.conv.0.weight"],
    ),
    (
        "eval",
        [*TINY, "executor=rl", "executor.checkpoint={extra_policy}"],
        ["extra_policy.pt", "trunk.extra.weight"],
    ),
    (
        "eval",
        [*TINY, "executor=hybrid", "gate.checkpoint={nan_gate}"],
        ["nan_gate.pt", "tensor w", "non-finite"],
    ),
    (
        "eval",
        [*TINY, "executor=hybrid", "gate.checkpoint={short_gate}"],
        ["short_gate.pt", "w has shape (5,)"],
    ),
    (
        "eval",
        [*TINY, "executor=hybrid", "gate.checkpoint={int_gate}"],
        ["int_gate.pt", "w is torch.int32"],
    ),
    (
        "eval",
        [*TINY, "executor=hybrid", "gate.checkpoint={list_gate}"],
        ["list_gate.pt", "b is a list"],
    ),
    (
        "eval",
        [*TINY, "executor=hybrid", "gate.checkpoint={wide_bias_gate}"],
        ["wide_bias_gate.pt", "b has shape (2,)"],
    ),
    (
        "eval",
        [*TINY, "executor=hybrid", "gate.checkpoint={inf_bias_gate}"],
        ["inf_bias_gate.pt", "tensor b", "non-finite"],
    ),
    (
        "eval",
        [*TINY, "executor=mats_lp", "executor.checkpoint={nan_prior}"],
        ["nan_prior.pt", "non-finite"],
    ),
    (
        "eval",
        [*TINY, "executor=dhc", "executor.checkpoint={nan_dhc}"],
        ["nan_dhc.pt", "non-finite"],
    ),
    (
        "eval",
        [*TINY, "executor=dhc", "executor.checkpoint={shape_dhc}"],
        ["shape_dhc.pt", "has shape"],
    ),
    (
        "eval",
        [*TINY, "executor=dhc", "executor.checkpoint={config_dhc}"],
        ["config_dhc.pt", "net_config"],
    ),
    (
        "train",
        [*TRAIN, "resume={nan_resume}"],
        ["resume=", "nan_resume.pt", "trunk.conv.0.weight", "non-finite"],
    ),
    (
        "train",
        [*TRAIN, "init_weights={nan_policy}"],
        ["init_weights=", "nan_policy.pt", "non-finite"],
    ),
    (
        "train",
        [*TRAIN, "init_weights={shape_policy}"],
        ["init_weights=", "shape_policy.pt", "shape"],
    ),
    (
        "train",
        [*TRAIN, "init_weights={small_weights}"],
        ["init_weights=", "another network", "policy.hidden"],
    ),
    ("train", [*TRAIN, "init_weights={text}"], ["init_weights=", "text.pt", "not a readable"]),
    (
        "train",
        [*TRAIN, "init_weights=/nowhere/w.pt"],
        ["init_weights=/nowhere/w.pt", "no such file"],
    ),
    (
        "pretrain",
        ["env=tiny", "checkpoint={nan_policy}"],
        ["checkpoint=", "nan_policy.pt", "non-finite"],
    ),
    ("pretrain", ["env=tiny", "checkpoint={text}"], ["checkpoint=", "text.pt", "not a readable"]),
    ("pretrain", ["env=tiny", "checkpoint=/nowhere/p.pt"], ["checkpoint=/nowhere/p.pt"]),
    ("probe", [*PROBE, "checkpoint={nan_policy}"], ["checkpoint=", "nan_policy.pt", "non-finite"]),
    ("probe", [*PROBE, "checkpoint=/nowhere/p.pt"], ["checkpoint=/nowhere/p.pt"]),
    # ---- every field before the run dir exists
    ("train", [*TRAIN, "eval.seed=-1"], ["eval.seed=-1"]),
    ("train", [*TRAIN, "allocator=coupled", "allocator.sigma_x=0"], ["allocator.sigma_x", "0"]),
    ("train", [*TRAIN, "resume_allow=[ppo.lr]"], ["resume_allow", "resume="]),
    ("dhc", ["resume_allow=[dqn.lr]"], ["resume_allow", "resume="]),
    ("eval", [*TINY, "resume_allow=[seed]"], ["resume_allow", "resume="]),
    (
        "pretrain",
        ["env=tiny", "output=/proc/vorl-nowhere/gate.pt"],
        ["output=", "not a writable directory"],
    ),
    (
        "pretrain",
        ["env=tiny", "reactive=random", "checkpoint={text}"],
        ["checkpoint=", "reactive=rl"],
    ),
    (
        "pretrain",
        ["env=tiny", "allocator=coupled", "allocator.sigma_x=0"],
        ["allocator.sigma_x", "0"],
    ),
    ("probe", [*PROBE, "worlds=0"], ["worlds", "0"]),
    ("probe", [*PROBE, "fit=nope"], ["fit", "nope"]),
    ("probe", [*PROBE, "seed=-1"], ["seed", "-1"]),
    ("probe", [*PROBE, "w_dist=nan"], ["w_dist", "nan"]),
    ("probe", [*PROBE, "l2=-1"], ["l2", "-1"]),
    ("probe", [*PROBE, "folds=1"], ["folds", "1"]),
    ("probe", [*PROBE, "env.sise=3"], ["env.sise"]),
    ("probe", [*PROBE, "device=tpu"], ["device", "tpu"]),
    ("probe", [*PROBE, "dynamic_obstacles=[-1]"], ["dynamic_obstacles", "-1"]),
    ("probe", [*PROBE, "allocator=coupled", "allocator.lambda0=nan"], ["allocator.lambda0", "nan"]),
    (
        "probe",
        [*PROBE, "hydra.run.dir=/proc/vorl-nowhere/run"],
        ["/proc/vorl-nowhere/run", "cannot be written"],
    ),
]
PROGS = {
    "eval": ("vorl-eval", eval_cli.main),
    "train": ("vorl-train", train_cli.main),
    "dhc": ("vorl-train-dhc", dhc_cli.main),
    "pretrain": ("vorl-pretrain-gate", gate_cli.main),
    "probe": ("vorl-probe", probe_cli.main),
}


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory):
    return _files(tmp_path_factory.mktemp("faults"))


@pytest.mark.parametrize("prog, args, words", CASES, ids=[f"{c[0]} {c[1][-1]}" for c in CASES])
def test_faults_upfront__one_line_exit_2_and_no_run_dir(prog, args, words, bad_files, tmp_path,
                                                        monkeypatch, capsys):  # fmt: skip
    run = tmp_path / "run"
    name, main = PROGS[prog]
    args = [a.format(**{k: str(v) for k, v in bad_files.items()}) for a in args]
    if not any(a.startswith("hydra.run.dir=") for a in args):
        args.append(f"hydra.run.dir={run}")
    monkeypatch.setattr(sys, "argv", [name, *args])
    with pytest.raises(SystemExit) as exc:
        main()
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert exc.value.code == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"{name}: error: "), err
    assert "Traceback" not in err
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert not run.exists(), sorted(run.rglob("*"))


def test_faults_upfront__the_shipped_files_pass_every_check():
    """The checks refuse only damaged files: every shipped weight file loads."""
    from vorl_trl.execution.dhc import load_dhc_net
    from vorl_trl.execution.gate import load_gate
    from vorl_trl.execution.policy import load_policy

    load_policy()
    load_policy(ASSETS / "mats_lp_prior.pt")
    load_dhc_net(None, "dhc")
    load_dhc_net(None, "pico")
    gate = torch.load(ASSETS / "gate_warm_vorl.pt", weights_only=True)
    w, b, _ = load_gate(ASSETS / "gate_warm_vorl.pt", tuple(gate["features"]))
    assert w.shape == (len(gate["features"]),) and b.shape == ()


def test_faults_upfront__a_non_finite_gate_fit_is_not_written(tmp_path):
    from vorl_trl.training.gate_fit import save_gate

    with pytest.raises(ValueError, match="non-finite"):
        save_gate(tmp_path / "g.pt", torch.tensor([float("nan")] * 8), torch.tensor(0.0), {})
    assert not list(tmp_path.iterdir())
