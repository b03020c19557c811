# Two commands from a fresh clone: `make demo` and `make test`.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
OUT     ?= results/paper

.PHONY: demo test check install bench reference clean help

help:
	@echo "make demo   - set up $(VENV), fly the paper's scenarios with the APF baseline, write figures and a video of Fig. 10 to $(OUT)"
	@echo "make test   - set up $(VENV), run the static checks (make check) and the whole test suite"
	@echo "make check  - the layering contract (import-linter), ruff lint and format, mypy"
	@echo "make bench  - throughput benchmark (bench/throughput.py)"
	@echo "make reference - the reference scores of docs/reference_scores.md (about seven minutes)"

$(BIN)/python:
	$(PY) -m venv $(VENV)

# CPU torch first: without it pip resolves stable-baselines3 to a CUDA build of several GB.
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e ".[train,baselines,figures,video,dev]"
	$(BIN)/python -m formation_env.warmup
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m baselines.reproduce_paper --out $(OUT)

# Static checks first (seconds): the layering contract, lint and format, types; then the tests.
check: $(STAMP)
	$(BIN)/lint-imports
	$(BIN)/ruff check formation_env baselines bench tests
	$(BIN)/ruff format --check formation_env baselines bench tests
	$(BIN)/mypy

test: check
	$(BIN)/python -m pytest -n 2 tests

bench: $(STAMP)
	$(BIN)/python bench/throughput.py

reference: $(STAMP)
	$(BIN)/python -m baselines.reference_scores --episodes 500 --out docs/reference_scores

clean:
	rm -rf $(VENV) results .pytest_cache
