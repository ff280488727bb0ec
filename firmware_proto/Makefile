# Drive firmware: host library, C unit tests (ASan+UBSan), fuzzing, Cortex-M4 build,
# the core run on an emulated Cortex-M4 (QEMU) against the host, cppcheck.
# Everything lands in build/.

CC ?= cc
CLANG ?= clang
ARM_CC ?= arm-none-eabi-gcc
ARM_SIZE ?= arm-none-eabi-size
PYTHON ?= python3
FUZZ_SECONDS ?= 300

CORE_SRC := $(wildcard core/src/*.c)
CORE_HDR := $(wildcard core/include/*.h)
WARN := -std=c99 -Wall -Wextra -Werror -Wshadow -Wconversion
INC := -Icore/include
B := build

.PHONY: all host test fuzz fuzz-short cross target target-build stack cppcheck eds clean

all: host test

host: $(B)/libstewartdrive.so

$(B)/libstewartdrive.so: $(CORE_SRC) $(CORE_HDR) host/host_drive.c host/host_drive.h | $(B)
	$(CC) $(WARN) -O2 -fPIC -shared $(INC) -Ihost $(CORE_SRC) host/host_drive.c -o $@

TEST_SRC := $(wildcard tests/*.c)
$(B)/unit_tests: $(CORE_SRC) $(CORE_HDR) $(TEST_SRC) $(wildcard tests/*.h) | $(B)
	$(CC) $(WARN) -Wno-conversion -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all \
	    -fno-omit-frame-pointer $(INC) -Itests $(CORE_SRC) $(TEST_SRC) -o $@

test: $(B)/unit_tests
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
	    $(B)/unit_tests vectors/frames.txt

$(B)/fuzz_frame: $(CORE_SRC) $(CORE_HDR) fuzz/fuzz_frame.c | $(B)
	$(CLANG) -std=c99 -Wall -Wextra -Werror -g -O1 -fsanitize=fuzzer,address,undefined \
	    -fno-sanitize-recover=all $(INC) $(CORE_SRC) fuzz/fuzz_frame.c -o $@

# New inputs go to build/corpus; the committed seed corpus stays as it is.
fuzz-short: FUZZ_SECONDS = 20
fuzz-short fuzz: $(B)/fuzz_frame
	mkdir -p $(B)/corpus
	$(B)/fuzz_frame -max_total_time=$(FUZZ_SECONDS) -max_len=512 -print_final_stats=1 \
	    $(B)/corpus fuzz/corpus > $(B)/fuzz.log 2>&1; rc=$$?; \
	    if [ $$rc -ne 0 ]; then tail -40 $(B)/fuzz.log; exit $$rc; fi; \
	    grep -E "DONE|stat::number_of_executed_units|stat::average_exec_per_sec" $(B)/fuzz.log

# As an STM32F4 build: Thumb-2, the FPU and the hard-float ABI (the core itself has no
# floating point: tests/firmware/test_fw_target.py checks its objects hold no FPU instruction).
ARM_FLAGS := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -Os -ffunction-sections \
    -fdata-sections $(WARN) -DOD_NAMES=0
cross: $(B)/drive_m4.elf
	$(ARM_SIZE) $(B)/drive_m4.elf
	@$(ARM_SIZE) -A $(B)/drive_m4.elf | awk '/^\.(isr_vector|text|ARM\.exidx|data)/ {f+=$$2} \
	    /^\.(data|bss)/ {r+=$$2} END {printf "Cortex-M4 image: flash %d bytes, RAM %d bytes (static, no heap)\n", f, r}'

$(B)/drive_m4.elf: $(CORE_SRC) $(CORE_HDR) cross/board_m4.c cross/m4.ld | $(B)
	$(ARM_CC) $(ARM_FLAGS) $(INC) $(CORE_SRC) cross/board_m4.c -nostartfiles -specs=nano.specs \
	    -specs=nosys.specs -Wl,--gc-sections -Tcross/m4.ld -o $@

# -- the core on an emulated Cortex-M4 -----------------------------------------------------
# target/replay.c replays a vector script on the core and logs every command and HAL call;
# built for the host (ASan + UBSan) and for the Cortex-M4 (with target/board_m4.c, run on
# QEMU's netduinoplus2, an STM32F405), the two logs must be identical byte for byte.
# tests/firmware/test_fw_target.py adds the master's scripted CSP run, the cost and the
# stack figures. -icount shift=6: one instruction = 64 ns of QEMU's virtual clock, so the
# 168 MHz SysTick the board reads advances 10.752 ticks per instruction.
QEMU ?= qemu-system-arm
ICOUNT_SHIFT ?= 6
T := $(B)/target
QEMU_RUN := $(QEMU) -M netduinoplus2 -nographic -monitor none -serial none -icount shift=$(ICOUNT_SHIFT)
SU_FLAGS := -fstack-usage -fcallgraph-info=su
CORE_OBJ_M4 := $(patsubst core/src/%.c,$(T)/obj/%.o,$(CORE_SRC))
BOARD_OBJ_M4 := $(T)/obj/replay.o $(T)/obj/board_m4.o
VECTOR_SCRIPT ?= vectors/frames.txt

$(T)/obj/%.o: core/src/%.c $(CORE_HDR) | $(T)/obj
	$(ARM_CC) $(ARM_FLAGS) $(INC) $(SU_FLAGS) -c $< -o $@

$(T)/obj/%.o: target/%.c target/replay.h $(CORE_HDR) | $(T)/obj
	$(ARM_CC) $(ARM_FLAGS) $(INC) -Itarget $(SU_FLAGS) -c $< -o $@

$(T)/replay_m4.elf: $(CORE_OBJ_M4) $(BOARD_OBJ_M4) cross/m4.ld
	$(ARM_CC) $(ARM_FLAGS) $(CORE_OBJ_M4) $(BOARD_OBJ_M4) -nostartfiles -specs=nano.specs \
	    -specs=nosys.specs -Wl,--gc-sections -Wl,-Map=$(T)/replay_m4.map -Tcross/m4.ld -o $@

$(T)/replay_host: $(CORE_SRC) $(CORE_HDR) target/replay.c target/replay.h target/host_main.c | $(T)
	$(CC) $(WARN) -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer \
	    $(INC) -Itarget $(CORE_SRC) target/replay.c target/host_main.c -o $@

target-build: $(T)/replay_m4.elf $(T)/replay_host

# Replays VECTOR_SCRIPT on both and compares the logs (skips, saying so, without QEMU).
target: target-build stack
	@if ! command -v $(QEMU) >/dev/null 2>&1; then \
	  echo "target: skipped: $(QEMU) not installed (Debian: apt-get install qemu-system-arm)"; exit 0; fi; \
	name=$$(basename $(VECTOR_SCRIPT) .txt); \
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 $(T)/replay_host $(VECTOR_SCRIPT) $(T)/$$name.host.log || \
	    { echo "target: the host replay failed:"; grep -A1 FAIL $(T)/$$name.host.log | head -20; exit 1; }; \
	timeout 120 $(QEMU_RUN) -semihosting-config enable=on,target=native,arg=replay_m4,arg=$(VECTOR_SCRIPT),arg=$(T)/$$name.m4.log,arg=$(T)/$$name.m4.stat \
	    -kernel $(T)/replay_m4.elf || { echo "target: the Cortex-M4 replay failed (exit $$?)"; \
	    grep -A1 FAIL $(T)/$$name.m4.log | head -20; exit 1; }; \
	cmp $(T)/$$name.host.log $(T)/$$name.m4.log || exit 1; \
	echo "target: $(VECTOR_SCRIPT): host and Cortex-M4 logs identical, $$(wc -l < $(T)/$$name.m4.log) lines; $$(tail -1 $(T)/$$name.m4.log)"

# Worst-case stack depth of the core from the .su files and the call graph (.ci), against
# the budget tests/firmware/test_fw_target.py states too.
STACK_BUDGET ?= 512
stack: $(T)/replay_m4.elf
	$(PYTHON) target/stack.py $(T) --budget $(STACK_BUDGET)

# The core (and the host and test boards), warnings, style and portability, every
# configuration of its #ifs; a suppression would be inline, with its reason (there is none).
CPPCHECK ?= cppcheck
CPPCHECK_FLAGS := --std=c99 --enable=warning,style,portability --inline-suppr --error-exitcode=1 --quiet
cppcheck:
	@if ! command -v $(CPPCHECK) >/dev/null 2>&1; then \
	  echo "cppcheck: skipped: $(CPPCHECK) not installed (Debian: apt-get install cppcheck)"; exit 0; fi; \
	$(CPPCHECK) $(CPPCHECK_FLAGS) -Icore/include core/src && \
	$(CPPCHECK) $(CPPCHECK_FLAGS) -Icore/include -Ihost -Itarget host target && \
	echo "cppcheck: core/src, host, target clean (warning, style, portability; $$($(CPPCHECK) --version))"

# Regenerate drive.eds from the C table (needs the Python package installed).
eds: host
	$(PYTHON) -m firmware_proto.eds --lib $(B)/libstewartdrive.so > drive.eds

$(B) $(T) $(T)/obj:
	mkdir -p $@

clean:
	rm -rf $(B)
