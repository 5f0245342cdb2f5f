# `make demo` and `make test` work on a fresh clone: they create .venv and install into it first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/chorus demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/chorus bench bus
	$(BIN)/chorus bench restart
	$(BIN)/chorus bench sim
	$(BIN)/chorus bench wbc
	$(BIN)/chorus bench headset
	$(BIN)/chorus bench recorder
	$(BIN)/chorus bench dataset
	$(BIN)/chorus bench policy
	$(BIN)/chorus bench choice-heads
	$(BIN)/chorus bench locomotion

clean:
	rm -rf $(VENV) build *.egg-info
