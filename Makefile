# Two commands do all the set-up on a fresh machine:
#   make run   - create .venv, install, make a sample recording if none, start the main job
#   make test  - install dev extras (and Chromium for the browser tests), run lint, types and the suite
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEVSTAMP := $(VENV)/.installed-dev
SAMPLE := recordings/sample_handover.mcap
HOST ?= 127.0.0.1
PORT ?= 8080

.PHONY: run test install dev lint typecheck pytest sample browser postgres pg-up pg-down clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# torch first from the CPU build on disk (a plain requirement would pull a CUDA build),
# mediapipe without its deps (it asks for jax and non-headless OpenCV; see ../shared/docs/FACTS.md).
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e .
	$(BIN)/pip install -q --no-deps mediapipe==0.10.21
	$(BIN)/pip install -q absl-py attrs flatbuffers "protobuf>=4.25.3,<5" matplotlib
	touch $(STAMP)

install: $(STAMP)

$(DEVSTAMP): $(STAMP)
	$(BIN)/pip install -q -e ".[dev,cluster,team]"
	test -x $(VENV)/datumaro-env/bin/python || $(PY) -m venv $(VENV)/datumaro-env
	$(VENV)/datumaro-env/bin/pip install -q "datumaro>=1.13,<2"
	touch $(DEVSTAMP)

dev: $(DEVSTAMP)

browser:
	@command -v chromium >/dev/null 2>&1 || (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null)

# Debian's PostgreSQL server binaries (initdb, pg_ctl): the tests start a throwaway cluster with them
postgres:
	@ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || command -v initdb >/dev/null 2>&1 || (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null)

# a throwaway cluster by hand: make pg-up prints its URL (use it as --labels-db); make pg-down removes it
PGDIR ?= /tmp/handover-studio-pg
pg-up: postgres $(DEVSTAMP)
	$(BIN)/python -m app.labels.store_pg_cluster start $(PGDIR)

pg-down:
	$(BIN)/python -m app.labels.store_pg_cluster stop $(PGDIR)

# a generated participant handing four objects to the humanoid (head fisheye, depth): both pipelines
# find the person, the mask, the Kalman box and the predicted robot with their default backends
$(SAMPLE): $(STAMP)
	$(BIN)/python -m app.generate.sample --out $(SAMPLE)

sample: $(SAMPLE)

run: $(SAMPLE)
	$(BIN)/handover-studio serve --recordings recordings --open $(notdir $(SAMPLE)) --host $(HOST) --port $(PORT)

lint: $(DEVSTAMP)
	$(BIN)/ruff check app pipelines robots tests
	$(BIN)/ruff format --check app pipelines robots tests

typecheck: $(DEVSTAMP)
	$(BIN)/mypy app pipelines robots tests

pytest: $(DEVSTAMP) browser postgres
	$(BIN)/pytest -q

test: lint typecheck pytest

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
