# firmware/ports/cortex-m4 — the flight software cross-built for a Cortex-M4F (QEMU mps2-an386).
#
#   make -C firmware/ports/cortex-m4            all images and the host stream tool (BUILD=build/m4)
#   make -C firmware/ports/cortex-m4 check-libm no libm symbol in the flight software's image
#
# Images (in $(BUILD)):
#   hf_m4.elf       the harness: stream in / outputs + instruction stamps (+ state) out, semihosting
#   hf_m4_prof.elf  the same with the stage marks of flight.c compiled in (HF_PORT_PROFILE)
#   hf_m4_min.elf   the footprint image: startup + flight software + recorder + a minimal port,
#                   no stdio, no heap (stream preloaded in PSRAM)
#   hf_m4_layout.elf / hf_layout_host  print every state/params field offset (ARM vs host layout)
#   plant_stream    host tool: a closed-loop flight on firmware/tests/plant.h, written as a stream
#
# The flags are the host build's (firmware/CMakeLists.txt: -O3 -funroll-loops -Wall -Wextra -Werror
# -Wshadow -ffp-contract=off -fno-math-errno -flto=auto -ffat-lto-objects -fno-ipa-cp, -Wdouble-promotion
# -Wconversion for the flight software, -std=c11, NDEBUG). Added for the target only: the
# CPU/FPU/ABI, and -ffunction-sections -fdata-sections with --gc-sections (placement only), and -g
# (debug sections only; no effect on the code, and not part of the image).
# Link-time optimisation: the images are linked with -flto, so the flight software's units
# inline into each other (measured: worst tick -121 instructions, mean -106, flash -4.5 KB; it
# moves code, not arithmetic: no contraction, no fast-math, and the bit-exact test compares with
# the host). -O3 -funroll-loops rather than -O2: worst tick 3,411 -> 3,361, mean 2,780.9 ->
# 2,770.2, flash +840 B (docs/firmware-port.md, the eighth round). -fno-ipa-cp: constant propagation across the program would clone every function for
# the one global instance the port passes (g_flight, g_rec) and replace base + offset loads by
# literal-pool addresses, which measured worse (worst 3,498 against 3,409). Fat LTO objects keep
# ordinary code beside the LTO form, for nm and for links without -flto (the host's static
# libraries).

ROOT := $(abspath ../../..)
FW := $(ROOT)/firmware
BUILD ?= $(ROOT)/build/m4
B := $(abspath $(BUILD))

CROSS ?= arm-none-eabi-
CC_ARM := $(CROSS)gcc
HOSTCC ?= cc

HF_CFLAGS := -std=c11 -O3 -funroll-loops -DNDEBUG -Wall -Wextra -Werror -Wshadow -ffp-contract=off \
             -fno-math-errno -flto=auto -ffat-lto-objects -fno-ipa-cp
HF_STRICT := -Wdouble-promotion -Wconversion
ARCH := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
ARM_CFLAGS := $(ARCH) $(HF_CFLAGS) -g -ffunction-sections -fdata-sections -I$(FW)/include -I$(FW)/src -I.
LDSCRIPT := mps2_an386.ld
ARM_LDFLAGS := $(ARCH) -O3 -funroll-loops -flto=auto -fno-ipa-cp -nostartfiles -T $(LDSCRIPT) -Wl,--gc-sections

FW_SRC := $(sort $(wildcard $(FW)/src/*.c $(FW)/src/*/*.c))
FW_NAMES := $(patsubst $(FW)/src/%.c,%,$(FW_SRC))
FW_OBJ_PROD := $(addprefix $(B)/prod/,$(addsuffix .o,$(FW_NAMES)))
FW_OBJ_PROF := $(addprefix $(B)/prof/,$(addsuffix .o,$(FW_NAMES)))
FW_OBJ_HOST := $(addprefix $(B)/host/,$(addsuffix .o,$(FW_NAMES)))
PORT_DEPS := cm4.h stream_format.h hf_port_profile.h $(wildcard $(FW)/include/hoverfly/*.h) Makefile

.PHONY: all clean check-libm
all: $(B)/hf_m4.elf $(B)/hf_m4_prof.elf $(B)/hf_m4_min.elf $(B)/hf_m4_layout.elf $(B)/hf_layout_host \
     $(B)/plant_stream

$(B)/prod/%.o: $(FW)/src/%.c $(PORT_DEPS)
	@mkdir -p $(dir $@)
	$(CC_ARM) $(ARM_CFLAGS) $(HF_STRICT) -c $< -o $@

$(B)/prof/%.o: $(FW)/src/%.c $(PORT_DEPS)
	@mkdir -p $(dir $@)
	$(CC_ARM) $(ARM_CFLAGS) $(HF_STRICT) -DHF_PORT_PROFILE -c $< -o $@

$(B)/startup.o: startup.S
	@mkdir -p $(B)
	$(CC_ARM) $(ARCH) -c $< -o $@

$(B)/port_qemu.o: port_qemu.c $(PORT_DEPS)
	@mkdir -p $(B)
	$(CC_ARM) $(ARM_CFLAGS) $(HF_STRICT) -c $< -o $@

$(B)/port_qemu_prof.o: port_qemu.c $(PORT_DEPS)
	@mkdir -p $(B)
	$(CC_ARM) $(ARM_CFLAGS) $(HF_STRICT) -DHF_PORT_PROFILE -DHF_M4_PROFILED=1 -c $< -o $@

$(B)/port_min.o: port_min.c $(PORT_DEPS)
	@mkdir -p $(B)
	$(CC_ARM) $(ARM_CFLAGS) $(HF_STRICT) -c $< -o $@

$(B)/hf_m4.elf: $(B)/startup.o $(B)/port_qemu.o $(FW_OBJ_PROD) $(LDSCRIPT)
	$(CC_ARM) $(ARM_LDFLAGS) --specs=rdimon.specs -Wl,-Map=$(@:.elf=.map) $(filter %.o,$^) -o $@

$(B)/hf_m4_prof.elf: $(B)/startup.o $(B)/port_qemu_prof.o $(FW_OBJ_PROF) $(LDSCRIPT)
	$(CC_ARM) $(ARM_LDFLAGS) --specs=rdimon.specs -Wl,-Map=$(@:.elf=.map) $(filter %.o,$^) -o $@

# The footprint image: newlib-nano only for memset/memcpy; nothing else of the C library links.
$(B)/hf_m4_min.elf: $(B)/startup.o $(B)/port_min.o $(FW_OBJ_PROD) $(LDSCRIPT)
	$(CC_ARM) $(ARM_LDFLAGS) --specs=nano.specs -nostdlib -Wl,-Map=$(@:.elf=.map) $(filter %.o,$^) -lc_nano -lgcc -o $@

# Struct layout, ARM and host: the same program prints every field's offset on both.
# arm-none-eabi defaults to -fshort-enums (the bare-metal AAPCS); introspect.c asserts 4-byte enums,
# which only matters for enum-typed struct members, and there are none (the tables have no E
# entry: modes and statuses are stored as uint8_t). So this tool alone uses -fno-short-enums.
$(B)/hf_m4_layout.elf: $(B)/startup.o layout.c $(FW)/ports/host/introspect.c $(PORT_DEPS) $(LDSCRIPT)
	$(CC_ARM) $(ARM_CFLAGS) -fno-short-enums $(ARM_LDFLAGS) -Wl,--no-enum-size-warning --specs=rdimon.specs \
	  -DHF_LAYOUT_ARM $(B)/startup.o layout.c \
	  $(FW)/ports/host/introspect.c -lm -o $@

$(B)/hf_layout_host: layout.c $(FW)/ports/host/introspect.c $(PORT_DEPS)
	@mkdir -p $(B)
	$(HOSTCC) $(HF_CFLAGS) -I$(FW)/include layout.c $(FW)/ports/host/introspect.c -lm -o $@

# Host build of the flight software for the stream tool (the host's own flags, as CMake builds it).
$(B)/host/%.o: $(FW)/src/%.c $(PORT_DEPS)
	@mkdir -p $(dir $@)
	$(HOSTCC) $(HF_CFLAGS) $(HF_STRICT) -I$(FW)/include -I$(FW)/src -c $< -o $@

$(B)/plant_stream: host/plant_stream.c $(FW_OBJ_HOST) $(FW)/tests/plant.h $(PORT_DEPS)
	$(HOSTCC) $(HF_CFLAGS) -I$(FW)/include -I$(FW)/tests -I. host/plant_stream.c $(FW_OBJ_HOST) -lm -o $@

# The flight software and recorder must not call libm (sqrtf is the VSQRT instruction), nor any
# other library function but memset/memcpy/memmove.
check-libm: $(B)/hf_m4_min.elf
	@bad=$$($(CROSS)nm $(B)/hf_m4_min.elf | grep -E ' [TtWw] ' | awk '{print $$3}' | \
	  grep -E '^(__ieee754_.*|__kernel_.*|__math_.*|(sqrt|sin|cos|tan|asin|acos|atan|atan2|exp|log|log10|pow|floor|ceil|round|lround|lrint|rint|fmod|trunc|hypot|sincos)f?)$$' || true); \
	if [ -n "$$bad" ]; then echo "libm symbols in hf_m4_min.elf: $$bad"; exit 1; fi; \
	echo "check-libm: no libm symbol in hf_m4_min.elf"; \
	und=$$($(CROSS)nm -u $(FW_OBJ_PROD) | awk 'NF==2{print $$2}' | sort -u | tr '\n' ' '); \
	echo "undefined in the flight software objects: $$und"

clean:
	rm -rf $(B)
