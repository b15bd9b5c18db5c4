# NavPatch: `make demo` runs one closed-loop Mixed-A trial with every service its own process over
# Zenoh (out/demo/report.json, map.png); `make test` runs the tests.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
OUT    ?= out

.PHONY: demo demo-synthetic test lint format bench calibrate ablation clean venv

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
	$(BIN)/navpatch sim demo --layout mixed_a --transport zenoh --out $(OUT)/demo

demo-synthetic: venv
	$(BIN)/navpatch replay --synthetic --out $(OUT)/demo-synthetic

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

calibrate: venv
	$(BIN)/navpatch bench calibrate --out $(OUT)/calibration

ablation: venv
	$(BIN)/navpatch bench ablation --trials 10 --out $(OUT)/ablation

clean:
	rm -rf $(OUT) .pytest_cache
