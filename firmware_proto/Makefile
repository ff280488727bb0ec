# Drive firmware: host library, C unit tests (ASan+UBSan), fuzzing, Cortex-M4 build.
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

.PHONY: all host test fuzz fuzz-short cross eds clean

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

ARM_FLAGS := -mcpu=cortex-m4 -mthumb -Os -ffunction-sections -fdata-sections $(WARN) -DOD_NAMES=0
cross: $(B)/drive_m4.elf
	$(ARM_SIZE) $(B)/drive_m4.elf
	@$(ARM_SIZE) -A $(B)/drive_m4.elf | awk '/^\.(isr_vector|text|ARM\.exidx|data)/ {f+=$$2} \
	    /^\.(data|bss)/ {r+=$$2} END {printf "Cortex-M4 image: flash %d bytes, RAM %d bytes (static, no heap)\n", f, r}'

$(B)/drive_m4.elf: $(CORE_SRC) $(CORE_HDR) cross/board_m4.c cross/m4.ld | $(B)
	$(ARM_CC) $(ARM_FLAGS) $(INC) $(CORE_SRC) cross/board_m4.c -nostartfiles -specs=nano.specs \
	    -specs=nosys.specs -Wl,--gc-sections -Tcross/m4.ld -o $@

# Regenerate drive.eds from the C table (needs the Python package installed).
eds: host
	$(PYTHON) -m firmware_proto.eds --lib $(B)/libstewartdrive.so > drive.eds

$(B):
	mkdir -p $@

clean:
	rm -rf $(B)
