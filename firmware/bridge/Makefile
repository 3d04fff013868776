# Bridge board reference firmware (ATmega328P) and its host tests.
#   make            host tests, then the AVR build
#   make test       host unit tests (system gcc, ASan/UBSan when this gcc can link them)
#   make avr        build/bridge.elf, build/bridge.hex, avr-size
#   make simavr-test  the AVR build run in simavr by a libsimavr harness (test/sim_bridge.c)
#   make build/board_script  board.c/protocol.c driven by a line script on stdin
#                   (test/board_script.c), the C side of the Rust core's differential test
#   make flash      avrdude to an Uno on $(PORT)
#   make clean

BUILD := build
VECTORS := test/vectors.txt

WARN := -std=c11 -Wall -Wextra -Werror -pedantic -Wshadow -Wstrict-prototypes -Wconversion

HOST_CC := gcc
# The sanitizers are used when this gcc can link them (a probe compile), not assumed.
SAN := $(shell mkdir -p $(BUILD) && printf 'int main(void){return 0;}\n' > $(BUILD)/.probe.c && \
         $(HOST_CC) -fsanitize=address,undefined $(BUILD)/.probe.c -o $(BUILD)/.probe 2>/dev/null && \
         echo -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
HOST_CFLAGS := $(WARN) -O1 -g -Isrc $(SAN)

AVR_CC := avr-gcc
AVR_MCU := atmega328p
AVR_CFLAGS := $(WARN) -mmcu=$(AVR_MCU) -Os -DF_CPU=16000000UL -Isrc \
              -ffunction-sections -fdata-sections
AVR_LDFLAGS := -mmcu=$(AVR_MCU) -Wl,--gc-sections

PORT ?= /dev/ttyACM0

FW_SRC := src/main.c src/hal_avr.c src/board.c src/protocol.c
FW_HDR := src/board.h src/protocol.h src/hal.h
LOGIC_SRC := src/board.c src/protocol.c
TESTS := test_protocol test_board test_fuzz
TEST_BINS := $(addprefix $(BUILD)/host/,$(TESTS))

.PHONY: all test avr simavr-test flash clean

all: test avr

test: $(TEST_BINS) $(BUILD)/board_script
	@set -e; for t in $(TEST_BINS); do $$t $(VECTORS); done
	$(BUILD)/board_script < test/board_script_example.txt > $(BUILD)/board_script_example.out
	diff -u test/board_script_example.expected $(BUILD)/board_script_example.out
	@echo "host tests: all passed"

# The script driver the Rust core is compared against (shared/bridge/tests/
# firmware_differential.rs builds it with this target).
$(BUILD)/board_script: test/board_script.c $(LOGIC_SRC) src/board.h src/protocol.h
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -o $@ $< $(LOGIC_SRC)

$(BUILD)/host/%: test/%.c test/unit.h $(LOGIC_SRC) src/board.h src/protocol.h
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -o $@ $< $(LOGIC_SRC)

avr: $(BUILD)/bridge.hex
	avr-size $(BUILD)/bridge.elf
	@avr-size -C --mcu=$(AVR_MCU) $(BUILD)/bridge.elf 2>/dev/null | grep -E 'Program|Data' || true

$(BUILD)/bridge.elf: $(FW_SRC) $(FW_HDR)
	@mkdir -p $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) $(AVR_LDFLAGS) -o $@ $(FW_SRC)

$(BUILD)/bridge.hex: $(BUILD)/bridge.elf
	avr-objcopy -O ihex -R .eeprom $< $@

# The simavr harness: a host program linking libsimavr (Debian libsimavr-dev) that loads
# build/bridge.elf, talks to its UART and watches the coil pins.
SIMAVR_CFLAGS := $(shell pkg-config --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
# The shared libsimavr.so.2 (libsimavr2) brings its own libelf; the static libsimavr.a would
# need libelf-dev on top.
SIMAVR_LIBS := -l:libsimavr.so.2

$(BUILD)/sim_bridge: test/sim_bridge.c src/protocol.c src/protocol.h
	@mkdir -p $(BUILD)
	$(HOST_CC) -std=gnu11 -Wall -Wextra -Werror -O1 -g -Isrc $(SIMAVR_CFLAGS) -o $@ \
	  test/sim_bridge.c src/protocol.c $(SIMAVR_LIBS)

simavr-test: $(BUILD)/bridge.elf $(BUILD)/sim_bridge
	$(BUILD)/sim_bridge $(BUILD)/bridge.elf

flash: $(BUILD)/bridge.hex
	avrdude -p m328p -c arduino -P $(PORT) -b 115200 -U flash:w:$(BUILD)/bridge.hex

clean:
	rm -rf $(BUILD)
