# Two commands on a fresh machine: `make serve` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SERVE_STAMP := $(VENV)/.installed-serve
TOOLS := .venv-tools
TOOLS_STAMP := $(TOOLS)/.installed

export OPENBLAS_NUM_THREADS ?= 1

.PHONY: serve test lint format bench clean docker-check

# serving needs the product only; testing adds the test tools
$(SERVE_STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e .
	touch $(SERVE_STAMP)

$(STAMP): pyproject.toml $(SERVE_STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

# the client generator for tests/app/test_generated_client.py, apart from the service's httpx
$(TOOLS_STAMP): requirements-tools.txt
	test -x $(TOOLS)/bin/python || $(PYTHON) -m venv $(TOOLS)
	$(TOOLS)/bin/python -m pip install --quiet -r requirements-tools.txt
	touch $(TOOLS_STAMP)

serve: $(SERVE_STAMP)
	$(BIN)/subcal serve --host $${SUBCAL_HOST:-127.0.0.1} --port $${SUBCAL_PORT:-8000}

test: $(STAMP) $(TOOLS_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(STAMP)
	$(BIN)/subcal bench kinematics --markdown BENCHMARKS.md

# builds docker/Dockerfile and runs it on a private dockerd (docker/check.sh; needs root, no registry)
docker-check:
	bash docker/check.sh

clean:
	rm -rf $(VENV) $(TOOLS) build *.egg-info
