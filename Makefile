# Quick start: `make run` (the main job on the emulated bench) and `make test`.
# Both create .venv with the project installed when it is missing or stale.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup run test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# torch first, pinned: on this machine kind it is a CPU build on local disk;
	# anything else would pull a CUDA build of several GB.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[test,cluster,live]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/orient run $(ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest -q $(ARGS)

bench: $(STAMP)
	$(BIN)/orient bench $(ARGS)

clean:
	rm -rf $(VENV) build *.egg-info
