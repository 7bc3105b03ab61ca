"""Metric logs through TorchRL's loggers (`torchrl.record.loggers`), for training and evaluation.

Backends: `tensorboard` (the default; the `tensorboard` package is a dependency), `csv` (always
available: TorchRL's CSVLogger, plain files), `wandb` and `mlflow` when those packages are
installed. Every command logs under the same tags: `train/`, `time/` and `eval/` scalars, the
evaluation metrics as `EVAL_TAGS` names them (training's periodic evaluation, `vorl-eval`, and
`vorl-report`'s summary of a training sweep alike).

The HParams of a run are written once per sitting, at its end, with the metrics of that moment;
a resumed run's next sitting replaces them (TensorBoard: the `hparams/` run beside the scalars;
CSV: `texts/hparams0.txt`), so they always show the run's final state. A resumed run also drops
the scalars the interrupted sitting logged after the checkpoint it resumes from (TensorBoard's
purge step; CSV: the rows past it).

Checking a backend name imports nothing heavy; building a logger imports TorchRL.
"""

from __future__ import annotations

import csv
import importlib.util
import math
import shutil
from pathlib import Path
from typing import Any

from vorl_trl.errors import ConfigError

BACKENDS = ("tensorboard", "csv", "wandb", "mlflow")
_NEEDS = {"tensorboard": "tensorboard", "wandb": "wandb", "mlflow": "mlflow"}  # backend -> package

# The tag of each evaluation metric (metrics.json's aggregate key -> tag), in every command.
EVAL_TAGS = {
    "success": "eval/success_rate",
    "el_success": "eval/el_success",
    "el_all": "eval/el_all",
    "overlap": "eval/overlap",
    "final_coverage": "eval/coverage",
    "collisions": "eval/collisions",
    "blocked": "eval/blocked",
    "recoveries": "eval/recoveries",
    "switches": "eval/switches",
}
COVERAGE_CURVE = "eval/coverage_t"  # vorl-eval: the mean coverage after each step t (step = t)


def check_backend(backend: str, what: str = "logger.backend") -> str:
    """`backend` if it names a logger that can run here; ConfigError (one line) otherwise."""
    if backend not in BACKENDS:
        raise ConfigError(f"{what}={backend!r}: use one of {', '.join(BACKENDS)}")
    package = _NEEDS.get(backend)
    if package is not None and importlib.util.find_spec(package) is None:
        raise ConfigError(f"{what}={backend} needs the `{package}` package: pip install {package}")
    return backend


class RunLogger:
    """Scalars and HParams of one run through a TorchRL logger: `backend` in BACKENDS, files
    under `log_dir`/`name` (TensorBoard's event dir, the CSV folder; wandb and mlflow keep
    theirs under `log_dir`). `resume_step` > 0: a resumed run, whose earlier points after that
    step are dropped."""

    def __init__(self, backend: str, log_dir: str | Path, name: str, resume_step: int = 0):
        check_backend(backend)
        self.backend = backend
        self.dir = Path(log_dir) / name
        self.logger = _make(backend, Path(log_dir), name, resume_step)

    def log(self, row: dict[str, Any], step: int) -> None:
        """Every finite number of `row` whose key is a tag (has a "/"), at `step`."""
        for key, value in row.items():
            if "/" in key and _number(value) is not None:
                self.logger.log_scalar(key, _number(value), step=int(step))
        self.flush()

    def hparams(self, params: dict[str, Any], metrics: dict[str, float], step: int) -> None:
        """The run's hyperparameters (a flat dict of bool/int/float/str) with `metrics` (tags ->
        values, written as `hparam/<tag>`), replacing what an earlier sitting of the run wrote."""
        metrics = {f"hparam/{k}": float(v) for k, v in metrics.items() if _number(v) is not None}
        if self.backend == "tensorboard":
            shutil.rmtree(self.dir / "hparams", ignore_errors=True)  # an earlier sitting's
            self.logger.experiment.add_hparams(params, metrics, run_name="hparams", global_step=int(step))
        elif self.backend == "csv":
            experiment = self.logger.experiment
            path = str(Path(experiment.log_dir) / "texts" / "hparams0.txt")
            if path in experiment.files:  # written before in this process: start it afresh
                experiment.files.pop(path).close()
            experiment.text_counter["hparams"] = 0  # texts/hparams0.txt, rewritten
            self.logger.log_hparams({**params, **metrics})
        else:
            self.logger.log_hparams(params)
            for key, value in metrics.items():
                self.logger.log_scalar(key, value, step=int(step))
        self.flush()

    def flush(self) -> None:
        experiment = self.logger.experiment
        if hasattr(experiment, "flush"):
            experiment.flush()  # on disk now: a killed run loses no logged point

    def close(self) -> None:
        experiment = self.logger.experiment
        if self.backend == "tensorboard":
            experiment.close()
        elif self.backend == "csv":
            for fh in experiment.files.values():
                fh.close()
            experiment.files.clear()
        elif self.backend == "wandb":
            experiment.finish()


def flat_params(tree: dict, prefix: str = "") -> dict[str, bool | int | float | str]:
    """Nested config -> {"ppo.lr": 1e-4, ...} of bool/int/float/str (None and lists as str):
    the HParams of a run."""
    out: dict[str, bool | int | float | str] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flat_params(value, name + "."))
        else:
            out[name] = value if isinstance(value, (bool, int, float, str)) else str(value)
    return out


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


def _make(backend: str, log_dir: Path, name: str, resume_step: int):
    """The TorchRL logger of `backend` (imports TorchRL)."""
    if backend == "tensorboard":
        from torchrl.record.loggers.tensorboard import TensorboardLogger

        class _Tensorboard(TensorboardLogger):
            def _create_experiment(self):
                from torch.utils.tensorboard import SummaryWriter

                purge = resume_step + 1 if resume_step else None
                return SummaryWriter(log_dir=str(log_dir / name), purge_step=purge)

        return _Tensorboard(exp_name=name, log_dir=str(log_dir))
    if backend == "csv":
        from torchrl.record.loggers.csv import CSVLogger

        if resume_step:
            _drop_rows_after(log_dir / name / "scalars", resume_step)
        return CSVLogger(exp_name=name, log_dir=str(log_dir))
    if backend == "wandb":
        from torchrl.record.loggers.wandb import WandbLogger

        return WandbLogger(exp_name=name, save_dir=str(log_dir), project="vorl-trl")
    from torchrl.record.loggers.mlflow import MLFlowLogger

    return MLFlowLogger(exp_name=name, tracking_uri=(log_dir / "mlruns").resolve().as_uri())


def _drop_rows_after(scalars: Path, step: int) -> None:
    """CSV scalars of an interrupted sitting: keep the rows at or before `step`."""
    for path in scalars.glob("**/*.csv") if scalars.is_dir() else []:
        rows = [r for r in csv.reader(path.read_text().splitlines()) if r and float(r[0]) <= step]
        path.write_text("".join(f"{r[0]},{r[1]}\n" for r in rows))


def read_csv_scalars(folder: str | Path) -> dict[str, list[tuple[float, float]]]:
    """tag -> [(step, value)] of a CSV logger's folder (`<log_dir>/<name>`)."""
    scalars = Path(folder) / "scalars"
    out = {}
    for path in sorted(scalars.glob("**/*.csv")):
        tag = path.relative_to(scalars).with_suffix("").as_posix()
        out[tag] = [(float(a), float(b)) for a, b in csv.reader(path.read_text().splitlines())]
    return out
