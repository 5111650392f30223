# firmware/ports/cortex-m0 — the onboard planner (firmware/src/plan) on a Cortex-M0 (ARMv6-M, no
# FPU, no hardware divide): soft float, newlib, QEMU's microbit machine (nRF51822).
#
#   make -C firmware/ports/cortex-m0          BUILD=build/m0
#
# Images (in $(BUILD)):
#   planner_m0.elf      the harness (harness.c): a recorded observation stream in, every update's
#                       outputs and SysTick instruction stamp out, over semihosting (rdimon)
#   planner_m0_min.elf  the footprint image: startup + planner + what it links, no stdio, no heap
#   planner_host        the same harness built for the host (the reference outputs)
#
# Flags: the flight software's (-std=c11 -O2 -Wall -Wextra -Werror -Wshadow -ffp-contract=off
# -fno-math-errno -Wdouble-promotion -Wconversion), plus the CPU/ABI and section GC for the target.

ROOT := $(abspath ../../..)
FW := $(ROOT)/firmware
BUILD ?= $(ROOT)/build/m0
B := $(abspath $(BUILD))

CROSS ?= arm-none-eabi-
CC_ARM := $(CROSS)gcc
HOSTCC ?= cc

HF_CFLAGS := -std=c11 -O2 -DNDEBUG -Wall -Wextra -Werror -Wshadow -ffp-contract=off -fno-math-errno
HF_STRICT := -Wdouble-promotion -Wconversion
ARCH := -mcpu=cortex-m0 -mthumb -mfloat-abi=soft
ARM_CFLAGS := $(ARCH) $(HF_CFLAGS) $(HF_STRICT) -g -ffunction-sections -fdata-sections -I$(FW)/include -I$(FW)/src
ARM_LDFLAGS := $(ARCH) -nostartfiles -T microbit.ld -Wl,--gc-sections

PLAN_SRC := $(FW)/src/plan/planner.c
DEPS := $(wildcard $(FW)/include/hoverfly/*.h) $(PLAN_SRC) Makefile microbit.ld startup.S

.PHONY: all clean
all: $(B)/planner_m0.elf $(B)/planner_m0_min.elf $(B)/planner_host

$(B)/planner.o: $(PLAN_SRC) $(DEPS)
	@mkdir -p $(B)
	$(CC_ARM) $(ARM_CFLAGS) -c $< -o $@

$(B)/startup.o: startup.S
	@mkdir -p $(B)
	$(CC_ARM) $(ARCH) -c $< -o $@

$(B)/harness.o: harness.c $(DEPS)
	@mkdir -p $(B)
	$(CC_ARM) $(ARM_CFLAGS) -c $< -o $@

$(B)/min.o: min.c $(DEPS)
	@mkdir -p $(B)
	$(CC_ARM) $(ARM_CFLAGS) -c $< -o $@

$(B)/planner_m0.elf: $(B)/startup.o $(B)/harness.o $(B)/planner.o
	$(CC_ARM) $(ARM_LDFLAGS) --specs=rdimon.specs -Wl,-Map=$(@:.elf=.map) $^ -lm -o $@

$(B)/planner_m0_min.elf: $(B)/startup.o $(B)/min.o $(B)/planner.o
	$(CC_ARM) $(ARM_LDFLAGS) --specs=nano.specs -nostdlib -Wl,-Map=$(@:.elf=.map) $^ -lm -lc_nano -lgcc -o $@

$(B)/planner_host: harness.c $(DEPS)
	@mkdir -p $(B)
	$(HOSTCC) $(HF_CFLAGS) $(HF_STRICT) -I$(FW)/include -I$(FW)/src harness.c $(PLAN_SRC) -lm -o $@

clean:
	rm -rf $(B)
