# NavPatch: `make demo` runs the synthetic scenario through the services; `make test` runs the tests.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
OUT    ?= out

.PHONY: demo test lint format bench clean venv

venv: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# torch pinned exactly: 2.13.0 is the CPU wheel on this machine's index (any other request
	# resolves to a multi-GB CUDA build); the grounding extra then finds it already installed
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev,sim,grounding]'
	touch $@

demo: venv
	$(BIN)/navpatch replay --synthetic --out $(OUT)/demo

test: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/pytest -q

lint: venv
	$(BIN)/ruff check .

format: venv
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: venv
	$(BIN)/navpatch bench latency --out $(OUT)/bench

clean:
	rm -rf $(OUT) .pytest_cache
