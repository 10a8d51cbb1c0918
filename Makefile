# Quick start: `make run` (score the expert on the protocol) and `make test`. Both set up .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
POLICY ?= expert
TRIALS ?= 10
WORKERS ?= 2
OUT ?= runs/$(subst :,_,$(subst /,_,$(POLICY)))
# Everything `make run` writes is git-ignored (runs/, leaderboard/*.sqlite*), so it leaves `git status` clean.
BOARD_OUT ?= runs/leaderboard

.PHONY: setup run board verify-references test test-slow bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup_system.sh
	./scripts/setup_system.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# The pinned CPU build of torch first, so nothing resolves to a multi-GB CUDA build.
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[all,test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/slim-envs eval --policy $(POLICY) --tasks all --conditions all --trials $(TRIALS) --workers $(WORKERS) --record-actions --out $(OUT)
	$(BIN)/slim-envs leaderboard submit $(OUT)/results.json --name $(POLICY) --if-new --verify --workers $(WORKERS) --quiet $(if $(filter 10,$(TRIALS)),,--allow-partial)
	$(BIN)/slim-envs leaderboard show
	$(BIN)/slim-envs leaderboard render --out $(BOARD_OUT)

# Regenerates the committed board (leaderboard/index.html, .md, .png) on purpose, from the default database;
# commit it from a board holding the reference entries only (a fresh clone seeds them on first use, with
# the replay outcome each reference folder carries in verification.json).
board: $(STAMP)
	$(BIN)/slim-envs leaderboard render --out leaderboard

# Replays every committed reference from its action logs and rewrites its verification.json (after the
# references change, e.g. a new protocol version); then `make board`.
verify-references: $(STAMP)
	$(BIN)/slim-envs leaderboard verify --references --workers $(WORKERS)

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/slim-envs bench

clean:
	rm -rf $(VENV) runs .pytest_cache
