# Two commands from a fresh clone: `make demo` and `make test`.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
OUT     ?= results/paper

.PHONY: demo test install bench reference clean help compat

help:
	@echo "make demo   - set up $(VENV), fly the paper's scenarios with the APF baseline, write figures to $(OUT)"
	@echo "make test   - set up $(VENV), run the whole test suite"
	@echo "make bench  - throughput benchmark (bench/throughput.py)"
	@echo "make reference - the reference scores of docs/reference_scores.md (about seven minutes)"
	@echo "make compat - the AgileRL and BenchMARL recipes' smoke tests, each in its own venv (.venv-agilerl, .venv-benchmarl)"

$(BIN)/python:
	$(PY) -m venv $(VENV)

# CPU torch first: without it pip resolves stable-baselines3 to a CUDA build of several GB.
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e ".[train,baselines,figures,dev,compat]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m baselines.reproduce_paper --out $(OUT)

# The compat smoke tests of the libraries installed here fail rather than skip (tests/compat).
test: $(STAMP)
	FORMATION_COMPAT_REQUIRE=stable_baselines3,supersuit,torchrl,tianshou $(BIN)/python -m pytest -n 2 tests

bench: $(STAMP)
	$(BIN)/python bench/throughput.py

reference: $(STAMP)
	$(BIN)/python -m baselines.reference_scores --episodes 500 --out docs/reference_scores

# Libraries whose pins clash with the main environment, one venv each; CPU torch first there too.
.venv-%/.installed: pyproject.toml
	$(PY) -m venv .venv-$*
	.venv-$*/bin/python -m pip install -q --upgrade pip
	.venv-$*/bin/python -m pip install -q torch==2.13.0
	.venv-$*/bin/python -m pip install -q -e ".[$*]" "pytest>=8" "pytest-timeout>=2.2"
	touch $@

compat: .venv-agilerl/.installed .venv-benchmarl/.installed
	FORMATION_COMPAT_REQUIRE=agilerl .venv-agilerl/bin/python -m pytest tests/compat/test_agilerl.py
	FORMATION_COMPAT_REQUIRE=benchmarl .venv-benchmarl/bin/python -m pytest tests/compat/test_benchmarl.py

clean:
	rm -rf $(VENV) .venv-agilerl .venv-benchmarl results .pytest_cache
