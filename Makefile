# Two entry points, each doing its own set-up on a fresh machine:
#   make demo   - create .venv, install everything, run the main job on the embedded default
#   make test   - create .venv, install everything, run ruff, mypy and pytest (the docs too)
#   make docs   - the users' manual, site/ from docs/
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SAMPLES ?= $(or $(WOMD_SAMPLES_DIR),../shared/womd_samples)

.PHONY: demo test docs cards lint bench clean

$(STAMP): pyproject.toml Makefile setup.py womd_tools/scenario/_scenario_wire.c  # the install builds the C reader
	$(PYTHON) -m venv $(VENV)
	# -qq: errors only (the machine's own pip settings warn of index folders it lacks)
	$(BIN)/pip install -qq --upgrade pip
	# torch pinned to its CPU build: an open range can resolve to a CUDA build.
	$(BIN)/pip install -qq "torch==2.13.0"
	$(BIN)/pip install -qq -e ".[train,ray,dev,docs]"
	# Scenario protos: the official wheel, without its unresolvable pins.
	$(BIN)/pip install -qq --no-deps "waymo-open-dataset-tf-2-12-0==1.6.7"
	touch $(STAMP)

# The main job: a small synthetic world through every stage, a smoke training of the CMP
# network on it and its evaluation, IRL of the cost and the planning report, and the real WOMD samples through every stage where
# they are present.
demo: $(STAMP)
	$(BIN)/womd-prep job=synth_small
	$(BIN)/python train.py experiment=smoke fusion=early hydra.run.dir=outputs/train/demo
	$(BIN)/python evaluate.py report=prediction out=outputs/eval/demo \
		'report.checkpoints=[outputs/train/demo/checkpoints/last.ckpt]'
	$(BIN)/python train.py model=irl data=synth_small prediction=cmp ranker=maxent hydra.run.dir=outputs/train/demo_irl \
		prediction.checkpoint=outputs/train/demo/checkpoints/last.ckpt
	$(BIN)/python evaluate.py report=planning out=outputs/planning/demo report.max_windows=60 \
		report.networks.cmp=outputs/train/demo/checkpoints/last.ckpt
	$(BIN)/womd-prep explore out=outputs/synth_small
	$(BIN)/python evaluate.py report=explore out=outputs/planning/demo \
		report.weights=outputs/train/demo_irl/weights.json report.prediction=cmp \
		report.checkpoint=outputs/train/demo/checkpoints/last.ckpt
	@if [ -f $(SAMPLES)/motion_data_one_scenario.tfrecord ]; then \
		$(BIN)/womd-prep inspect $(SAMPLES)/motion_data_one_scenario.tfrecord $(SAMPLES)/motion_data_one_example.tfrecord && \
		WOMD_SAMPLES_DIR=$(SAMPLES) $(BIN)/womd-prep job=sample; \
	else echo "real WOMD samples not found in $(SAMPLES) (set WOMD_SAMPLES_DIR); skipped them"; fi

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/pytest
	$(BIN)/pytest -m slow   # crash-anywhere (20 kill points) and random signals (40 trials)

# The committed data cards (data_cards/), rebuilt from their jobs; a test fails when they
# are not what the jobs write.
cards: $(STAMP)
	$(BIN)/womd-prep job=synth_small card.dir=data_cards force=true progress=false
	WOMD_SAMPLES_DIR=$(SAMPLES) $(BIN)/womd-prep job=sample card.dir=data_cards force=true progress=false

# Material's banner about its successor is not for this project's users.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict
	@echo "the manual: site/index.html"

bench: $(STAMP)
	$(BIN)/python bench/read.py
	$(BIN)/python bench/prep.py
	$(BIN)/python bench/scaling.py
	$(BIN)/python bench/startup.py
	$(BIN)/python bench/synth.py
	$(BIN)/python bench/train.py
	$(BIN)/python bench/plan.py --data outputs/synth_small --cmp outputs/train/demo/checkpoints/last.ckpt

clean:
	rm -rf $(VENV)
