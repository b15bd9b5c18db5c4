# NavPatch: `make demo` runs one closed-loop Mixed-A trial with every service its own process over
# Zenoh (out/demo/report.json, map.png); `make test` runs the tests.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
OUT    ?= out

.PHONY: demo demo-synthetic test lint format bench calibrate ablation config-doc clean venv

# Each target installs the extras it needs, no more: the demo the simulator and the viewers (`sim`,
# `view`), the tests everything they import (`dev`, `sim`, `view`, `grounding`: torch and
# transformers, about 1.8 GB).
PIP = $(BIN)/python -m pip install --quiet --disable-pip-version-check

venv: $(VENV)/.installed-all

$(VENV)/.created:
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) --upgrade pip
	touch $@

$(VENV)/.installed-base: pyproject.toml $(VENV)/.created
	$(PIP) -e .
	touch $@

$(VENV)/.installed-sim: pyproject.toml $(VENV)/.created
	$(PIP) -e '.[sim]'
	touch $@

# the simulator and the viewers (`view`: the ablation's and the latency bench's plots)
$(VENV)/.installed-sim-view: pyproject.toml $(VENV)/.created
	$(PIP) -e '.[sim,view]'
	touch $@ $(VENV)/.installed-sim $(VENV)/.installed-view $(VENV)/.installed-base

$(VENV)/.installed-view: pyproject.toml $(VENV)/.created
	$(PIP) -e '.[view]'
	touch $@ $(VENV)/.installed-base

$(VENV)/.installed-dev: pyproject.toml $(VENV)/.created
	$(PIP) -e '.[dev]'
	touch $@

$(VENV)/.installed-all: pyproject.toml $(VENV)/.created
	# torch pinned exactly: 2.13.0 is the CPU wheel on this machine's index (any other request
	# resolves to a multi-GB CUDA build); the grounding extra then finds it already installed
	$(PIP) torch==2.13.0
	$(PIP) -e '.[dev,sim,grounding,view]'
	touch $@ $(VENV)/.installed-base $(VENV)/.installed-sim $(VENV)/.installed-dev \
		$(VENV)/.installed-sim-view $(VENV)/.installed-view

demo: $(VENV)/.installed-sim-view
	$(BIN)/navpatch sim demo --layout mixed_a --transport zenoh --out $(OUT)/demo

demo-synthetic: $(VENV)/.installed-base
	$(BIN)/navpatch replay --synthetic --out $(OUT)/demo-synthetic

test: $(VENV)/.installed-all
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/pytest -q

lint: $(VENV)/.installed-dev
	$(BIN)/ruff check .

format: $(VENV)/.installed-dev
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(VENV)/.installed-view
	$(BIN)/navpatch bench latency --out $(OUT)/bench

calibrate: $(VENV)/.installed-sim
	$(BIN)/navpatch bench calibrate --out $(OUT)/calibration

ablation: $(VENV)/.installed-sim-view
	$(BIN)/navpatch bench ablation --trials 10 --out $(OUT)/ablation

# docs/configuration.md from the settings models (a test fails when it is not regenerated)
config-doc: $(VENV)/.installed-base
	$(BIN)/navpatch config-doc --out docs/configuration.md

clean:
	rm -rf $(OUT) .pytest_cache
