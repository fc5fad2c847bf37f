# Two set-up commands for a fresh machine: `make demo` and `make test`.
# Both create .venv/ when missing and install the project into it.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO_OUT ?= demo_out

.PHONY: demo test test-slow lint bench data clean

$(PY):
	$(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --upgrade -q "pip>=24"
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m jobs.demo output=$(DEMO_OUT)

test: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadfile

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

lint: $(STAMP)
	$(PY) -m ruff check labelformer_core workflows jobs tests benchmarks
	$(PY) -m ruff format --check labelformer_core workflows jobs tests benchmarks

# The data the benchmarks, configs and model cards assume: simulated train / val sets per domain and
# the first stage's track rows of each with both detectors (out/fs/<set>-<weak|strong>). Each folder is
# made once (a `.made` stamp is written when its command succeeds); delete it to remake it. About 2 h
# on 2 cores.
SETS := urban-train:urban:30:100 urban-train2:urban:30:200 urban-val:urban:6:900 highway-train:highway:30:100 highway-val:highway:6:900
LABELFORMER := $(VENV)/bin/labelformer

data: $(STAMP)
	@for s in $(SETS); do \
	  IFS=: read name preset n seed <<< "$$s"; \
	  test -f data/$$name/.made || { $(LABELFORMER) simulate output=data/$$name preset=$$preset \
	    num_snippets=$$n seed=$$seed && touch data/$$name/.made; } || exit 1; \
	  for d in weak strong; do \
	    ckpt=models/detector_$$preset$$( [ $$d = strong ] && echo _strong ).pt; \
	    test -f out/fs/$$name-$$d/.made || { $(LABELFORMER) first-stage input=data/$$name \
	      output=out/fs/$$name-$$d detector.checkpoint=$$ckpt track_rows=true && touch out/fs/$$name-$$d/.made; } || exit 1; \
	  done; \
	done

bench: $(STAMP)
	$(PY) benchmarks/iou.py
	$(PY) benchmarks/sim_speed.py
	$(PY) benchmarks/realism.py

clean:
	rm -rf $(DEMO_OUT) .pytest_cache
