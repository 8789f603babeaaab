# Two commands set up a fresh machine: `make demo` and `make test`.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PIP_STAMP := $(VENV)/.pip-installed

# (a venv installed before this stamp existed, and not older than pyproject.toml, counts as installed)
$(PIP_STAMP): pyproject.toml
	@if [ -f $(STAMP) ] && [ ! pyproject.toml -nt $(STAMP) ]; then touch $(PIP_STAMP); else \
	  command -v $(PY) >/dev/null 2>&1 || { echo "error: $(PY) not found (anklelang needs Python 3.11)"; exit 1; }; \
	  set -x; $(PY) -m venv $(VENV) && $(BIN)/pip install -q --upgrade pip && $(BIN)/pip install -q -e '.[dev]' && \
	  touch $(PIP_STAMP); fi

$(STAMP): $(PIP_STAMP)
	$(BIN)/python -m anklelang.kernel_cache  # compile the numba kernels now, with a message, not in the first run
	touch $(STAMP)

.PHONY: install demo test proof check clean browser calculix kernels
install: $(STAMP)

# after editing anklelang/physics/kernels.py: compile the kernels again now (a run would do it too, saying so)
kernels: $(STAMP)
	$(BIN)/python -m anklelang.kernel_cache

demo: $(STAMP)
	$(BIN)/anklec check specs/optimized.ankle
	$(BIN)/anklec run specs/optimized.ankle -o out/demo
	$(BIN)/anklec view specs/optimized.ankle --protocol ER30 --results out/demo -o out/demo/model.html

# The suite runs on TEST_WORKERS processes, one test file per process at a time (module fixtures
# are built once), the long files first in the order tests/conftest.py gives them (hence
# --no-loadscope-reorder: xdist would deal out the files with the most tests first); `make test
# TEST_WORKERS=0` runs it in this process only.
TEST_WORKERS ?= 2
# The concealed-effect diagnoses (tests marked `proof`: each a complete `anklec diagnose`, hundreds of
# static solves, 2-7 min of CPU apiece) are the diagnosis's proof tier, not part of `make test`:
# `make proof` runs them (benchmarks/concealed_effects.py measures the same cases with a table).
#
# On a fresh install the kernels are not compiled yet (~80 s of one core): `make test` then compiles
# them while the test files that compile none (EARLY_TESTS: the language, the IR, the geometry, the
# decks; no simulation) run on the other core, and runs the rest afterwards: two pytest summaries.
EARLY_TESTS = $(CHECK_TESTS) tests/test_lsdyna.py tests/test_viewer.py tests/test_bad_input_audit_3.py \
  tests/test_bone_turn.py tests/test_neutral_posture.py tests/test_run_vs_data.py tests/test_search_steps.py
# --durations: the suite's slowest tests are printed with every run (issue 16: the suite's time is measured
# from a fresh clone, and that log says where it went)
PYTEST_ALL = $(BIN)/python -m pytest tests -m "not proof" --durations=30 $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder)
test: $(PIP_STAMP) browser calculix
	@if [ -f $(STAMP) ]; then $(PYTEST_ALL); else \
	  echo "compiling the numba kernels (log: $(VENV)/kernels.log) while the tests that need none run"; \
	  ( $(BIN)/python -m anklelang.kernel_cache > $(VENV)/kernels.log 2>&1; echo $$? > $(VENV)/kernels.rc ) & \
	  $(BIN)/python -m pytest $(EARLY_TESTS) -m "not proof" -p no:xdist; early=$$?; wait; cat $(VENV)/kernels.log; \
	  [ "$$(cat $(VENV)/kernels.rc)" = 0 ] || { echo "error: the kernel compilation failed"; exit 1; }; \
	  touch $(STAMP); $(PYTEST_ALL) $(foreach f,$(EARLY_TESTS),--ignore=$(f)) || exit 1; exit $$early; fi

proof: $(STAMP)
	$(BIN)/python -m pytest tests -m proof $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist load)

# The fast tier (< 2 min on 2 cores): the language front end, the IR and the geometry, no simulations.
CHECK_TESTS := tests/test_language_parse.py tests/test_language_errors.py tests/test_language_overrides.py \
  tests/test_language_roundtrip.py tests/test_language_fuzz.py tests/test_ir.py tests/test_geometry.py \
  tests/test_table_declared_ir.py
check: $(STAMP)
	$(BIN)/python -m pytest $(CHECK_TESTS) -m "not slow" -x

# The viewer test renders in Debian's chromium; install it when we can, else that test skips.
browser:
	@command -v chromium >/dev/null 2>&1 || { command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ] && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) || \
	  echo "note: chromium not installed; the viewer browser test will be skipped"; }

# The CalculiX tests run Debian's ccx (calculix-ccx 2.20); install it when we can, else they skip.
calculix:
	@command -v ccx >/dev/null 2>&1 || { command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ] && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq calculix-ccx >/dev/null) || \
	  echo "note: calculix-ccx not installed; the CalculiX solver tests will be skipped"; }

clean:
	rm -rf $(VENV) out
