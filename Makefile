# safe-envs: every target creates and uses the local virtual environment .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
EXTRAS := dev,train,render,report,hj,ray

.PHONY: install test test-slow demo examples tables sweep lint typecheck bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)

# torch first, pinned: this machine serves a CPU build of exactly this version
# from disk; a looser requirement would download a multi-GB CUDA build.
$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[$(EXTRAS)]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

test-slow: $(STAMP)
	$(PY) -m pytest -m slow

demo: $(STAMP)
	SDL_VIDEODRIVER=dummy $(PY) -m eval.demo --out reports/demo

examples: $(STAMP)
	SDL_VIDEODRIVER=dummy $(PY) -m eval.examples --out docs/figures

# the HJ value tables shipped in safe_envs/data/hj (JAX; about half a minute)
tables: $(STAMP)
	$(PY) -m wrappers.hj ship

# the README's training table: SAC, 3 seeds, with and without the CBF shield (about 30 min)
sweep: $(STAMP)
	$(PY) -m train.sweep --algo sac --seeds 0 1 2 --log-folder runs/sweep --eval-episodes 50

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(PY) benchmarks/env_step.py
	$(PY) benchmarks/filter_latency.py
	$(PY) benchmarks/hj.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
