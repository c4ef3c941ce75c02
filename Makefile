# Two entry points: `make demo` and `make test`. Both bootstrap .venv themselves.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test test-fast test-vcan test-compiled compiled clean-compiled bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	@$(BIN)/python -m pip install --quiet --upgrade pip 2> $(VENV)/pip-install.log \
		|| { cat $(VENV)/pip-install.log; exit 1; }

# Re-install when the project's metadata changes. What pip and the build backend say goes to
# .venv/pip-install.log, shown only if the install fails: an editable install of a project whose
# packages live in folders of other names (tools/, scenarios/, config/) always gets setuptools'
# note on import precedence, which asks nothing of the user.
$(VENV)/.installed: pyproject.toml | $(BIN)/python
	@echo "installing afsmc-hil and its dependencies into $(VENV) (the first time: a minute or two)"
	@$(BIN)/python -m pip install --quiet -e '.[plots]' 2> $(VENV)/pip-install.log \
		|| { cat $(VENV)/pip-install.log; exit 1; }
	@touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	@echo "installing afsmc-hil with its test tools into $(VENV) (the first time: a minute or two)"
	@$(BIN)/python -m pip install --quiet -e '.[test]' 2> $(VENV)/pip-install.log \
		|| { cat $(VENV)/pip-install.log; exit 1; }
	@touch $(VENV)/.installed $@

$(VENV)/.installed-compiled: pyproject.toml | $(VENV)/.installed-test
	@echo "installing mypyc's build tools into $(VENV)"
	@$(BIN)/python -m pip install --quiet -e '.[test,compiled]' 2> $(VENV)/pip-install.log \
		|| { cat $(VENV)/pip-install.log; exit 1; }
	@touch $@

# The control core's hot modules (afsmc_hil/compiled.py's COMPILED_MODULES) compiled with mypyc,
# each beside its source, which Python then imports instead. Needs a C compiler and the Python
# headers; without the build the same source runs interpreted. One module at a time: each build
# then keeps its runtime inside its own package, where the editable install finds it. Each
# build starts from nothing, so that it is newer than its source (afsmc_hil refuses an older
# one), and compiles with -ffp-contract=off: no a * b + c fused into one rounding where the
# source rounds twice. A failed build leaves none behind.
COMPILED := afsmc_hil/core/fuzzy.py afsmc_hil/core/odometry.py afsmc_hil/core/controllers/terms.py
BUILT = $(foreach m,$(COMPILED:.py=),$(m).*so $(m)__mypyc.*so)
# The interpreter's own C flags (-DNDEBUG -fwrapv -O3 ...): a CFLAGS given takes their place.
PY_CFLAGS = $(shell $(BIN)/python -c "import sysconfig; print(sysconfig.get_config_var('CFLAGS') or '')")

compiled: $(VENV)/.installed-compiled
	@rm -rf build/lib.* build/temp.* $(BUILT)
	@mkdir -p build
	@for module in $(COMPILED); do \
		echo "mypyc $$module"; \
		CFLAGS="$(PY_CFLAGS) $$CFLAGS -ffp-contract=off" $(BIN)/mypyc $$module \
			> build/mypyc.log 2>&1 \
			|| { cat build/mypyc.log; rm -f $(BUILT); exit 1; }; \
	done
	@$(BIN)/python -c "from afsmc_hil.compiled import core_build; print(core_build())"

clean-compiled:
	rm -f $(BUILT)

demo: $(VENV)/.installed
	$(BIN)/afsmc-hil demo --compare

# The suite in two runs, both of which must pass: the tests on two workers, then those marked
# `wallclock` (a real-time loop, an emulator thread at real rate, a process with a deadline)
# alone, so that no other test takes the CPU they keep time on.
test: $(VENV)/.installed-test
	status=0; \
	$(BIN)/python -m pytest -n 2 -m "not wallclock" || status=$$?; \
	$(BIN)/python -m pytest -m wallclock || status=$$?; \
	exit $$status
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# The inner loop, under a minute: the control core, the protocol codec, the emulator and the
# daemon in lockstep, on two workers. Not in it: the `wallclock` tests, the bring-up tool (each of
# its tests runs the emulator at real rate), log analysis and sweeps (they draw plots and run
# many closed loops), the console scripts, ruff and mypy: `make test` runs them all.
test-fast: $(VENV)/.installed-test
	$(BIN)/python -m pytest -n 2 -m "not wallclock" tests/core tests/protocol tests/sim tests/daemon

# The tests of the control core, the lockstep runs and the daemon again on the compiled core,
# which tests/core/test_compiled_core.py checks is what they ran; then back to the source.
test-compiled: compiled
	status=0; \
	AFSMC_EXPECT_COMPILED=1 $(BIN)/python -m pytest -n 2 -m "not wallclock" \
		tests/core tests/sim tests/daemon || status=$$?; \
	$(MAKE) --no-print-directory clean-compiled; \
	exit $$status

# Real SocketCAN: boots a small Linux kernel under QEMU with a vcan0 (see vcan/README.md).
test-vcan: $(VENV)/.installed-test
	VENV=$(VENV) bash vcan/prepare.sh
	VENV=$(VENV) $(BIN)/python vcan/run_guest.py

bench: $(VENV)/.installed-test
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache $(BUILT)
