# `make run`: set up a local virtual environment and track the paper's default scenario.
# `make test`: set it up with the test extras and run the tests.
# `make docs`: set it up with the docs extras and build the site into docs/_build/html.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin

.PHONY: run test lint bench docs clean clean-cache

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: $(BIN)/activate pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

run: $(VENV)/.installed
	$(BIN)/smcmc track --method subsampled --compare standard delayed --seed 1 --plot out/track.png

test: $(VENV)/.installed
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/python -m pytest

bench: $(VENV)/.installed
	$(BIN)/python -m pip install --quiet -e ".[test,bench]"
	$(BIN)/smcmc bench --out benchmarks/results/suite

# Every warning is an error, and so is a gallery example that fails (docs/conf.py).
docs: $(VENV)/.installed
	$(BIN)/python -m pip install --quiet -e ".[test,docs]"
	$(BIN)/python -m sphinx -W --keep-going -b html docs docs/_build/html

# numba caches kernels beside their sources (pytest's workers: in build/numba-cache) and
# misses changes in a kernel's dependencies.
clean-cache:
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
	rm -rf build/numba-cache

clean: clean-cache
	rm -rf $(VENV) build src/*.egg-info .pytest_cache
	rm -rf docs/_build docs/_generated docs/generated docs/auto_examples docs/sg_execution_times.rst
