# Two commands do all the set-up on a fresh machine:
#   make demo   - run the default scenario end to end (every process over Zenoh, Rerun recording)
#   make test   - run the whole test suite (lint, import contracts, unit, loopback and multi-process)
# and one shows the job: make demo-fault - a fault under lossy comms, found by the ground
# (make demo-recovery: a liar found and quarantined)
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo demo-fault demo-recovery test lint bench bench-peer fdir-gate clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/fdir run scenarios/default.toml --out runs/default

# agent 3's pointing actuator attacked under lossy comms (scenarios/demo_fault.toml): the headline
# says what was injected, what the ground found and when, and how many messages were lost
demo-fault: $(STAMP)
	$(VENV)/bin/fdir run scenarios/demo_fault.toml --out runs/demo-fault --force

# the R of FDIR (scenarios/demo_recovery.toml): a consistent liar under lossy comms, quarantined
# by the ground once identified; the headline adds the recovery actions and the ground's belief
demo-recovery: $(STAMP)
	$(VENV)/bin/fdir run scenarios/demo_recovery.toml --out runs/demo-recovery --force

# everything but the default-scenario FDIR acceptance tests (tests/scenarios), which run in the
# slower quality gate below (.ci/run runs both), and the tests marked `gate` (the slowest real-process
# equivalence and router-outage runs, and the paper scenarios' digests), which run in the gate too
test: $(STAMP)
	$(PY) -m pytest -q -n 2 --ignore=tests/scenarios -m "not gate"

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports

# FDIR quality gate: the default-scenario acceptance tests (tests/scenarios: every fault type,
# loss, bursts, the paper's attacks), the suite's tests marked `gate` (slow real-process runs,
# with every router outage of the test table: 5, 15, 29 and 31 s)
# and a fixed seeded slice of the generalization suite
# (bench/fdir_gate.py, reported-on seeds from 1000), in-process on 2 workers; then issue 36's
# fault classes with the geometry proofs, and fault-free runs with the paper's evidence only
# (fdir.evidence = "task": false alarms only); then both again with issue 36's healthy
# Gauss-Markov navigation error (0.5 m, 600 s): every type in full evidence, fault-free runs in
# task evidence; fails on quality targets, never on time
fdir-gate: $(STAMP)
	$(PY) -m pytest -q -n 2 tests/scenarios
	FDIR_OUTAGE_FULL=1 $(PY) -m pytest -q -n 2 --ignore=tests/scenarios -m gate
	$(PY) bench/fdir_gate.py --first-seed 1000 --count 4 --max-cost 1.5e4 --orbits 1 --workers 2 --check
	$(PY) bench/fdir_gate.py --first-seed 1000 --count 2 --max-cost 1.5e4 --orbits 1 --workers 2 --faults new --check --min-detect 0.7
	$(PY) bench/fdir_gate.py --first-seed 1000 --count 2 --max-cost 1.5e4 --orbits 1 --workers 2 --faults none --evidence task --check --min-detect 0 --min-ident 0
	$(PY) bench/fdir_gate.py --first-seed 1000 --count 2 --max-cost 1.5e4 --orbits 1 --workers 2 --nav-gm-sigma-m 0.5 --check
	$(PY) bench/fdir_gate.py --first-seed 1000 --count 2 --max-cost 1.5e4 --orbits 1 --workers 2 --faults none --evidence task --nav-gm-sigma-m 0.5 --check --min-detect 0 --min-ident 0

bench: $(STAMP)
	$(PY) bench/bench_model.py

# BSK-RL side by side: builds the peer's own pinned venv and offline support data in .peer/bskrl
# (once), then runs both sides and prints their real-time factors and ratios
bench-peer: $(STAMP)
	$(PY) bench/bench_peer_bskrl.py --peer-env .peer/bskrl

clean:
	rm -rf $(VENV) runs
