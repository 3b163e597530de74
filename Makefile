# Two entry points: `make demo` and `make test`. Both create .venv and install into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
comma  := ,

.PHONY: demo test venv clean slam-example readme-figure

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

venv: $(STAMP)

# The main job on built-in data: synthetic barn scenes, the demo grid (configs/ablation/demo.yaml: YOLOv8n
# and GNV2 from scratch, the default recipe), its report with CPU latency, GNV2 exported to ONNX and one
# frame predicted with the SLAM filter's view (boxes, dynamic mask, kept/dropped ORB keypoints).
DEMO := demo

demo: $(STAMP)
	@start=$$(date +%s); \
	$(BIN)/gnv2 data synth --out $(DEMO)/data --n 240 --imgsz 128 --seed 0 && \
	$(BIN)/gnv2 ablate --grid configs/ablation/demo.yaml --data $(DEMO)/data/data.yaml --out $(DEMO)/grid --workers 1 && \
	$(BIN)/gnv2 export --weights $(DEMO)/grid/demo-gnv2-s0/train/weights/best.pt --format onnx \
	  --data $(DEMO)/data/data.yaml --out $(DEMO)/gnv2.onnx && \
	frame=$$(ls $(DEMO)/data/images/val/*.jpg | head -n 1) && \
	$(BIN)/gnv2 predict --weights $(DEMO)/gnv2.onnx --source $$frame --out $(DEMO)/predict --features orb && \
	echo && cat $(DEMO)/grid/report.md && echo && \
	echo "demo: report    $(DEMO)/grid/report.md (results.csv, results.json, latency.json)" && \
	echo "demo: plots     $(DEMO)/grid/curves_demo.png $(DEMO)/grid/tradeoff.png $(DEMO)/grid/complexity.png" && \
	echo "demo: ONNX      $(DEMO)/gnv2.onnx (GNV2, FP32, with its metadata)" && \
	echo "demo: predicted $(DEMO)/predict/$$(basename $${frame%.*}).jpg (boxes, dynamic mask tinted, ORB keypoints kept green / dropped red)" && \
	echo "demo: $$(( $$(date +%s) - start )) s after the install"

test: $(STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider --durations=5

# The C++ SLAM front end (examples/slam_frontend) on one frame: export for OpenCV's DNN, build, run, print JSON.
# Weights: SLAM_WEIGHTS=path/best.pt, else the GNV2 that `make demo` trained, else the zoo GNV2 with random
# weights (then expect no detections: the run shows the pipeline, not a detector).
SLAM_BUILD   := build/slam_frontend
SLAM_WEIGHTS ?= $(firstword $(wildcard demo/grid/demo-gnv2-s0/train/weights/best.pt) gnv2)
SLAM_ZOO     := $(if $(filter %.pt,$(SLAM_WEIGHTS)),,yes)

slam-example: $(STAMP)
	@command -v cmake >/dev/null && command -v c++ >/dev/null || { echo "slam-example: needs cmake, a C++17 \
	  compiler and OpenCV's dev files (apt-get install cmake g++ libopencv-dev)"; exit 1; }
	$(BIN)/gnv2 data synth --out $(SLAM_BUILD)/frames --n 2 --imgsz 640 --seed 0
	$(BIN)/gnv2 export --weights $(SLAM_WEIGHTS) --format onnx-opencv $(if $(SLAM_ZOO),--imgsz 320) \
	  --out $(SLAM_BUILD)/gnv2-opencv.onnx
	cmake -S examples/slam_frontend -B $(SLAM_BUILD) -DCMAKE_BUILD_TYPE=Release
	cmake --build $(SLAM_BUILD) -j 2
	@frame=$$(ls $(SLAM_BUILD)/frames/images/*/*.jpg | head -n 1); set -x; \
	$(SLAM_BUILD)/slam_frontend $(SLAM_BUILD)/gnv2-opencv.onnx $$frame $(if $(SLAM_ZOO),--classes class0$(comma)class19) \
	  --mask $(SLAM_BUILD)/mask.png --draw $(SLAM_BUILD)/drawn.jpg
	@echo "slam-example: boxes and kept/dropped keypoints above; $(SLAM_BUILD)/drawn.jpg shows them, $(SLAM_BUILD)/mask.png is the mask"
	@$(if $(SLAM_ZOO),echo "slam-example: random-weight zoo GNV2 (its classes are named class0..79; COCO's person and cow are 0 and 19); run make demo first or pass SLAM_WEIGHTS=best.pt for real detections")

# The README's trade-off figure: the demo report's tradeoff.png (run `make demo` first).
DEMO_REPORT ?= demo/grid

readme-figure:
	@test -s $(DEMO_REPORT)/tradeoff.png || { echo "readme-figure: no $(DEMO_REPORT)/tradeoff.png;" \
	  "run make demo first (or pass DEMO_REPORT=the demo's --out folder)"; exit 1; }
	mkdir -p docs/img
	cp $(DEMO_REPORT)/tradeoff.png docs/img/tradeoff.png
	@echo "readme-figure: docs/img/tradeoff.png <- $(DEMO_REPORT)/tradeoff.png (commit it with the README)"

clean:
	rm -rf $(VENV) build *.egg-info
