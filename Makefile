# Two commands on a fresh machine: `make demo` and `make test`. Both set up .venv first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= reports/demo

.PHONY: setup test demo lint bench experiments compose clean

$(STAMP): pyproject.toml constraints.txt scripts/setup-system.sh
	bash scripts/setup-system.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade "pip>=24"
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[dev,bench,ros]'
	$(BIN)/mua-nbv warmup
	touch $(STAMP)

setup: $(STAMP)

# pytest exits 5 when it collects nothing: that fails this target with a clear line (never a silent pass).
test: setup
	@$(BIN)/python -m pytest -q -p no:cacheprovider $(PYTEST_ARGS); rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests: failing"; fi; exit $$rc

# also a rerun recording (session.rrd, no window) and a ROS 2 MCAP of the session (session.mcap)
demo: setup
	$(BIN)/mua-nbv demo --out $(OUT) --viewer save $(OUT)/session.rrd --record $(OUT)/session.mcap

lint: setup
	$(BIN)/ruff check mua_config estimator mapping planner bridge sim mua_bench tests
	$(BIN)/mypy

bench: setup
	$(BIN)/mua-nbv bench all --out benchmarks/results

experiments: setup
	bash benchmarks/run_experiments.sh

# the three services in containers; the stack's exit code is the simulator's (docker/README.md)
compose:
	docker compose -f docker/compose.yaml up --build --abort-on-container-exit --exit-code-from sim

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache *.egg-info
