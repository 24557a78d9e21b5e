# hafpipe — every target builds its own virtual environment first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
HAFPIPE := $(BIN)/hafpipe
export VTK_DEFAULT_OPENGL_WINDOW ?= vtkEGLRenderWindow

.PHONY: install demo test test-fast bench batch clean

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

## batch: every consecutive pair of an Oxford-style sequence, e.g.
##   make -j2 batch SEQ=../shared/data/vgg/model_house   → out/model_house/<a>-<b>/
SEQ ?=
BATCH_OUT = out/$(notdir $(patsubst %/,%,$(SEQ)))
batch: $(STAMP)
	@test -n "$(SEQ)" || { echo "usage: make batch SEQ=<sequence dir> [CONFIG=<preset>]"; exit 2; }
	$(HAFPIPE) batch-makefile $(SEQ) --out $(BATCH_OUT) --hafpipe $(abspath $(HAFPIPE)) $(if $(CONFIG),--config $(CONFIG))
	$(MAKE) -f $(BATCH_OUT)/batch.mk all

clean:
	rm -rf $(VENV) out .pytest_cache
