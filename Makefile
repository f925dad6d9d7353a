# One-command set-up: every target creates .venv and installs what it needs.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
BLOB := scenes/generated/cornell_blob.dae

.PHONY: setup report test lint bench clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	@bash .ci/system-deps
	@touch $(STAMP)

# the 100k-triangle bundled scene is generated, not committed (deterministic, ~3.5 MB)
$(BLOB): $(wildcard scenes/*.py) | $(STAMP)
	$(BIN)/python -m scenes.make_scenes cornell_blob
	@touch $@

setup: $(STAMP) $(BLOB)

report: $(STAMP) $(BLOB)
	$(BIN)/python -m harness.report $(ARGS)

test: $(STAMP) $(BLOB)
	$(BIN)/python -m pytest $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP) $(BLOB)
	$(BIN)/python -m harness.bench all

clean:
	rm -rf .cache reports/*/ scenes/generated
