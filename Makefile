# Two set-up commands for a fresh machine: `make demo` and `make test`.
# Both create .venv/ when missing and install the project into it.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO_OUT ?= demo_out

.PHONY: demo test test-slow lint bench clean

$(PY):
	$(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --upgrade -q "pip>=24"
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m jobs.demo out=$(DEMO_OUT)

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

lint: $(STAMP)
	$(PY) -m ruff check labelformer_core workflows jobs tests benchmarks

bench: $(STAMP)
	$(PY) benchmarks/iou.py
	$(PY) benchmarks/sim_speed.py
	$(PY) benchmarks/realism.py

clean:
	rm -rf $(DEMO_OUT) .pytest_cache
