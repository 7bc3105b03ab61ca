"""`vorl-results`: publish a finished preset run as results of record, and generate the docs'
result pages from them.

    vorl-eval +experiment=table1 hydra.run.dir=outputs/paper/table1
    vorl-results publish outputs/paper/table1 --docs   # into results/table1/, then the pages
    vorl-results docs                                  # docs/results/*.md, PNGs, README block
    vorl-results docs --check                          # exit 1 naming every file that differs

`publish RUN_DIR` writes results/<preset>/ (results.csv, experiment.json, summary.json,
episodes.csv, coverage.csv for a coverage plot, manifest.json: see
`vorl_trl.evaluation.publish`); a scaled or selected run is refused unless `--partial`. `docs`
regenerates docs/results/<preset>.md for every paper preset ("not yet run" where results/ has
none), its plots as PNG and README.md's block between
`<!-- results:headline -->` and `<!-- /results:headline -->`. Run from the repository root (or
give the paths).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from vorl_trl import __version__
from vorl_trl.evaluation import publish as pub

PROG = "vorl-results"


def assets_by_composing(run_dir: Path) -> dict[str, list[dict]] | None:
    """For a run dir whose experiment.json predates asset records: each setting's checkpoint
    files, found by composing the run's command with this checkout's conf/ and building its
    settings' methods (None when the run dir has no command, or the settings differ)."""
    import yaml
    from hydra import compose

    from vorl_trl.cli import evaluate
    from vorl_trl.cli.config import CONF_PATH, typed_config
    from vorl_trl.cli.rundir import initialize_conf
    from vorl_trl.evaluation.experiment import preflight

    path = run_dir / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return None
    overrides = [str(o) for o in yaml.safe_load(path.read_text()) or []
                 if not str(o).lstrip("+~").split("=", 1)[0].startswith(pub._NOT_COMMAND)]  # fmt: skip
    with initialize_conf(CONF_PATH):
        typed = typed_config(compose(evaluate.CONFIG_NAME, overrides=overrides))
        specs, cfgs, _ = evaluate._settings(typed, overrides)
    names, _ = preflight(specs, cfgs)
    ran = [s["setting"] for s in json.loads((run_dir / "experiment.json").read_text())["settings"]]
    if sorted(names) != sorted(ran):
        return None
    return {n: s.assets for n, s in zip(names, specs, strict=True)}


def _docs(args: argparse.Namespace) -> int:
    docs = pub.render_docs(args.results, args.docs_dir, args.readme)
    if args.check:
        stale = pub.check_docs(docs)
        if stale:
            print(f"{PROG}: {len(stale)} file(s) differ from what {args.results}/ gives "
                  "(`vorl-results docs` regenerates them):", file=sys.stderr)  # fmt: skip
            for path in stale:
                print(f"  {path}", file=sys.stderr)
            return 1
        print(f"{PROG}: docs agree with {args.results}/ ({len(docs.pages)} pages, "
              f"{len(docs.plots)} plots, {docs.readme})")  # fmt: skip
        return 0
    changed = pub.write_docs(docs)
    print(f"{PROG}: {len(changed)} file(s) written"
          + "".join(f"\n  {p}" for p in changed))  # fmt: skip
    return 0


def _publish(args: argparse.Namespace) -> int:
    experiment = args.run_dir / "experiment.json"
    recorded = None
    if experiment.is_file():
        settings = json.loads(experiment.read_text()).get("settings", [])
        if any("assets" not in s for s in settings):
            from vorl_trl.cli.config import register_configs

            register_configs()
            recorded = assets_by_composing(args.run_dir)
    if args.commit is not None and not re.fullmatch(r"[0-9a-f]{40}", args.commit):
        raise ValueError(f"--commit {args.commit}: give the full 40-hex-digit commit")
    target = pub.publish(args.run_dir, args.results, args.preset, args.partial, recorded,
                         args.commit)  # fmt: skip
    manifest = json.loads((target / pub.MANIFEST).read_text())
    git = manifest["git"]
    print(f"{PROG}: {args.run_dir} -> {target}: {manifest['settings']} settings, "
          f"{manifest['runs']} runs, "
          + (f"commit {git['commit'][:10]}{' (dirty)' if git['dirty'] else ''}" if git
             else "no git commit"))  # fmt: skip
    if args.docs:
        return _docs(argparse.Namespace(**{**vars(args), "check": False}))
    return 0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    def paths(p: argparse.ArgumentParser) -> None:
        p.add_argument("--results", type=Path, default=Path(pub.RESULTS_DIR),
                       help=f"results root (default {pub.RESULTS_DIR})")  # fmt: skip
        p.add_argument("--docs-dir", type=Path, default=Path(pub.DOCS_DIR),
                       help=f"where the pages go (default {pub.DOCS_DIR})")  # fmt: skip
        p.add_argument("--readme", type=Path, default=Path(pub.README),
                       help=f"the README with the headline block (default {pub.README})")  # fmt: skip

    p = sub.add_parser("publish", help="publish a finished experiment run dir into results/")
    p.add_argument("run_dir", type=Path, help="a `vorl-eval +experiment=NAME` run dir")
    p.add_argument("--preset", help="the preset it must be a run of (default: the run's)")
    p.add_argument("--partial", action="store_true",
                   help="publish a scaled or selected run too (its page says so)")  # fmt: skip
    p.add_argument("--commit", help="the source commit (40 hex digits) of a run made from an "
                   "installed package, which records no git commit of its own")  # fmt: skip
    p.add_argument("--docs", action="store_true", help="then regenerate the docs")
    paths(p)
    d = sub.add_parser("docs", help="regenerate the result pages, plots and README headline")
    d.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 naming every file that differs")  # fmt: skip
    paths(d)
    args = parser.parse_args(argv)
    try:
        code = _publish(args) if args.command == "publish" else _docs(args)
    except (ValueError, OSError, KeyError) as err:
        print(f"{PROG}: error: {str(err).splitlines()[0] if str(err) else type(err).__name__}",
              file=sys.stderr)  # fmt: skip
        sys.exit(2)
    sys.exit(code)


if __name__ == "__main__":
    main()
