"""Experiments: several settings evaluated in one process, one batched rollout each.

An `ExperimentConfig` (conf/experiment/<name>.yaml) names axes of levels; `expand` turns their
product into `SettingSpec`s (labels, Hydra overrides, the paper's row keys). The CLI composes one
`EvalConfig` per spec (the only Hydra-aware step) and hands them to `run_experiment`, which checks
them all before any rollout (an executor that is not registered, a missing checkpoint, two
settings that are the same), evaluates them in order, and writes into the run directory:

- `results.csv` (one row per setting, written once at the end, atomically; while the run goes on
  `results.partial.csv` holds the rows done so far), `metrics.json`, `version.txt`;
- `settings/<setting>.json`, written atomically as each setting finishes: its row, metrics entry,
  records and config, so that `resume=True` (`vorl-eval ... resume=DIR`) keeps the settings
  already done exactly as they were written and runs only the rest;
- `experiment.json` (the experiment and each setting's labels, overrides, paper keys and the
  checkpoint files its methods loaded, with their SHA-256), from which `tables.py` and
  `plots.py` build `table.md`, `table.tex` and the PNG plots;
- `environment.json` (versions, git commit, machine, start time: `provenance.py`);
- `episodes/<setting>/episode_<k>.npz` (record=K) and `.gif` (animate=K);
- `tensorboard/<setting>/` event files with eval/<metric> scalars and the setting's HParams
  (tensorboard=true; `logger=csv` writes `csv/<setting>/`, wandb and mlflow their own).
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from tqdm import tqdm

from vorl_trl.errors import ConfigError
from vorl_trl.evaluation import files
from vorl_trl.evaluation.aggregate import Setting, coverage_matrix, write_json, write_results_csv
from vorl_trl.evaluation.config import EvalConfig, ExperimentConfig
from vorl_trl.evaluation.provenance import asset_records, write_environment
from vorl_trl.evaluation.runner import (
    SettingOutput,
    check,
    run_setting,
    setting_of,
    write_run,
    write_version,
)
from vorl_trl.evaluation.settings import (  # noqa: F401 - re-exported
    EXPERIMENT_FILE,
    PARTIAL_RESULTS,
    PLOT_KINDS,
    SETTINGS_DIR,
    SettingSpec,
    apply_scale,
    check_experiment,
    expand,
    selection,
)

# fields of a setting's config that do not change its results (a resumed setting may differ there)
_NOT_RESULTS = ("progress", "resume", "overwrite", "tensorboard", "logger", "animate", "resume_allow")


def setting_name(cfg: EvalConfig) -> str:
    """The name `setting_of` will give the setting, without building its world."""
    from vorl_trl.env.maps import fixed_map

    grid = fixed_map(cfg.env) if cfg.env.map is not None else None
    H, W = grid.shape if grid is not None else (cfg.env.H, cfg.env.W)
    stand_in = SimpleNamespace(
        H=H, W=W, N=cfg.env.robots, D=cfg.env.dynamic_obstacles, B=cfg.runs, device=cfg.device
    )
    return setting_of(cfg, stand_in).setting


def preflight(
    specs: list[SettingSpec], cfgs: list[EvalConfig]
) -> tuple[list[str], list[tuple[Any, Any]]]:
    """Check every setting before any rollout (validation, executor and allocator built, so a
    missing checkpoint fails now); the settings' names and their (executor, allocator). Each
    spec's `assets` records the checkpoint files its components read. ConfigError naming the
    setting."""
    from vorl_trl.integrity import watch_loads

    names: dict[str, SettingSpec] = {}
    built = []
    for spec, cfg in zip(specs, cfgs, strict=True):
        try:
            with watch_loads() as loaded:
                built.append(check(cfg))
            spec.assets = asset_records(loaded)
            name = setting_name(cfg)
        except ConfigError as err:
            raise ConfigError(spec.where(err)) from err
        if name in names:
            raise ConfigError(
                f"{spec.describe()} and {names[name].describe()} are the same setting {name}"
                " (a command-line override or experiment.scale merged them)"
            )
        names[name] = spec
    return list(names), built


def run_experiment(
    exp: ExperimentConfig,
    specs: list[SettingSpec],
    cfgs: list[EvalConfig],
    out_dir: str | Path,
    log: Callable[[str], None] | None = None,
    configs: list[str] | None = None,
    resume: bool = False,
    checked: tuple[list[str], list[tuple[Any, Any]]] | None = None,
) -> list[SettingOutput]:
    """Evaluate every setting in order and write the run directory (see the module docstring).
    `cfgs[i]` is the composed config of `specs[i]` (`configs[i]` its resolved YAML, written as
    configs/<setting>.yaml); the first config's progress, animate and tensorboard fields apply
    to the run. `resume`: the settings that `settings/` of `out_dir` holds (with the same
    config) are taken from there, not run again; ConfigError if one was run with another.
    `checked`: what `preflight(specs, cfgs)` returned, when the caller has run it already."""
    if len(specs) != len(cfgs) or not cfgs:
        raise ConfigError("an experiment needs one config per setting, and at least one")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if exp.name is not None:
        check_experiment(exp)
    names, built = checked if checked is not None else preflight(specs, cfgs)
    first = cfgs[0]
    # resume_allow=: a setting whose config the allowed changes touch is run again, not kept
    done = _load_done(out_dir, names, cfgs, rerun_changed=bool(first.resume_allow)) if resume else {}
    for stale in ("results.csv", "metrics.json", PARTIAL_RESULTS):  # of an earlier run here
        (out_dir / stale).unlink(missing_ok=True)
    if not resume:
        shutil.rmtree(out_dir / SETTINGS_DIR, ignore_errors=True)
    write_version(out_dir)
    write_environment(out_dir, keep=resume)
    if exp.name is not None:
        write_experiment_json(out_dir, exp, specs, names)
    for name, text in zip(names, configs or [], strict=False):
        path = out_dir / "configs" / f"{name}.yaml"
        path.parent.mkdir(exist_ok=True)
        path.write_text(text)

    outputs: list[SettingOutput] = []
    bar = tqdm(
        total=len(cfgs),
        unit="setting",
        desc=exp.name or "settings",
        file=sys.stderr,
        disable=not (first.progress and len(cfgs) > 1 and sys.stderr.isatty()),
    )
    start = time.perf_counter()
    for i, (spec, cfg, name) in enumerate(zip(specs, cfgs, names, strict=True)):
        bar.set_postfix_str(name, refresh=True)
        components, built[i] = built[i], None  # its rollout state is freed with the setting
        if name in done:
            out = done[name]
        else:
            try:
                out = run_setting(cfg, out_dir, built=components)
            except ConfigError as err:
                raise ConfigError(spec.where(err)) from err
            _save_setting(out_dir, out, cfg)
        outputs.append(out)
        _write_partial(out_dir, outputs)
        bar.update(1)
        if log is not None:
            row = out.row
            log(
                f"[{len(outputs)}/{len(cfgs)}] {row['setting']} runs={row['runs']} "
                f"sr={row['sr_mean']:.3f} el_all={row['el_all_mean']:.1f} wall={row['wall_s']:.1f}s"
                + (" (kept from the earlier run)" if name in done else "")
            )
    bar.close()
    write_run(out_dir, outputs)
    (out_dir / PARTIAL_RESULTS).unlink(missing_ok=True)
    if first.animate:
        _animate(out_dir, outputs, first.animate)
    if exp.name is not None:
        from vorl_trl.evaluation.plots import render_plots
        from vorl_trl.evaluation.tables import render_tables

        written = render_tables(out_dir) + render_plots(out_dir)
        if log is not None:
            log(f"{exp.name}: {len(outputs)} settings in {time.perf_counter() - start:.1f}s; "
                f"wrote {', '.join(p.name for p in written)}")  # fmt: skip
    if first.tensorboard or first.logger is not None:
        backend = first.logger or "tensorboard"
        write_eval_logs(out_dir / backend, outputs, cfgs, backend)
    return outputs


def evaluate(cfg: EvalConfig, out_dir: str | Path) -> dict[str, Any]:
    """Validate, roll out the `cfg.runs` worlds as one batch, write the files (GIFs and
    TensorBoard scalars too when cfg asks); the results row."""
    return run_experiment(ExperimentConfig(), [SettingSpec()], [cfg], out_dir)[0].row


def write_experiment_json(
    out_dir: Path, exp: ExperimentConfig, specs: list[SettingSpec], names: list[str]
) -> Path:
    """The experiment (axes as label lists) and, per setting, its name, labels and overrides."""
    doc = {
        "name": exp.name,
        "title": exp.title,
        "axes": {axis.name: [lv.label for lv in axis.levels] for axis in exp.axes},
        "metrics": list(exp.metrics),
        "reference": exp.reference,
        "plots": [asdict(p) for p in exp.plots],
        "scale": exp.scale,
        "params": dict(exp.params),
        "note": exp.note,
        "spread": exp.spread,
        "settings": [{"setting": n, **asdict(s)} for n, s in zip(names, specs, strict=True)],
    }
    return write_json(out_dir / EXPERIMENT_FILE, doc)


def _identity(cfg: EvalConfig) -> Any:
    """What a setting's results depend on, as plain JSON values."""
    d = asdict(cfg)
    for key in _NOT_RESULTS:
        d.pop(key, None)
    return json.loads(json.dumps(d, default=str))


def _to_json(obj: Any) -> str:
    # NaN kept as NaN (not strict JSON, but read back exactly): a kept setting's row and entry
    # must be the ones it was written with
    return json.dumps(obj, default=lambda o: o.item() if hasattr(o, "item") else str(o))


def _save_setting(out_dir: Path, out: SettingOutput, cfg: EvalConfig) -> Path:
    """settings/<setting>.json: what a resumed run needs to keep this setting as it is."""
    doc = {
        "config": _identity(cfg),
        "row": out.row,
        "entry": out.entry,
        "records": [str(Path(p).relative_to(out_dir)) for p in out.records],
    }
    return files.atomic_write(out_dir / SETTINGS_DIR / f"{out.setting.setting}.json", _to_json(doc))


def _load_done(
    out_dir: Path, names: list[str], cfgs: list[EvalConfig], rerun_changed: bool = False
) -> dict[str, SettingOutput]:
    """The settings an earlier run of `out_dir` finished, by name; ConfigError for one whose
    config differs from this run's (left out, to be run again, with `rerun_changed`) or whose
    file cannot be read."""
    done = {}
    for name, cfg in zip(names, cfgs, strict=True):
        path = out_dir / SETTINGS_DIR / f"{name}.json"
        if not path.is_file():
            continue
        try:
            doc = json.loads(path.read_text())
            out = SettingOutput(Setting(**doc["entry"]["setting"]), doc["row"], doc["entry"],
                                [out_dir / p for p in doc["records"]])  # fmt: skip
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ConfigError(f"resume: {path} cannot be read ({type(err).__name__}); "
                              "overwrite=true starts the run afresh") from None  # fmt: skip
        if doc["config"] != _identity(cfg):
            if rerun_changed:
                continue
            raise ConfigError(
                f"resume: setting {name} was run with another config in {out_dir}; give the "
                "command line of that run, or overwrite=true to start afresh"
            )
        done[name] = out
    return done


def _write_partial(out_dir: Path, outputs: list[SettingOutput]) -> None:
    write_results_csv(out_dir / PARTIAL_RESULTS, [o.row for o in outputs])


def _animate(out_dir: Path, outputs: list[SettingOutput], count: int) -> None:
    from vorl_trl.evaluation.animate import animate_episode

    for out in outputs:
        for path in out.records[:count]:
            animate_episode(path, path.with_suffix(".gif"))


def write_eval_logs(
    log_dir: Path, outputs: list[SettingOutput], cfgs: list[EvalConfig], backend: str = "tensorboard"
) -> Path:
    """Each setting's run `log_dir`/<setting>/ through the `backend` logger
    (`vorl_trl.loggers`): the evaluation metrics under their `EVAL_TAGS` names (step 0; the
    tags training's evaluations use), eval/planner_share and eval/wall_s, the mean coverage
    after each step (`COVERAGE_CURVE`, step = t), and the setting's HParams (its config with
    those metrics). The same tags in every setting and job, so that TensorBoard overlays them
    and compares them in its HParams tab."""
    from vorl_trl.loggers import COVERAGE_CURVE, EVAL_TAGS, RunLogger, flat_params

    for out, cfg in zip(outputs, cfgs, strict=True):
        name, agg = out.setting.setting, out.entry["aggregate"]
        logger = RunLogger(backend, log_dir, name)
        row = {tag: agg[key]["mean"] for key, tag in EVAL_TAGS.items() if key in agg}
        row["eval/planner_share"], row["eval/wall_s"] = out.row["planner_share"], out.row["wall_s"]
        row = {k: v for k, v in row.items() if v is not None and not math.isnan(v)}
        logger.log(row, 0)
        curve = coverage_matrix(out.entry["episodes"]).mean(0)
        for t, value in enumerate(curve.tolist()):
            logger.log({COVERAGE_CURVE: value}, t)
        logger.hparams(flat_params(asdict(cfg)), row, 0)
        logger.close()
    return log_dir
