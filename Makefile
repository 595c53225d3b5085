# safe-envs: every target creates and uses the local virtual environment .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
EXTRAS := dev,train,render,report,hj,ray,docs,mujoco
# what the demo runs (training, rendering, the report, the HJ tables): a smaller, quicker
# install; the full one (test, docs, sweeps) covers it too
DEMO_STAMP := $(VENV)/.demo-stamp
DEMO_EXTRAS := train,render,report,hj

.PHONY: install test test-slow demo examples figures region-map tables proofs sweep lint typecheck bench docs clean

$(PY):
	$(PYTHON) -m venv $(VENV)

# torch first: TORCH is the requirement, TORCH_INDEX an index to take it from. The default
# pin is served as a CPU build by the package index of the machines this project is developed
# on; elsewhere a plain torch requirement may pull a multi-GB CUDA build, so pass
#   make demo TORCH=torch TORCH_INDEX=https://download.pytorch.org/whl/cpu
TORCH ?= torch==2.13.0
TORCH_INDEX ?=
# pip says nothing while it unpacks the wheels it collected (over a minute for the full set):
# while a command runs, a line every 10 s says it is still at work
define busy
	@$(1) & pid=$$!; t=0; while kill -0 $$pid 2>/dev/null; do sleep 1; t=$$((t + 1)); \
		if [ $$((t % 10)) -eq 0 ] && kill -0 $$pid 2>/dev/null; then \
			echo "  ... pip still at work ($$t s)"; fi; done; wait $$pid
endef

define pip_install
	@echo "installing $(TORCH), then safe-envs with the extras $(1) into $(VENV) (pip's progress below)"
	$(call busy,$(PY) -m pip install --progress-bar on $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX)) "$(TORCH)")
	$(call busy,$(PY) -m pip install --progress-bar on -e ".[$(1)]")
endef

$(STAMP): pyproject.toml | $(PY)
	$(call pip_install,$(EXTRAS))
	touch $(STAMP) $(DEMO_STAMP)

$(DEMO_STAMP): pyproject.toml | $(PY)
	$(call pip_install,$(DEMO_EXTRAS))
	touch $(DEMO_STAMP)

install: $(STAMP)

# the linter and the formatter first (rules and thresholds in pyproject.toml), then the suite
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest

test-slow: $(STAMP)
	$(PY) -m pytest -m slow

demo: $(DEMO_STAMP)
	SDL_VIDEODRIVER=dummy $(PY) -m eval.demo --out reports/demo

# the chapter's examples into reports/examples (untracked; `make figures` refreshes docs/figures)
examples: $(STAMP)
	SDL_VIDEODRIVER=dummy $(PY) -m eval.examples --out reports/examples

# the map of the certified region: rewrites docs/region-map.md and its heat maps in
# docs/figures (the page names the machine and the time it took)
region-map: $(STAMP)
	SDL_VIDEODRIVER=dummy MPLBACKEND=Agg $(PY) -m eval.region_map --out docs/region-map.md \
		--figures docs/figures

# the docs' figures: rewrites the tracked files in docs/figures. The chapter's examples,
# then the report figures of the built-in controllers (deterministic: the same on any machine),
# the first episode of seed 0 (the summary charts: 3 seeds x 2 episodes), copied from
# reports/figures (the animations stay there)
FIGURES := reports/figures
figures: $(STAMP)
	SDL_VIDEODRIVER=dummy $(PY) -m eval.examples --out docs/figures
	SDL_VIDEODRIVER=dummy $(PY) -m eval --env safe_envs/ArmReach-v0 safe_envs/AdaptiveCruise-v0 \
		--policy nominal clf_cbf --shield none cbf --episodes 2 --seeds 0 1 2 --no-progress \
		--out $(FIGURES)/builtin
	SDL_VIDEODRIVER=dummy $(PY) -m eval.hj_comparison --episodes 1 --seeds 0 --no-progress \
		--out $(FIGURES)/hj
	SDL_VIDEODRIVER=dummy $(PY) -m eval --env safe_envs/TorqueArmReach-v0 --compare nominal:none \
		nominal:cbf clf_cbf --episodes 1 --seeds 0 --no-progress --no-animate --out $(FIGURES)/torque
	for f in ArmReach_paths ArmReach_barrier ArmReach_summary AdaptiveCruise_signals; do \
		cp $(FIGURES)/builtin/$$f.png docs/figures/report_$$f.png; done
	cp $(FIGURES)/hj/AdaptiveCruise_signals.png docs/figures/hj_AdaptiveCruise_signals.png
	cp $(FIGURES)/torque/TorqueArmReach_paths.png docs/figures/torque_arm_paths.png
	cp $(FIGURES)/torque/TorqueArmReach_signals.png docs/figures/torque_arm_signals.png

# the HJ value tables shipped in safe_envs/data/hj (JAX; about half a minute)
tables: $(STAMP)
	$(PY) -m wrappers.hj ship

# the shipped proofs in safe_envs/data/proofs (interval branch-and-bound; seconds), then
# their re-check without the search (what the test suite runs)
proofs: $(STAMP)
	$(PY) -m wrappers.certify --env safe_envs/AdaptiveCruise-v0 --prove \
		--out safe_envs/data/proofs/AdaptiveCruise-v0.json
	$(PY) -m wrappers.certify --env safe_envs/AdaptiveCruise-v0 --prove --parameters \
		--out safe_envs/data/proofs/AdaptiveCruise-v0-mass.json
	$(PY) -m wrappers.certify --check safe_envs/data/proofs/AdaptiveCruise-v0.json
	$(PY) -m wrappers.certify --check safe_envs/data/proofs/AdaptiveCruise-v0-mass.json

# the training table: SAC, 3 seeds, with and without the CBF shield, 100 evaluation
# episodes per seed (about an hour on 2 cores; docs/training.md, "Default algorithm and budget")
sweep: $(STAMP)
	$(PY) -m train.sweep --algo sac --seeds 0 1 2 --shields none cbf --log-folder runs/sweep \
		--eval-episodes 100

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy

# the docs site (mkdocs.yml, docs/*.md, the API reference from the docstrings) into site/
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site

bench: $(STAMP)
	$(PY) benchmarks/env_step.py
	$(PY) benchmarks/filter_latency.py
	$(PY) benchmarks/hj.py

clean:
	rm -rf $(VENV) build site *.egg-info .pytest_cache .mypy_cache .ruff_cache
