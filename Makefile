# Two entry points: `make demo` and `make test`. Both create .venv and install into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test venv clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/gnv2 data synth --out demo/data --n 240 --imgsz 128 --seed 0
	@status=0; $(BIN)/gnv2 ablate --grid configs/ablation/table6.yaml --data demo/data/data.yaml --out demo/table6 \
	  --epochs 5 --imgsz 96 --batch 16 --workers 1 --set optimizer=AdamW --set lr0=0.002 --set nbs=16 \
	  --set warmup_epochs=1 --set warmup_min_iters=0 --set close_mosaic=2 --set plots=false || status=$$?; \
	cat demo/table6/report.md; echo; echo "demo report: demo/table6/report.md (+ results.csv/json, curves_table6.png, complexity.png)"; \
	$(BIN)/gnv2 export --weights demo/table6/table6-gnv2-s0/train/weights/best.pt --format onnx \
	  --data demo/data/data.yaml --out demo/gnv2.onnx || echo "demo: ONNX export failed (the grid report above stands)"; \
	exit $$status

test: $(STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider

clean:
	rm -rf $(VENV) build *.egg-info
