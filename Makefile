# Two commands from a fresh clone: `make demo` and `make test`.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
OUT     ?= results/paper
# Ray RLlib in a venv of its own: ray pins gymnasium to an older release than the main venv's.
RLLIB_VENV  ?= .venv-rllib
RLLIB_STAMP := $(RLLIB_VENV)/.installed

.PHONY: clean-cache demo test check install bench reference docs docs-build notebooks scenario-figures wheel-smoke clean help install-rllib test-rllib bench-rllib netns-tools compat

help:
	@echo "make demo   - set up $(VENV), fly the paper's scenarios with the APF baseline, write figures and a video of Fig. 10 to $(OUT)"
	@echo "make test   - set up $(VENV), the static checks (make check), the whole test suite (docs build and notebook checks in it), the RLlib tests in their own venv, then the wheel smoke test"
	@echo "make check  - the layering contract (import-linter), ruff lint and format, mypy"
	@echo "make docs   - serve the documentation site locally (mkdocs serve; make docs-build: build it into site/)"
	@echo "make notebooks - execute notebooks/*.ipynb and store their outputs in place"
	@echo "make wheel-smoke - build the sdist and wheel, install the wheel in a fresh venv outside the repository, smoke-test it"
	@echo "make bench  - throughput benchmark (bench/throughput.py)"
	@echo "make reference - the reference scores of docs/reference_scores.md (the suite in about seven minutes, then the held-out families and agent counts)"
	@echo "make test-rllib - set up $(RLLIB_VENV) (Ray RLlib), run tests/adapters/test_rllib.py (Ray in a loopback-only network namespace)"
	@echo "make bench-rllib - RLlib sampling throughput, 1 and 2 env runners (bench/rllib_sampling.py)"
	@echo "make clean-cache - drop the compiled kernels (those of earlier edits accumulate in __pycache__)"
	@echo "make compat - the AgileRL and BenchMARL recipes' smoke tests, each in its own venv (.venv-agilerl, .venv-benchmarl)"

$(BIN)/python:
	$(PY) -m venv $(VENV)

# CPU torch first: without it pip resolves stable-baselines3 to a CUDA build of several GB.
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e ".[train,baselines,figures,video,dev,docs,compat]"
	$(BIN)/python -m formation_env.warmup
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m baselines.reproduce_paper --out $(OUT)

# Static checks first (seconds): the layering contract, lint and format, types; then the tests.
check: $(STAMP)
	$(BIN)/lint-imports
	$(BIN)/ruff check formation_env baselines bench tests examples .ci docs notebooks/execute.py
	$(BIN)/ruff format --check formation_env baselines bench tests examples .ci docs notebooks/execute.py
	$(BIN)/mypy

# The compat smoke tests of the libraries installed here fail rather than skip (tests/adapters/compat).
test: check
	FORMATION_COMPAT_REQUIRE=stable_baselines3,supersuit,torchrl,tianshou $(BIN)/python -m pytest -n 2 tests
	$(MAKE) test-rllib
	PY=$(BIN)/python bash .ci/wheel_smoke.sh

$(RLLIB_VENV)/bin/python:
	$(PY) -m venv $(RLLIB_VENV)

$(RLLIB_STAMP): $(RLLIB_VENV)/bin/python pyproject.toml
	$(RLLIB_VENV)/bin/python -m pip install -q --upgrade pip
	$(RLLIB_VENV)/bin/python -m pip install -q torch==2.13.0
	$(RLLIB_VENV)/bin/python -m pip install -q -e ".[rllib,baselines,dev]"
	touch $(RLLIB_STAMP)

install-rllib: $(RLLIB_STAMP)

# Every run that starts Ray goes through bench/ray_netns.sh (unshare -n, lo up): util-linux and iproute2.
netns-tools:
	@command -v unshare >/dev/null && command -v ip >/dev/null || \
		(apt-get update -q && apt-get install -y -q util-linux iproute2)

test-rllib: $(RLLIB_STAMP) netns-tools
	FORMATION_REQUIRE_RAY=1 $(RLLIB_VENV)/bin/python -m pytest tests/adapters/test_rllib.py -q

bench: $(STAMP)
	$(BIN)/python bench/throughput.py

reference: $(STAMP)
	$(BIN)/python -m baselines.reference_scores --episodes 500 --out docs/reference_scores --readme README.md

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

bench-rllib: $(RLLIB_STAMP) netns-tools
	bench/ray_netns.sh $(RLLIB_VENV)/bin/python bench/rllib_sampling.py --json bench/rllib_sampling.json

# Libraries whose pins clash with the main environment, one venv each; CPU torch first there too.
.venv-%/.installed: pyproject.toml
	$(PY) -m venv .venv-$*
	.venv-$*/bin/python -m pip install -q --upgrade pip
	.venv-$*/bin/python -m pip install -q torch==2.13.0
	.venv-$*/bin/python -m pip install -q -e ".[$*]" "pytest>=8" "pytest-timeout>=2.2"
	touch $@

compat: .venv-agilerl/.installed .venv-benchmarl/.installed
	FORMATION_COMPAT_REQUIRE=agilerl .venv-agilerl/bin/python -m pytest tests/adapters/compat/test_agilerl.py
	FORMATION_COMPAT_REQUIRE=benchmarl .venv-benchmarl/bin/python -m pytest tests/adapters/compat/test_benchmarl.py

# The compiled kernels of earlier edits (each edit of the kernels' sources compiles them under a
# new name: kernels.compiling.SOURCES_DIGEST), dropped.
clean-cache:
	find formation_env -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) $(RLLIB_VENV) .venv-agilerl .venv-benchmarl results .pytest_cache site
