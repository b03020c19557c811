# Two commands from a fresh clone: `make demo` and `make test`.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
OUT     ?= results/paper

.PHONY: demo test install bench reference docs docs-build notebooks scenario-figures wheel-smoke clean help

help:
	@echo "make demo   - set up $(VENV), fly the paper's scenarios with the APF baseline, write figures to $(OUT)"
	@echo "make test   - set up $(VENV), run the whole test suite (docs build and notebook checks in it), then the wheel smoke test"
	@echo "make docs   - serve the documentation site locally (mkdocs serve; make docs-build: build it into site/)"
	@echo "make notebooks - execute notebooks/*.ipynb and store their outputs in place"
	@echo "make wheel-smoke - build the sdist and wheel, install the wheel in a fresh venv outside the repository, smoke-test it"
	@echo "make bench  - throughput benchmark (bench/throughput.py)"
	@echo "make reference - the reference scores of docs/reference_scores.md (about seven minutes)"

$(BIN)/python:
	$(PY) -m venv $(VENV)

# CPU torch first: without it pip resolves stable-baselines3 to a CUDA build of several GB.
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e ".[train,baselines,figures,dev,docs]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m baselines.reproduce_paper --out $(OUT)

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 tests
	PY=$(BIN)/python bash .ci/wheel_smoke.sh

bench: $(STAMP)
	$(BIN)/python bench/throughput.py

reference: $(STAMP)
	$(BIN)/python -m baselines.reference_scores --episodes 500 --out docs/reference_scores

docs: $(STAMP)
	$(BIN)/python -m mkdocs serve

docs-build: $(STAMP)
	$(BIN)/python -m mkdocs build --strict

scenario-figures: $(STAMP)
	$(BIN)/python docs/scenario_figures.py

notebooks: $(STAMP)
	$(BIN)/python notebooks/execute.py

wheel-smoke: $(STAMP)
	PY=$(BIN)/python bash .ci/wheel_smoke.sh

clean:
	rm -rf $(VENV) results .pytest_cache site
