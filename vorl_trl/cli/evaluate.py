"""`vorl-eval`: evaluate one setting (conf/eval.yaml) and write its files into the Hydra run dir.

    vorl-eval env.size=80 env.robots=16 env.dynamic_obstacles=16 runs=100 record=2
    vorl-eval -m env.dynamic_obstacles=8,16,32,64      # one run dir per setting

Bad input (a misspelt key, a wrong type, an unknown group option, an invalid value) fails before
any work with one line `vorl-eval: error: ...` on stderr and exit code 2.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vorl_trl import __version__
from vorl_trl.cli.config import explain_config_error, precheck, register_configs
from vorl_trl.env.config import ConfigError
from vorl_trl.evaluation.runner import evaluate

PROG = "vorl-eval"
CONF_DIR = str(Path(__file__).resolve().parents[2] / "conf")  # the repository's conf/

register_configs()


def _fail(message: str) -> None:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    sys.exit(2)


@hydra.main(config_path=CONF_DIR, config_name="eval", version_base="1.3")
def _run(cfg: DictConfig) -> None:
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        typed = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        _fail(explain_config_error(err) or str(err).splitlines()[0])
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    try:
        row = evaluate(typed, out_dir)
    except ConfigError as err:
        _fail(str(err))
    print(
        f"{PROG} {__version__}: {row['setting']} runs={row['runs']} sr={row['sr_mean']:.3f} "
        f"el_all={row['el_all_mean']:.1f} wall={row['wall_s']:.1f}s -> {out_dir}"
    )


def main() -> None:
    message = precheck(CONF_DIR, "eval", sys.argv[1:])
    if message:
        _fail(message)
    _run()


if __name__ == "__main__":
    main()
