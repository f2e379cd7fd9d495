# cimodel: `make demo` builds the default patient model with pictures; `make test` runs the tests.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO := build/demo

.PHONY: install demo test test-slow bench lint clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/cimodel generate --out $(DEMO)
	$(BIN)/cimodel ssm modes --out $(DEMO)/ssm_modes.png
	$(BIN)/cimodel anatomy profile --n 200 --out $(DEMO)/st_profile.png
	@echo "demo written to $(DEMO)/ (open $(DEMO)/report.html)"

test: $(STAMP)
	$(BIN)/pytest -m "not slow"

test-slow: $(STAMP)
	$(BIN)/pytest -m slow || [ $$? -eq 5 ]

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py --out BENCHMARKS.md

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks

clean:
	rm -rf build .pytest_cache
