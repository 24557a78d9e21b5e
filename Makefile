# hafpipe — every target builds its own virtual environment first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
HAFPIPE := $(BIN)/hafpipe
export VTK_DEFAULT_OPENGL_WINDOW ?= vtkEGLRenderWindow

.PHONY: install demo test test-fast bench clean

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -r requirements.lock
	$(BIN)/pip install -q --no-deps --no-build-isolation -e .
	touch $@

install: $(STAMP)

## demo: the main job on the bundled default data
demo: $(STAMP)
	$(HAFPIPE) bench synthetic --planes 20 --out out/bench-synthetic

## test: the whole test suite (real-data tests skip where ../shared/data is absent)
test: $(STAMP)
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

## bench: accuracy/robustness/speed benchmarks, tables into docs/
bench: $(STAMP)
	$(HAFPIPE) bench synthetic --out docs/bench
	$(HAFPIPE) bench robustness --out docs/bench

clean:
	rm -rf $(VENV) out .pytest_cache
