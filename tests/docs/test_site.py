"""The documentation site builds in strict mode: `mkdocs build --strict` fails on a warning, and
mkdocs.yml's `validation` makes a page missing from the nav and a broken link (or anchor)
warnings. mkdocstrings reads the sources with griffe, statically: the build imports no torch."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def _need_mkdocs() -> None:
    for module in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python"):
        pytest.importorskip(module, reason=f"{module} is not installed (pip install -e '.[docs]')")


def _build(config: Path, site: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(config),
         "--site-dir", str(site)],
        capture_output=True, text=True, timeout=300, env=env, cwd=config.parent,
    )  # fmt: skip


def test_site__builds_strict(tmp_path):
    _need_mkdocs()
    done = _build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stderr[-6000:]}"
    for page in ("index.html", "getting-started/index.html", "spec/index.html",
                 "api/env/index.html", "results/table1/index.html"):  # fmt: skip
        assert (tmp_path / "site" / page).is_file(), page
    # the API pages were rendered from the docstrings, not left as `:::` directives
    api = (tmp_path / "site" / "api" / "env" / "index.html").read_text(encoding="utf-8")
    assert "make_env" in api and ":::" not in api


def test_site__orphan_page_and_broken_link_fail_the_strict_build(tmp_path):
    """The strictness that the real build relies on: a copy of the site with one page left out
    of the nav and one link to a page that does not exist must not build."""
    _need_mkdocs()
    copy = tmp_path / "repo"
    shutil.copytree(DOCS, copy / "docs")
    shutil.copy(ROOT / "mkdocs.yml", copy / "mkdocs.yml")
    for api in (copy / "docs" / "api").glob("*.md"):  # no docstrings to render: a faster build
        if api.name != "index.md":
            api.write_text(f"# {api.stem}\n")
    (copy / "docs" / "orphan-page.md").write_text("# Orphan\n")
    page = copy / "docs" / "index.md"
    page.write_text(page.read_text() + "\nSee [nowhere](no-such-page.md).\n")
    done = _build(copy / "mkdocs.yml", tmp_path / "site")
    assert done.returncode != 0
    assert "orphan-page.md" in done.stderr and "no-such-page.md" in done.stderr, done.stderr[-3000:]


def test_api_pages__cover_every_module_of_the_package():
    """Each subpackage has its page under docs/api/ (rendered with its submodules), and each
    top-level module is named on the core page."""
    package = ROOT / "vorl_trl"
    for sub in sorted(p for p in package.iterdir() if (p / "__init__.py").is_file()):
        page = DOCS / "api" / f"{sub.name}.md"
        assert page.is_file(), f"no API page for vorl_trl.{sub.name}: add docs/api/{sub.name}.md"
        assert f"::: vorl_trl.{sub.name}" in page.read_text(), page
    core = (DOCS / "api" / "core.md").read_text()
    for module in sorted(package.glob("*.py")):
        if module.stem not in ("__init__", "__main__"):
            assert f"::: vorl_trl.{module.stem}\n" in core, (
                f"vorl_trl.{module.stem} not in docs/api/core.md"
            )


def test_readme__links_point_to_existing_files():
    """README.md is read on GitHub and as the package's long description, outside the site:
    its relative links must name files of the repository."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if "://" not in t]
    assert local, "README.md links into docs/"
    missing = sorted({t for t in local if not (ROOT / t).exists()})
    assert not missing, f"README.md links to files that do not exist: {missing}"


def test_readme__is_a_front_page_with_one_generated_headline_block():
    """README.md stays a front page (at most 200 lines) and holds the headline block that the
    results generator fills, once, with both markers in order."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200, f"README.md has {len(text.splitlines())} lines"
    start, end = "<!-- results:headline -->", "<!-- /results:headline -->"
    assert text.count(start) == 1 and text.count(end) == 1
    assert text.index(start) < text.index(end)
