# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
MEDIAPIPE_TASK := $(VENV)/share/embodiswap/hand_landmarker.task
DEMO_OUT ?= out/demo

.PHONY: venv demo test bench faults clean mediapipe-model zero-shot constraints

# Exact versions (a pip freeze of a venv that passed `make test`; `make constraints` writes it
# again): every fresh venv gets the same packages, so two machines give the same results
CONSTRAINTS := docker/constraints.txt

$(STAMP): pyproject.toml setup.py Makefile $(CONSTRAINTS)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip "setuptools>=64" wheel
	# the CPU build of torch that lies on this machine's disk, before anything can ask for torch
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -c $(CONSTRAINTS) -e '.[test,dask,depth,sam2]' && SAM2_BUILD_CUDA=0 $(BIN)/pip install -q -c $(CONSTRAINTS) --no-deps --no-build-isolation 'sam2>=1.1,<1.2'
	$(MAKE) mediapipe-model
	touch $(STAMP)

# The embedded hand backend: mediapipe without its opencv-contrib-python dependency (see the
# `hands` extra in pyproject.toml), and its hand model bundle built from the 0.10.21 wheel.
mediapipe-model: $(MEDIAPIPE_TASK)

$(MEDIAPIPE_TASK):
	$(BIN)/pip install -q -c $(CONSTRAINTS) --no-deps "mediapipe>=1.2,<1.3"
	$(BIN)/python -m embodiswap.models.hands.build_mediapipe_model --out $@

venv: $(STAMP)

demo: venv
	# synthetic demonstrations of all five actions -> UR10 + Robotiq 2F-85 composites with labels
	$(BIN)/embodiswap run --out $(DEMO_OUT)/demo.zarr --robot ur10_2f85 --source synthetic \
		--actions open,close,pour,cut,place --clips 1 --frames 36 --size 320x240 --seed 0 \
		--contact-sheet $(DEMO_OUT)/contact_sheet.png
	$(BIN)/embodiswap info $(DEMO_OUT)/demo.zarr
	# the policy: two more open clips (the held-out split is by clip), then vjepa-tiny (random weights)
	# trained on open and evaluated against the no-motion and train-mean baselines; one torch thread
	# (two threads ran 10x slower than one on a shared 2-core machine)
	$(BIN)/embodiswap run --out $(DEMO_OUT)/demo.zarr --robot ur10_2f85 --source synthetic \
		--actions open --clips 2 --frames 36 --size 320x240 --seed 1
	$(BIN)/embodiswap train --data $(DEMO_OUT)/demo.zarr --action open --out $(DEMO_OUT)/policy-open \
		--backbone vjepa-tiny --epochs 5 --batch-size 8 --threads 1
	$(BIN)/embodiswap evaluate --data $(DEMO_OUT)/demo.zarr --model $(DEMO_OUT)/policy-open

test: venv
	$(BIN)/lint-imports && $(BIN)/pytest -q

# The paper's zero-shot experiment in simulation: 5 actions, 20 trials each (resumes when run again)
zero-shot: venv
	$(BIN)/embodiswap zero-shot --out out/zero-shot --trials 20

# the fault campaign (tests/faults/campaign.py; tens of minutes, not part of `make test`)
faults: venv
	$(BIN)/python tests/faults/campaign.py

bench: venv
	$(BIN)/pytest -q -s tests/benchmarks

# after an upgrade that passed `make test`: record the venv's versions (torch stays the Makefile's)
constraints: venv
	{ echo "# pip freeze of a venv that passed make test (make constraints); torch is installed by the Makefile"; \
	  $(BIN)/pip freeze --exclude-editable | grep -v -i -e '^torch==' -e ' @ '; } > $(CONSTRAINTS)

clean:
	rm -rf $(VENV) out build dist *.egg-info
