"""Bad input across the CLIs and `make_env`: one line naming the field and the value, exit code
2 (or ConfigError), no traceback, nothing written into the run dir. The CLIs run in-process."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from vorl_trl.cli import animate as animate_cli
from vorl_trl.cli import bench as bench_cli
from vorl_trl.cli import evaluate as eval_cli
from vorl_trl.cli import pretrain_gate as gate_cli
from vorl_trl.cli import train as train_cli
from vorl_trl.env import RewardConfig, make_env
from vorl_trl.errors import ConfigError
from vorl_trl.execution.policy import EpomPolicy, PolicyConfig, default_checkpoint
from vorl_trl.integrity import save_atomic

TINY = ["env=tiny", "runs=2", "progress=false", "executor=random", "allocator=nearest"]
HYBRID = [*TINY, "executor=hybrid"]


def _files(tmp: Path) -> dict[str, Path]:
    """The bad files the cases name (made once per test)."""
    f = {}
    f["text"] = tmp / "text.pt"
    f["text"].write_text("this is not a checkpoint\n")
    f["empty"] = tmp / "empty.pt"
    f["empty"].write_bytes(b"")
    f["dir"] = tmp / "adir"
    f["dir"].mkdir()
    f["chars"] = tmp / "chars.map"
    f["chars"].write_text("type octile\nheight 3\nwidth 8\nmap\n........\n...X....\n........\n")
    f["long"] = tmp / "long.map"
    f["long"].write_text("type octile\nheight 3\nwidth 8\nmap\n........\n.........\n........\n")
    f["negative"] = tmp / "negative.map"
    f["negative"].write_text("type octile\nheight -3\nwidth 8\nmap\n")
    f["split"] = tmp / "split.map"  # a free cell walled off in the corner
    f["split"].write_text("type octile\nheight 8\nwidth 8\nmap\n" + ".@......\n@@......\n"
                          + "........\n" * 6)  # fmt: skip
    f["npy"] = tmp / "array.npy"
    np.save(f["npy"], np.zeros(3))
    f["notnpz"] = tmp / "episode.npz"
    f["notnpz"].write_bytes(b"PK\x03\x04 this is no zip")
    # a policy checkpoint with one weight's bytes changed after it was written
    ckpt = torch.load(default_checkpoint(), map_location="cpu", weights_only=True)
    f["flipped"] = save_atomic({k: ckpt[k] for k in ("policy", "policy_config")}, tmp / "flip.pt")
    raw = bytearray(f["flipped"].read_bytes())
    weight = ckpt["policy"]["trunk.conv.0.weight"].contiguous().numpy().tobytes()
    at = bytes(raw).find(weight[:64])
    assert at > 0
    raw[at + 2] ^= 0x40
    raw[at + 3] ^= 0x12
    f["flipped"].write_bytes(bytes(raw))
    # a training checkpoint of another network (hidden 16, not the policy group's 128)
    small = EpomPolicy(PolicyConfig(hidden=16))
    optim = torch.optim.Adam(small.parameters())
    from dataclasses import asdict

    f["other_arch"] = save_atomic({"policy": small.state_dict(), "optimizer": optim.state_dict(),
                                   "frames": 1024, "iteration": 1, "config": {},
                                   "policy_config": asdict(small.cfg)}, tmp / "other.pt")  # fmt: skip
    # weights that do not fit the network their own policy_config describes
    f["mismatch"] = save_atomic({"policy": small.state_dict(), "policy_config": asdict(PolicyConfig())},
                                tmp / "mismatch.pt")  # fmt: skip
    return f


# (CLI, arguments, words the one line must hold); {name} is a file of `_files`, {run} the run dir
CASES = [
    ("eval", [*HYBRID, "gate.lr=nan"], ["gate.lr", "nan"]),
    ("eval", [*TINY, "allocator=coupled", "allocator.lambda0=nan"], ["allocator.lambda0", "nan"]),
    ("eval", [*TINY, "allocator=coupled", "allocator.sigma_x=0"], ["allocator.sigma_x", "0"]),
    ("eval", [*TINY, "env.reward.step=nan"], ["env.reward.step", "nan"]),
    ("eval", [*TINY, "env.speed=inf"], ["env.speed", "inf"]),
    ("eval", [*TINY, "env.p_occ=-inf"], ["env.p_occ", "-inf"]),
    ("eval", [*TINY, "seed=-1"], ["seed", "-1"]),
    ("eval", [*TINY, f"seed={2**70}"], ["seed", str(2**70)]),
    ("eval", [*TINY, "runs=0"], ["runs", "0"]),
    ("eval", [*TINY, "runs=100000000000"], ["runs=100000000000", "GiB"]),
    ("eval", [*TINY, "env.size=100000"], ["env.size=100000", "too large"]),
    ("eval", [*TINY, "env.size=4"], ["env.size=4", "nothing to explore"]),
    ("eval", [*HYBRID, "gate.window=0"], ["gate.window", "0"]),
    ("eval", [*HYBRID, "gate.tau_low=0.9", "gate.tau_high=0.5"], ["gate.tau_low", "0.9"]),
    ("eval", [*HYBRID, "gate.weights=[1,2]"], ["gate.weights", "2"]),
    ("eval", [*TINY, "record=-1"], ["record", "-1"]),
    ("eval", [*TINY, "runs=abc"], ["runs", "abc"]),
    ("eval", [*TINY, "env.sise=3"], ["env.sise"]),
    ("eval", [*TINY, "device=tpu"], ["device", "tpu"]),
    ("eval", [*TINY, "env.map=nowhere.map"], ["env.map", "nowhere.map"]),
    ("eval", [*TINY, "env.map={chars}"], ["'X'", "row 1", "column 3"]),
    ("eval", [*TINY, "env.map={long}"], ["row 1", "9 cells", "width 8"]),
    ("eval", [*TINY, "env.map={negative}"], ["negative.map", "height"]),
    ("eval", [*TINY, "env.map={split}", "env.map_components=error"], ["split.map", "1 free cells"]),
    ("eval", [*TINY, "env.map_components=some"], ["env.map_components", "some"]),
    (
        "eval",
        [*TINY, "executor=rl", "executor.checkpoint={run}/../none.pt"],
        ["none.pt", "no such file"],
    ),
    ("eval", [*TINY, "executor=rl", "executor.checkpoint={text}"], ["text.pt", "not a readable"]),
    ("eval", [*TINY, "executor=rl", "executor.checkpoint={empty}"], ["empty.pt", "empty"]),
    ("eval", [*TINY, "executor=rl", "executor.checkpoint={flipped}"], ["flip.pt", "digest"]),
    # weights of another network: the loader names its file (no search of traceback frames)
    ("eval", [*TINY, "executor=rl", "executor.checkpoint={mismatch}"], ["mismatch.pt", "has shape"]),
    ("eval", [*TINY, "+experiment=smoke", "experiment.scale=0"], ["experiment.scale", "0"]),
    ("eval", ["-m", *TINY, "env.p_occ=0.3,1.5,0.2"], ["job env.p_occ=1.5:", "p_occ"]),
    (
        "eval",
        [*TINY, "hydra.run.dir=/proc/vorl-nowhere/run"],
        ["/proc/vorl-nowhere/run", "cannot be written"],
    ),
    ("train", ["ppo.lr=nan"], ["ppo.lr", "nan"]),
    ("train", ["ppo.entropy_coef=nan"], ["ppo.entropy_coef", "nan"]),
    ("train", ["ppo.clip_epsilon=-0.2"], ["ppo.clip_epsilon", "-0.2"]),
    ("train", ["env.reward.step=nan"], ["env.reward.step", "nan"]),
    ("train", ["shaping.progress=inf"], ["shaping.progress", "inf"]),
    ("train", ["logger.checkpoint_every_frames=0"], ["logger.checkpoint_every_frames", "0"]),
    ("train", ["resume={run}/../missing.pt"], ["resume=", "missing.pt"]),
    ("train", ["resume={dir}"], ["resume=", "adir", "directory"]),
    ("train", ["resume={text}"], ["resume=", "text.pt", "not a readable"]),
    ("train", ["resume={empty}"], ["resume=", "empty.pt", "empty"]),
    ("train", ["resume={other_arch}"], ["resume=", "other.pt", "does not fit"]),
    ("train", ["seed=20000"], ["seed", "10000"]),
    ("pretrain", ["worlds=0"], ["worlds", "0"]),
    ("pretrain", ["batches=-1"], ["batches", "-1"]),
    ("pretrain", ["gate.lr=nan"], ["gate.lr", "nan"]),
    ("pretrain", ["seed=-5"], ["seed", "-5"]),
    ("bench", ["--batch", "-4"], ["--batch", "-4"]),
    ("bench", ["--size", "0"], ["--size", "0"]),
    ("bench", ["--seconds", "nan"], ["--seconds", "nan"]),
    ("bench", ["--mode", "network", "--set", "policy.hidden=0"], ["policy.hidden"]),
    ("bench", ["--mode", "network", "--set", "nokey=1"], ["nokey"]),
    ("animate", ["{text}"], ["text.pt", "not an episode record"]),
    ("animate", ["{npy}"], ["array.npy", "not an episode record"]),
    ("animate", ["{notnpz}"], ["episode.npz", "not an episode record"]),
]
PROGS = {
    "eval": ("vorl-eval", eval_cli.main, True),
    "train": ("vorl-train", train_cli.main, True),
    "pretrain": ("vorl-pretrain-gate", gate_cli.main, True),
    "bench": ("vorl-bench", bench_cli.main, False),
    "animate": ("vorl-animate", animate_cli.main, False),
}


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory):
    return _files(tmp_path_factory.mktemp("bad"))


def test_bad_input__the_table_has_at_least_40_cases():
    assert len(CASES) + len(MAKE_ENV_CASES) >= 40


@pytest.mark.parametrize("prog, args, words", CASES, ids=[" ".join(c[1][-2:]) for c in CASES])
def test_bad_input__cli_fails_with_one_line_exit_2_and_writes_nothing(
    prog, args, words, bad_files, tmp_path, monkeypatch, capsys
):
    run = tmp_path / "run"
    name, main, hydra = PROGS[prog]
    args = [a.format(run=run, **{k: str(v) for k, v in bad_files.items()}) for a in args]
    if hydra and not any(a.startswith("hydra.run.dir=") for a in args):
        args.append(f"hydra.{'sweep' if '-m' in args else 'run'}.dir={run}")
    monkeypatch.setattr(sys, "argv", [name, *args])
    with pytest.raises(SystemExit) as exc:
        main(None) if not hydra else main()
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert exc.value.code == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"{name}: error: "), err
    assert "Traceback" not in err
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert not run.exists() or not any(run.iterdir()), sorted(run.rglob("*"))


MAKE_ENV_CASES = [
    (dict(size="40"), ["env.size", "'40'"]),
    (dict(size=40.0), ["env.size", "40.0"]),
    (dict(size=0), ["env.size=0"]),
    (dict(size=-3), ["env.size=-3"]),
    (dict(size=4), ["env.size=4"]),  # 4 robots + 8 obstacles do not fit, or nothing to explore
    (dict(size=4, dynamic_obstacles=0), ["env.size=4", "nothing to explore"]),
    (dict(robots=0), ["env.robots", "0"]),
    (dict(robots=2.5), ["env.robots", "2.5"]),
    (dict(robots="4"), ["env.robots", "'4'"]),
    (dict(dynamic_obstacles=-1), ["env.dynamic_obstacles", "-1"]),
    (dict(batch_size=0), ["batch_size", "0"]),
    (dict(batch_size=-4), ["batch_size", "-4"]),
    (dict(batch_size="4"), ["batch_size", "'4'"]),
    (dict(batch_size=2.0), ["batch_size", "2.0"]),
    (dict(seed=-1), ["seed", "-1"]),
    (dict(seed=2**64), ["seed", str(2**64)]),
    (dict(seed=1.5), ["seed", "1.5"]),
    (dict(seed="7"), ["seed", "'7'"]),
    (dict(sizee=30), ["sizee"]),
    (dict(speed=float("nan")), ["env.speed", "nan"]),
    (dict(reward=RewardConfig(step=float("nan"))), ["env.reward.step", "nan"]),
    (
        dict(static_map=np.zeros((2, 2), dtype=bool), robots=1, dynamic_obstacles=0),
        ["static_map", "2x2", "nothing to explore"],
    ),
    (dict(static_map=np.ones((9, 9), dtype=bool)), ["static_map", "no free cell"]),
]


@pytest.mark.parametrize(
    "kwargs, words", MAKE_ENV_CASES, ids=[str(sorted(c[0])) for c in MAKE_ENV_CASES]
)
def test_bad_input__make_env_raises_one_line_config_error(kwargs, words):
    with pytest.raises(ConfigError) as err:
        make_env(**kwargs)
    line = str(err.value)
    assert "\n" not in line
    for word in words:
        assert word in line, (word, line)


def test_bad_input__a_seed_above_2_32_names_other_worlds_than_its_low_bits():
    """Seeds no longer wrap at 2^32: seed 4294977296 = 2^32 + 10000 is not seed 10000."""
    low = make_env(size=12, robots=2, dynamic_obstacles=2, batch_size=2, seed=10_000)
    high = make_env(size=12, robots=2, dynamic_obstacles=2, batch_size=2, seed=2**32 + 10_000)
    assert not torch.equal(low.world.static, high.world.static)
