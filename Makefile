# granmix: two commands do all the set-up on a fresh machine.
#   make run    create .venv, install pinned dependencies, run the main job
#   make test   same set-up, then the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-system bench lint docs clean fuzz

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml constraints.txt
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[all]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/granmix paper --out results/paper

test: $(STAMP)
	$(BIN)/python -m pytest -q

# the end-to-end checks in a real browser (Debian's chromium and chromium-driver)
test-system: $(STAMP)
	GRANMIX_SYSTEM=1 $(BIN)/python -m pytest -q -m system

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

# property and fuzz suite at length: FUZZ_EXAMPLES examples per test (counts in results/fuzz)
FUZZ_EXAMPLES ?= 1000
fuzz: $(STAMP)
	GRANMIX_FUZZ_PROFILE=fuzz GRANMIX_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) \
		$(BIN)/python -m pytest -q -p no:cacheprovider --hypothesis-show-statistics tests/fuzz

# the documentation site into site/, --strict, tutorials executed (GRANMIX_DOCS_EXECUTE=false
# and GRANMIX_DOCS_FAST=1 for a quick build without them)
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) results .pytest_cache site .cache
