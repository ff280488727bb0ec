# stewart-hil: `make demo` runs the main job, `make test` runs every test.
# Both create .venv and install everything on a fresh machine.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.stamp-install
OUT ?= out
# The VM script that gives the socketcan tests a real vcan0: beside the checkout, or where
# this workplace keeps it.
VCAN_VM ?= $(firstword $(wildcard ../shared/ci/vcan-vm.sh ../../shared/ci/vcan-vm.sh /work/shared/ci/vcan-vm.sh) ../shared/ci/vcan-vm.sh)
FIRMWARE := $(wildcard firmware_proto/Makefile)

.PHONY: install demo test sysdeps firmware firmware-test lint pytest test-vcan bench soak faults fuzz clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml $(wildcard setup.py)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $@

# The drives' C core is built into the package at install; an edit to it rebuilds the
# library in place, so a checkout's tests never run yesterday's firmware.
DRIVE_SRC := $(wildcard firmware_proto/core/src/*.c firmware_proto/core/include/*.h firmware_proto/host/*.c firmware_proto/host/*.h)
DRIVE_STAMP := $(VENV)/.stamp-drive

$(DRIVE_STAMP): $(STAMP) $(DRIVE_SRC) setup.py
	$(BIN)/python setup.py -q build_ext --inplace
	touch $@

install: $(STAMP) $(DRIVE_STAMP)

sysdeps:
	@./scripts/sysdeps.sh

# The host library needs only the C compiler; the fuzzer's clang, the Cortex-M cross
# compiler, QEMU (the core run on an emulated Cortex-M4) and cppcheck are for the
# firmware's tests (firmware-test), so the demo never waits on them.
firmware:
ifneq ($(FIRMWARE),)
	$(MAKE) -C firmware_proto host
endif

demo: install firmware
	$(BIN)/stewart-hil demo --out $(OUT)/demo

firmware-test: sysdeps
ifneq ($(FIRMWARE),)
	$(MAKE) -C firmware_proto host test cross fuzz-short target cppcheck
endif

lint: install
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python scripts/check_layers.py

# Two workers, a test file each (its module fixtures stay in one process): the suite
# waits on wall-clock runs and subprocesses more than it computes. PYTEST_WORKERS=0 runs
# it in one process.
PYTEST_WORKERS ?= 2
pytest: install firmware
	$(BIN)/pytest -q -m "not vcan" -n $(PYTEST_WORKERS) --dist loadfile --durations=15

# The socketcan tests need a kernel with CAN; this one has none, so they run in a
# small VM with a real vcan0 when its script is there (CI), and skip otherwise.
test-vcan: install firmware
	@if [ -x "$(VCAN_VM)" ]; then \
	  VM_RW="$(CURDIR)" $(VCAN_VM) $(CURDIR)/$(BIN)/python -m pytest -q -p no:cacheprovider -m vcan tests/can; \
	  rc=$$?; [ $$rc -eq 5 ] && { echo "test-vcan: no vcan tests collected"; rc=0; }; exit $$rc; \
	else echo "test-vcan: skipped: $(VCAN_VM) not found (needs a kernel with vcan)"; fi

test: firmware-test lint pytest test-vcan

bench: install firmware
	$(BIN)/stewart-hil bench --json $(OUT)/bench.json --results docs/results.md

# One hour simulated (at the bus budget's highest rate on the drives, 1 kHz on the twin)
# and ten minutes of wall-clock time at 50 Hz: see docs/reliability.md.
soak: install firmware
	$(BIN)/stewart-hil soak --out $(OUT)/soak --results docs/results.md

# Every fault of issue 9 injected into a running trajectory: see docs/reliability.md.
faults: install firmware
	$(BIN)/stewart-hil faults --out $(OUT)/faults --results docs/results.md

# A longer libFuzzer run on the firmware's frame handler (the short one is in `make test`).
fuzz: sysdeps
	$(MAKE) -C firmware_proto fuzz

clean:
	rm -rf $(OUT) build *.egg-info .mypy_cache .ruff_cache .pytest_cache
ifneq ($(FIRMWARE),)
	$(MAKE) -C firmware_proto clean
endif
