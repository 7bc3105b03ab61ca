"""Every code block of README.md and docs/getting-started.md runs as written.

The rule, one for both pages:

* a block fenced as ```bash or ```python runs; a block fenced as anything else (```text for
  sample output, ```bibtex, ...) does not;
* a bash or python block whose first line is `# not run in tests: <reason>` does not run (for
  installs, `make` targets and full-size runs); the reason is required;
* each block runs on its own, in a fresh empty directory (so it writes its outputs there, as
  Hydra's run dirs are relative to the working directory), with this environment's Python:
  python blocks as a script run by `sys.executable`, bash blocks by `bash -euo pipefail` with
  the environment's `bin/` first on PATH (so `vorl-eval`, `python` are this installation's);
* a block passes when it exits with status 0: any failing command fails it.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SKIP = "# not run in tests:"
RUNNABLE = ("bash", "python")
FENCE = re.compile(
    r"^(?P<indent>[ \t]*)```(?P<lang>[\w+-]*)[^\n]*\n(?P<body>.*?)^(?P=indent)```[ \t]*$",
    re.M | re.S,
)


def code_blocks(text: str) -> list[tuple[int, str, str]]:
    """(line, language, code) of every fenced block of a Markdown text, code dedented."""
    return [
        (text.count("\n", 0, m.start()) + 1, m["lang"], textwrap.dedent(m["body"]))
        for m in FENCE.finditer(text)
    ]


def runnable_blocks(path: Path) -> list[tuple[int, str, str]]:
    """The blocks of `path` that the rule above runs."""
    out = []
    for line, lang, code in code_blocks(path.read_text(encoding="utf-8")):
        first = code.lstrip("\n").split("\n", 1)[0].strip()
        if lang in RUNNABLE and not first.startswith(SKIP):
            out.append((line, lang, code))
    return out


def run_block(lang: str, code: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run one block in `cwd` as the module docstring says."""
    bin_dir = str(Path(sys.executable).parent)
    env = {
        **os.environ,
        "PATH": bin_dir + os.pathsep + os.environ.get("PATH", ""),
        "MPLBACKEND": "Agg",
    }
    if lang == "python":
        script = cwd / "block.py"
        script.write_text(code)
        cmd = [sys.executable, str(script)]
    else:
        cmd = ["bash", "-euo", "pipefail", "-c", code]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def _params(page: str) -> list:
    return [
        pytest.param(lang, code, id=f"{page}:{line}")
        for line, lang, code in runnable_blocks(ROOT / page)
    ]


def _check(lang: str, code: str, tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    done = run_block(lang, code, work)
    assert done.returncode == 0, (
        f"this {lang} block failed (exit {done.returncode}):\n{code}\n"
        f"--- stdout ---\n{done.stdout[-3000:]}\n--- stderr ---\n{done.stderr[-3000:]}"
    )


@pytest.mark.parametrize(("lang", "code"), _params("README.md"))
def test_readme__code_blocks_run(lang, code, tmp_path):
    _check(lang, code, tmp_path)


@pytest.mark.parametrize(("lang", "code"), _params("docs/getting-started.md"))
def test_getting_started__code_blocks_run(lang, code, tmp_path):
    _check(lang, code, tmp_path)


@pytest.mark.parametrize("page", ["README.md", "docs/getting-started.md"])
def test_pages__have_runnable_blocks_and_skips_give_a_reason(page):
    """The pages keep a runnable example in both languages (a change of fence or marker that
    silently skipped them all would pass the tests above with nothing run)."""
    blocks = code_blocks((ROOT / page).read_text(encoding="utf-8"))
    langs = {lang for _, lang, _ in runnable_blocks(ROOT / page)}
    assert langs == {"bash", "python"}, f"{page}: runnable blocks in {sorted(langs)}"
    for line, lang, code in blocks:
        first = code.lstrip("\n").split("\n", 1)[0].strip()
        if first.startswith(SKIP):
            assert first[len(SKIP) :].strip(), f"{page}:{line}: `{SKIP}` needs a reason"
            assert lang in RUNNABLE, f"{page}:{line}: only bash / python blocks need the marker"


def test_code_blocks__parser_finds_fences_indented_ones_and_skips(tmp_path):
    text = (
        "Intro\n\n```bash\necho one\n```\n\n- item\n\n  ```python\n  print(2)\n  ```\n\n"
        f"```bash\n{SKIP} too long\nmake test\n```\n\n```text\noutput\n```\n"
    )
    page = tmp_path / "page.md"
    page.write_text(text)
    assert [(lang, code) for _, lang, code in code_blocks(text)] == [
        ("bash", "echo one\n"), ("python", "print(2)\n"),
        ("bash", f"{SKIP} too long\nmake test\n"), ("text", "output\n"),
    ]  # fmt: skip
    assert [(line, lang) for line, lang, _ in runnable_blocks(page)] == [(3, "bash"), (9, "python")]


def test_run_block__a_failing_command_or_script_fails(tmp_path):
    """The runner reports a failure wherever it happens: a command in the middle of a bash block,
    a failing stage of a pipe, an exception in python; the same blocks without it pass."""
    assert run_block("bash", "false\necho after\n", tmp_path).returncode != 0
    assert run_block("bash", "false | cat\n", tmp_path).returncode != 0
    assert run_block("bash", "vorl-no-such-command --help\n", tmp_path).returncode != 0
    assert run_block("python", "raise ValueError('broken')\n", tmp_path).returncode != 0
    assert run_block("bash", "true\necho after\n", tmp_path).returncode == 0
    done = run_block(
        "bash", "command -v vorl-eval\npython -c 'import sys; print(sys.prefix)'\n", tmp_path
    )
    assert done.returncode == 0
    assert done.stdout.splitlines()[0].startswith(str(Path(sys.executable).parent))
    assert done.stdout.splitlines()[1] == sys.prefix
