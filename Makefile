PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint install clean fuzz

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml constraints.txt
	$(BIN)/python -m pip install --quiet -c constraints.txt torch==2.13.0
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/adt demo

# then the numerical tests again under another CPU dispatch (older BLAS kernels, numpy's
# baseline SIMD, torch's and numba's generic code): a tolerance tighter than the arithmetic
# guarantees fails here, on any developer's machine (tests/dispatch_env.py, tests/numerics.py)
test: $(STAMP)
	$(BIN)/python -m pytest -n 2
	dispatch="$$($(BIN)/python tests/dispatch_env.py)" && echo "second pass: $$dispatch" && \
	  env $$dispatch $(BIN)/python -m pytest -n 2 -m numerics

# the fuzz suite (tests/fuzz) with a larger, freshly drawn budget: FUZZ_EXAMPLES per test
FUZZ_EXAMPLES ?= 2000
fuzz: $(STAMP)
	ADT_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(BIN)/python -m pytest -n 2 tests/fuzz

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy

clean:
	rm -rf $(VENV) .adt
