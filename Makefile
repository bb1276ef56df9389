# applepheno - every target sets itself up on a fresh machine.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
DATA    ?= data/sim300
EPOCHS  ?= 60
IMGSZ   ?= 640
WEIGHTS ?= models/yolov5s-apple.pt
NCNN_OUT ?= models

.PHONY: setup test lint demo train export-ncnn bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[device,sim,train,export,dev]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile tests

lint: $(STAMP)
	$(BIN)/ruff check .

demo: $(STAMP)
	$(BIN)/applepheno measure demo/pairs --out runs/demo/results.csv --overlay runs/demo/overlay --table

train: $(STAMP)
	$(BIN)/applepheno train --data $(DATA) --epochs $(EPOCHS) --imgsz $(IMGSZ)

export-ncnn: $(STAMP)
	$(BIN)/applepheno export ncnn --weights $(WEIGHTS) --out $(NCNN_OUT) --pnnx
	$(BIN)/applepheno export verify $(NCNN_OUT)

bench: $(STAMP)
	$(BIN)/applepheno bench --out bench/results

clean:
	rm -rf runs .pytest_cache .ruff_cache
