# The two commands of the README: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow lint format bench install system-deps clean web-check

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/cormorant warmup  # the perception and renderer kernels compiled once, loaded by every node start after
	touch $(STAMP)

install: $(STAMP)

## Debian packages the browser tests need (Chromium + driver); skipped when present or not root.
system-deps:
	@bash deploy/install-system-deps.sh

demo: $(STAMP)
	$(BIN)/cormorant demo

lint: $(STAMP)
	$(BIN)/ruff check service tests bench
	$(BIN)/ruff format --check service tests bench
	$(BIN)/mypy  # the packages and strictness of [tool.mypy] in pyproject.toml

## The page's scripts checked by TypeScript (no build step, nothing emitted); its typedefs fresh.
web-check: $(STAMP)
	test -x $(VENV)/npm/node_modules/.bin/tsc || npm install --prefix $(VENV)/npm --no-save --silent typescript@5
	$(BIN)/cormorant config --web-types | diff -q - service/cormorant/data/web/types.gen.js
	$(VENV)/npm/node_modules/.bin/tsc -p service/cormorant/data/web/tsconfig.json

format: $(STAMP)
	$(BIN)/ruff format service tests bench
	$(BIN)/ruff check --fix service tests bench

test: $(STAMP) system-deps lint
	$(BIN)/python -m pytest

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

bench: $(STAMP)
	$(BIN)/python -m bench

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache build *.egg-info
