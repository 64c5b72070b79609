# Every target works on a fresh machine with Python 3.11 and the package registries.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PRESET ?= cpu
DATA ?=
# The synthetic benchmark used without DATA: empty for the default (the open world at 320 drives), or a
# named one: v1, randomised, randomised_mounts, mixed, open, arterial (mamv2xcalib_jax/synthetic/config.py).
BENCHMARK ?=
RUN_DIR ?= runs/$(PRESET)
ARGS ?=
# make test's pytest processes (pytest-xdist; each test file stays in one, with its compiled programs).
TEST_WORKERS ?= 2
# The cascade after the 20 deg model: each range warm-starts from the one before, and trains
# the steps at the same position in CASCADE_STEPS (the last one repeats for longer cascades),
# each capped at CASCADE_MINUTES.
CASCADE ?= 10 5
CASCADE_STEPS ?= 2500 5000
CASCADE_MINUTES ?= 15

.PHONY: install test train-stage1 train-stage2 train-cascade eval bench generate figure info clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade --quiet pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $@

install: $(BIN)/.installed

test: install
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile tests

train-stage1: install
	$(BIN)/mamv2xcalib train --stage 1 --preset $(PRESET) --run-dir $(RUN_DIR) $(if $(DATA),--data $(DATA))$(if $(BENCHMARK), --benchmark $(BENCHMARK)) $(ARGS)

train-stage2: install
	$(BIN)/mamv2xcalib train --stage 2 --preset $(PRESET) --run-dir $(RUN_DIR) $(if $(DATA),--data $(DATA))$(if $(BENCHMARK), --benchmark $(BENCHMARK)) $(ARGS)

train-cascade: install
	prev=20; set -- $(CASCADE_STEPS); for deg in $(CASCADE); do steps=$$1; [ $$# -gt 1 ] && shift; \
	  $(BIN)/mamv2xcalib train --stage 1 --max-deg $$deg --init-from $(RUN_DIR)/stage1_$${prev}deg \
	    --max-steps $$steps --time-budget $(CASCADE_MINUTES) --preset $(PRESET) --run-dir $(RUN_DIR) $(if $(DATA),--data $(DATA))$(if $(BENCHMARK), --benchmark $(BENCHMARK)) $(ARGS) || exit 1; \
	  prev=$$deg; done

eval: install
	$(BIN)/mamv2xcalib eval --preset $(PRESET) --run-dir $(RUN_DIR) $(if $(DATA),--data $(DATA))$(if $(BENCHMARK), --benchmark $(BENCHMARK)) $(ARGS)

# Kernel and whole-network timings on this machine (add ARGS="--presets cpu paper" for the paper sizes).
bench: install
	$(BIN)/python experiments/bench_kernels.py
	$(BIN)/python experiments/bench_model.py --presets cpu $(ARGS)

generate: install
	$(BIN)/mamv2xcalib generate $(ARGS)

info: install
	$(BIN)/mamv2xcalib info --preset $(PRESET) $(ARGS)

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache
