# Two commands for a fresh machine: `make demo` and `make test`; both create .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test lint bench docs clean

# TinyMPC (the MCU peer of tests/test_mcu_peers.py) comes without its dependencies: it requires
# scipy < 1.12 on Python < 3.13, which the project's scipy excludes, and runs on the latter. PyPI
# has its source only: pip builds it with g++ and cmake (about 2 minutes).
$(BIN)/quadx: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	$(BIN)/pip install --quiet --no-deps tinympc==0.0.8
	touch $@

demo: $(BIN)/quadx
	$(BIN)/quadx demo

test: $(BIN)/quadx
	$(BIN)/ruff check .
	$(BIN)/pytest quadx tests

bench: $(BIN)/quadx
	$(BIN)/quadx bench

docs: $(BIN)/quadx
	$(BIN)/python -m sphinx -W --keep-going -b html docs build/docs
	@echo "API reference: build/docs/index.html"

clean:
	rm -rf $(VENV) build *.egg-info
