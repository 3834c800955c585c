# Antenna servo node firmware (ATmega328P, 16 MHz), its host test libraries and simavr harnesses.
#   make            firmware (build/servo.elf, build/servo.hex, size check), host libs, harnesses
#   make firmware   only the AVR image;  make host  only the host libraries
# PYTHON must have pymavlink (its mavgen and XML generate the MAVLink headers).
# the checkout's venv (this folder is daq/firmware; a top-level firmware/ links here)
PYTHON ?= $(shell if [ -x ../../.venv/bin/python ]; then echo ../../.venv/bin/python; else echo python3; fi)
BUILD  := build
MCU    := atmega328p
F_CPU  := 16000000UL
FLASH_BUDGET := 8192
RAM_BUDGET   := 1024

AVR_CC   := avr-gcc
AVR_COPY := avr-objcopy
AVR_SIZE := avr-size
CC       ?= gcc

MAVLINK_STAMP := $(BUILD)/mavlink/antenna/mavlink.h
WARN    := -Wall -Wextra -Werror
INCS    := -Isrc -isystem $(BUILD)/mavlink
AVR_CFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -std=gnu11 $(WARN) -ffunction-sections \
              -fdata-sections $(INCS) $(EXTRA_CFLAGS)
AVR_LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections
HOST_CFLAGS := -shared -fPIC -O2 -std=gnu11 $(WARN) $(INCS) $(EXTRA_CFLAGS)
SIMAVR_CFLAGS := -O2 -std=gnu11 -Wall -Wextra -Werror -I/usr/include/simavr -I/usr/include/simavr/parts
SIMAVR_LIBS := -lsimavr -lelf

SRC_FW := src/main.c src/node.c src/servo_logic.c
HDRS   := src/config.h src/node.h src/servo_logic.h

.PHONY: all firmware host sim size clean

all: firmware host sim

firmware: $(BUILD)/servo.hex size $(BUILD)/servo_wdt.elf
host: $(BUILD)/libservo_logic.so $(BUILD)/libservo_node.so
sim: $(BUILD)/sim_batch $(BUILD)/sim_pty

$(BUILD)/antenna.xml: dialect/make_dialect.py
	@mkdir -p $(BUILD)
	$(PYTHON) dialect/make_dialect.py $@

$(MAVLINK_STAMP): $(BUILD)/antenna.xml
	rm -rf $(BUILD)/mavlink
	$(PYTHON) -m pymavlink.tools.mavgen --lang=C --wire-protocol=2.0 --output=$(BUILD)/mavlink $< >/dev/null

$(BUILD)/servo.elf: $(SRC_FW) $(HDRS) $(MAVLINK_STAMP)
	$(AVR_CC) $(AVR_CFLAGS) -o $(BUILD)/main.o -c src/main.c
	$(AVR_CC) $(AVR_CFLAGS) -o $(BUILD)/node.o -c src/node.c
	$(AVR_CC) $(AVR_CFLAGS) -o $(BUILD)/servo_logic.o -c src/servo_logic.c
	$(AVR_CC) $(AVR_LDFLAGS) -o $@ $(BUILD)/main.o $(BUILD)/node.o $(BUILD)/servo_logic.o

# Watchdog self-test image: identical but for a hang on a 2222 µs target (tests only).
$(BUILD)/servo_wdt.elf: $(SRC_FW) $(HDRS) $(MAVLINK_STAMP)
	$(AVR_CC) $(AVR_CFLAGS) -DSERVO_WDT_SELFTEST=2222 $(AVR_LDFLAGS) -o $@ $(SRC_FW)

$(BUILD)/servo.hex: $(BUILD)/servo.elf
	$(AVR_COPY) -O ihex -R .eeprom $< $@

# Flash = .text + .data, static RAM = .data + .bss; the build fails beyond the budgets.
size: $(BUILD)/servo.elf
	@$(AVR_SIZE) -A $< | awk -v fb=$(FLASH_BUDGET) -v rb=$(RAM_BUDGET) ' \
	  $$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} $$1==".noinit"{n=$$2} \
	  END { flash=t+d; ram=d+b+n; \
	        printf "servo.elf: flash %d B of %d, static RAM %d B of %d\n", flash, fb, ram, rb; \
	        if (flash > fb) { print "error: flash budget exceeded" > "/dev/stderr"; exit 1 } \
	        if (ram > rb) { print "error: static RAM budget exceeded" > "/dev/stderr"; exit 1 } }'

$(BUILD)/libservo_logic.so: src/servo_logic.c src/servo_logic.h src/config.h
	@mkdir -p $(BUILD)
	$(CC) $(HOST_CFLAGS) -o $@ src/servo_logic.c

$(BUILD)/libservo_node.so: src/node.c src/servo_logic.c $(HDRS) $(MAVLINK_STAMP)
	$(CC) $(HOST_CFLAGS) -o $@ src/node.c src/servo_logic.c

$(BUILD)/sim_batch: sim/batch.c sim/harness.c sim/harness.h
	@mkdir -p $(BUILD)
	$(CC) $(SIMAVR_CFLAGS) -o $@ sim/batch.c sim/harness.c $(SIMAVR_LIBS)

$(BUILD)/sim_pty: sim/pty.c sim/harness.c sim/harness.h
	@mkdir -p $(BUILD)
	$(CC) $(SIMAVR_CFLAGS) -o $@ sim/pty.c sim/harness.c -lsimavrparts $(SIMAVR_LIBS) -lpthread -lutil

clean:
	rm -rf $(BUILD)
