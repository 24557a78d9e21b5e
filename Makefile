# hafpipe — every target builds its own virtual environment first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
HAFPIPE := $(BIN)/hafpipe
export VTK_DEFAULT_OPENGL_WINDOW ?= vtkEGLRenderWindow

.PHONY: install demo test test-fast bench bench-scale bench-speed eval batch data-samples clean

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -r requirements.lock
	$(BIN)/pip install -q --no-deps --no-build-isolation -e .
	touch $@

install: $(STAMP)

## demo: the whole pipeline on the bundled calibrated sample → out/corner/
demo: $(STAMP)
	$(HAFPIPE) run data_samples/corner_1.png data_samples/corner_2.png \
	    --cameras data_samples/corner_1.P data_samples/corner_2.P --out out/corner
	@echo "Results: out/corner/report.html (open it in a browser), summary.json, pictures in out/corner/render/"

## test: the whole test suite (real-data tests skip where ../shared/data is absent)
test: $(STAMP)
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

## bench: accuracy/robustness/speed benchmarks, tables into docs/bench/
bench: $(STAMP)
	$(HAFPIPE) bench synthetic --out docs/bench
	$(HAFPIPE) bench robustness --out docs/bench
	$(HAFPIPE) bench affine --out docs/bench
	$(HAFPIPE) bench normals --out docs/bench
	$(HAFPIPE) bench rhe --out docs/bench
	$(HAFPIPE) bench affine-speed --out docs/bench
	$(HAFPIPE) bench uncertainty --out docs/bench
	$(HAFPIPE) bench sample-noise --out docs/bench

## bench-scale: peak memory and time of `hafpipe run` against image size (0.3–24 MP) and
## the working size's cost (about 30 min on 2 cores) → docs/bench/scale.md, working_size.md
bench-scale: $(STAMP)
	$(HAFPIPE) bench scale --by-stage --out docs/bench
	$(HAFPIPE) bench working-size --out docs/bench

## bench-speed: old commit vs this tree on the demo (interleaved, min/median), matching vs OpenCV ASIFT, stage scaling 1k–100k matches
bench-speed: $(STAMP)
	$(HAFPIPE) bench speed --old 6b5b578 --out docs/bench
	$(HAFPIPE) bench stage-scaling --out docs/bench

## eval: the public benchmarks in ../shared/data → docs/results/ (eval planes keeps its
##   run folders in docs/results/cache/planes-model_house/: a rerun skips what is done)
DATA ?= ../shared/data
eval: $(STAMP)
	$(HAFPIPE) eval vgg $(DATA)/vgg/model_house --out docs/results --json docs/results/vgg.json
	$(HAFPIPE) eval adelaide $(DATA)/adelaidermf_h --out docs/results --json docs/results/adelaide.json
	$(HAFPIPE) eval homogr $(DATA)/homogr --out docs/results --seeds 5 --sweep 1,3,4,6 --json docs/results/homogr.json
	$(HAFPIPE) eval oxford $(DATA)/oxford_affine/graf --out docs/results --seeds 5 --sweep 1,3,4,6 --json docs/results/oxford.json
	$(HAFPIPE) eval crossval --option estimate.magsac_cutoff --values 2,3,5,8 --homogr $(DATA)/homogr --oxford $(DATA)/oxford_affine/graf --methods dlt,dlt@refined,ha@asift,ha@refined --seeds 3 --out docs/results
	$(HAFPIPE) eval crossval --option estimate.scoring --values magsac,msac --homogr $(DATA)/homogr --oxford $(DATA)/oxford_affine/graf --methods dlt,dlt@refined,ha@asift,ha@refined --seeds 3 --out docs/results
	$(HAFPIPE) eval crossval --option estimate.lo_fit --values joint,points --homogr $(DATA)/homogr --oxford $(DATA)/oxford_affine/graf --methods dlt,dlt@refined,ha@asift,ha@refined --seeds 3 --out docs/results
	$(HAFPIPE) eval crossval --option estimate.threshold --values 2,1,1.5,3 --homogr $(DATA)/homogr --oxford $(DATA)/oxford_affine/graf --methods dlt,dlt@refined,ha@asift,ha@refined --seeds 3 --out docs/results
	$(HAFPIPE) eval crossval --option segment.spatial_weight --values 0.06,0,0.03,0.2 --adelaide $(DATA)/adelaidermf_h --planes $(DATA)/vgg/model_house --seeds 3 --out docs/results
	$(HAFPIPE) eval crossval --option segment.min_coherence --values 0.5,0,0.3 --adelaide $(DATA)/adelaidermf_h --planes $(DATA)/vgg/model_house --seeds 3 --out docs/results
	$(HAFPIPE) eval crossval --option segment.merge_label_cost --values 1,0,0.5,2 --adelaide $(DATA)/adelaidermf_h --planes $(DATA)/vgg/model_house --seeds 3 --out docs/results
	$(HAFPIPE) eval evd $(DATA)/evd --out docs/results --json docs/results/evd.json
	$(HAFPIPE) eval wadham $(DATA)/vgg/wadham_college --out docs/results --json docs/results/wadham.json
	$(HAFPIPE) eval planes $(DATA)/vgg/model_house --out docs/results --json docs/results/planes.json

## data-samples: regenerate data_samples/ (deterministic; --check compares bytes)
data-samples: $(STAMP)
	$(BIN)/python scripts/make_data_samples.py

## batch: every consecutive pair of an Oxford-style sequence, e.g.
##   make -j2 batch SEQ=../shared/data/vgg/model_house   → out/model_house/<a>-<b>/
SEQ ?=
BATCH_OUT = out/$(notdir $(patsubst %/,%,$(SEQ)))
batch: $(STAMP)
	@test -n "$(SEQ)" || { echo "usage: make batch SEQ=<sequence dir> [CONFIG=<preset>]"; exit 2; }
	$(HAFPIPE) batch-makefile $(SEQ) --out $(BATCH_OUT) --hafpipe $(abspath $(HAFPIPE)) $(if $(CONFIG),--config $(CONFIG))
	$(MAKE) -f $(BATCH_OUT)/batch.mk batch

clean:
	rm -rf $(VENV) out .pytest_cache
