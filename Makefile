# applepheno - every target sets itself up on a fresh machine.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
# Exact versions the suite passed with (make lock refreshes them); pyproject.toml keeps the loose ranges.
LOCK    := requirements.lock
EXTRAS  := device,sim,train,export,cluster,dev
DATA    ?= data/sim300
EPOCHS  ?= 60
IMGSZ   ?= 640
WEIGHTS ?= models/yolov5s-apple.pt
NCNN_OUT ?= models

.PHONY: setup lock test lint demo train export-ncnn bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml $(LOCK)
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q -c $(LOCK) --upgrade pip
	$(BIN)/pip install -q -c $(LOCK) torch==2.13.0
	$(BIN)/pip install -q -c $(LOCK) -e '.[$(EXTRAS)]'
	touch $(STAMP)

# Resolve today's newest versions within pyproject.toml's ranges in a scratch venv, write them to the lock,
# then rebuild .venv from it and run the suite: a lock is only committed once the tests pass with it.
lock:
	rm -rf .venv-lock
	$(PY) -m venv .venv-lock
	.venv-lock/bin/pip install -q --upgrade pip
	.venv-lock/bin/pip install -q torch==2.13.0
	.venv-lock/bin/pip install -q -e '.[$(EXTRAS)]'
	{ echo "# make lock, $$(date -u +%F): exact versions for make setup (pip -c); loose ranges: pyproject.toml"; \
	  .venv-lock/bin/pip freeze --all --exclude-editable | sed 's/^torch==.*/torch==2.13.0/'; } > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK)
	rm -rf .venv-lock
	$(MAKE) test

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile tests

lint: $(STAMP)
	$(BIN)/ruff check .

demo: $(STAMP)
	$(BIN)/applepheno measure demo/pairs --out runs/demo/results.csv --overlay runs/demo/overlay --table

# The simulator set is generated when missing; --paper-augment materialises the paper's 1200-image split.
# On a CPU, one torch thread per process trains fastest (OMP spin-waiting hurts on a shared machine).
# RECT=1 trains at the photos' aspect; INIT=W starts from W's weights (the shipped model: 640 px, then
# 960 px and 1280 px fine-tunes: models/yolov5s-apple-training/COMMAND*.txt).
VARIANT ?= s
THREADS ?= 1
train: $(STAMP)
	test -f $(DATA)/data.yaml || $(BIN)/applepheno sim dataset --images 300 --seed 1 --out $(DATA) --imgsz $(IMGSZ)
	OMP_NUM_THREADS=$(THREADS) $(BIN)/applepheno train --data $(DATA) --paper-augment --variant $(VARIANT) \
		--epochs $(EPOCHS) --imgsz $(IMGSZ) --threads $(THREADS) $(if $(RECT),--rect) $(if $(INIT),--weights $(INIT))

export-ncnn: $(STAMP)
	$(BIN)/applepheno export ncnn --weights $(WEIGHTS) --out $(NCNN_OUT) --pnnx
	$(BIN)/applepheno export verify $(NCNN_OUT)

bench: $(STAMP)
	$(BIN)/applepheno bench --out bench/results

clean:
	rm -rf runs .pytest_cache .ruff_cache
