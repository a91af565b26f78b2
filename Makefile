# safe-skills: two commands on a fresh machine with Python >= 3.10.
#
#   make train   set up .venv on first use, then train SASD (epsilon 0.05): on the GPU when one is visible,
#                else a short CPU run (16 worlds, 20 iterations). Extra overrides: make train ARGS="seed=1"
#   make test    set up .venv on first use, then run the tests (CPU, real physics)
#
# Without an NVIDIA driver, torch comes from PyTorch's CPU wheel index, as PyTorch's install instructions
# say, so that no multi-GB CUDA build is downloaded (only torch itself: its dependencies come with the
# project's, from the usual index). TORCH_VERSION= (empty) takes the newest one.

PYTHON ?= python3
VENV ?= .venv
TORCH_VERSION ?= 2.13.0
TORCH_CPU_INDEX ?= https://download.pytorch.org/whl/cpu
ARGS ?=
PYTEST_ARGS ?=

BIN := $(VENV)/bin
TORCH_SPEC := torch$(if $(TORCH_VERSION),==$(TORCH_VERSION))
HAVE_NVIDIA := $(shell { nvidia-smi -L >/dev/null 2>&1 || test -r /proc/driver/nvidia/version; } && echo yes)

.PHONY: help setup train test

help:
	@echo "make train   set up $(VENV) (first time only) and train SASD: make train ARGS='key=value ...'"
	@echo "make test    set up $(VENV) (first time only) and run the tests"
	@echo "make setup   only set up $(VENV)"

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else "safe-skills needs Python >= 3.10, this is " + sys.version.split()[0] + ": run make PYTHON=python3.11 ...")'
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || { echo "could not create $(VENV): install Python's venv module (Debian/Ubuntu: apt-get install python3-venv)"; exit 1; }
	$(BIN)/python -m pip install --quiet --upgrade pip
ifeq ($(HAVE_NVIDIA),yes)
	@echo "NVIDIA driver found: installing torch with CUDA"
	$(BIN)/python -m pip install --quiet "$(TORCH_SPEC)"
else
	@echo "no NVIDIA driver found: installing the CPU build of torch from $(TORCH_CPU_INDEX)"
	$(BIN)/python -m pip install --quiet --no-deps --retries 1 "$(TORCH_SPEC)" --index-url $(TORCH_CPU_INDEX) \
		|| $(BIN)/python -m pip install --quiet --no-deps --retries 1 torch --index-url $(TORCH_CPU_INDEX)
endif
	$(BIN)/python -m pip install --quiet -e ".[test]"
	@touch $@
	@echo "set up $(VENV); activate it with: . $(BIN)/activate"

train: $(VENV)/.installed
	$(BIN)/safe-skills train +experiment=sasd_eps005 $(ARGS)

test: $(VENV)/.installed
	$(BIN)/python -m pytest $(PYTEST_ARGS)
