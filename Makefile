# Two entry points for a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.setup-stamp

.PHONY: setup demo test lint bench docs docs-serve clean results-docs

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# the CPU build of torch first: a plain `torch` requirement would pull a multi-GB CUDA build
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(BIN)/vorl-eval runs=8 record=1 animate=1  # the paper's method: hybrid + coupled + warm_static

test: setup
	$(BIN)/python -m pytest -q -n auto  # pytest-xdist: one worker per core

lint: setup
	$(BIN)/ruff check vorl_trl tests

# the docs' result pages, their plots and README's headline, from results/<preset>/
results-docs: setup
	$(BIN)/vorl-results docs

bench: setup
	$(BIN)/vorl-bench --size 40 --robots 4 --dynamic 8 --batch 1024 --seconds 5

# The documentation site (mkdocs.yml, docs/) into site/; strict: a warning (a page missing from the
# nav, a broken link) fails the build. Reads the sources statically: imports no torch.
docs: setup
	$(BIN)/mkdocs build --strict

docs-serve: setup
	$(BIN)/mkdocs serve

clean:
	rm -rf $(VENV) outputs/* multirun site
