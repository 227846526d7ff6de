# TS-Rep framework. `make help` lists the targets.
PYTHON ?= python3
VENV   ?= .venv
TORCH  ?= torch==2.13.0
# A GPU build: make install TORCH=torch==2.13.0 TORCH_INDEX=https://download.pytorch.org/whl/cu126
TORCH_INDEX ?=
# test workers (pytest-xdist; a test file stays on one worker, its fixtures made once)
TEST_JOBS ?= 2
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: help install train test test-slow bench lint data clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml Makefile
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install "$(TORCH)" $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(BIN)/pip install -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)  ## create .venv and install everything (TORCH=... [TORCH_INDEX=url] picks the torch build; default CPU 2.13.0)

train: $(STAMP)  ## train TS-Rep on the bundled default data (BasicMotions) and score it
	$(BIN)/python -m src.train $(ARGS)

test: $(STAMP)  ## run the test suite (under 10 minutes on 2 cores; TEST_JOBS=1: one process)
	$(BIN)/python -m pytest -n $(TEST_JOBS) --dist loadfile $(ARGS)

test-slow: $(STAMP)  ## run the long real-data tests too
	$(BIN)/python -m pytest -m slow $(ARGS)

bench: $(STAMP)  ## time training steps and encoding against the reference formulation
	$(BIN)/python -m src.bench $(ARGS)

lint: $(STAMP)  ## ruff
	$(BIN)/ruff check src tests

data: $(STAMP)  ## download a dataset: make data DATASET=<name>
	$(BIN)/python -m src.data.download $(DATASET)

clean:  ## remove the virtual environment
	rm -rf $(VENV)
