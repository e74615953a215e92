# The bare-metal example: the generated AIDC step (qp) at 100 Hz on a Cortex-M7 under QEMU, and on the host.
#
#   make -C codegen/example/baremetal            # generate, build both, run both, compare (= make check)
#   make -C codegen/example/baremetal qemu       # only the Cortex-M7 image under QEMU
#
# Needs Debian's gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm (`make embedded-tools`
# at the top level installs them). STEP_OPTIONS go to `python -m usm_dyn.experiments.embedded`; OPT is the
# optimisation (the test builds at -O0, in a third of the time).
PYTHON ?= python
BUILD ?= build
STEP ?= $(BUILD)/step
STEP_OPTIONS ?= --controller aidc --rate 100 --allocation qp --samples 200 --t-start 9
OPT ?= -O2
CFLAGS := -std=c99 $(OPT) -fno-math-errno -Wall -Wextra -Werror -pedantic
FLOAT := $(shell grep -qs '"precision": "float"' $(STEP)/manifest.json && echo -DDAQP_SINGLE_PRECISION)
INCLUDES = -I$(STEP) -I$(STEP)/daqp -I.
SOURCES = $(wildcard $(STEP)/*.c) $(wildcard $(STEP)/daqp/*.c)
# The step alone (a SIL folder also holds the simulated robot and its driver, which stay on the host).
PIL_SOURCES = $(filter-out %_plant.c %_sil.c %sil_main.c,$(SOURCES))
ARM_CC := arm-none-eabi-gcc
ARM_FLAGS := -mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb -ffunction-sections -fdata-sections
ARM_LINK := -nostartfiles -T mps2_an500.ld --specs=nano.specs --specs=nosys.specs -Wl,--gc-sections -lm
QEMU := qemu-system-arm -M mps2-an500 -display none -monitor none -semihosting-config enable=on,target=native

.PHONY: check data qemu host pil clean

check: $(BUILD)/qemu.bin $(BUILD)/host.bin
	$(PYTHON) -m usm_dyn.experiments.embedded_check $(STEP) $(BUILD)/qemu.bin $(BUILD)/host.bin

data: $(STEP)/example_data.h

$(STEP)/example_data.h:
	$(PYTHON) -m usm_dyn.experiments.embedded --out $(STEP) $(STEP_OPTIONS)

$(BUILD)/example.elf: $(STEP)/example_data.h main.c platform_mps2.c startup_m7.c mps2_an500.ld
	$(ARM_CC) $(ARM_FLAGS) $(CFLAGS) $(FLOAT) $(INCLUDES) main.c platform_mps2.c startup_m7.c $(SOURCES) \
	    $(ARM_LINK) -Wl,-Map=$(BUILD)/example.map -o $@
	@! arm-none-eabi-nm $@ | grep -E ' (printf|puts|fwrite|fputs|_write)$$' \
	    || { echo "error: the image links stdio" >&2; rm -f $@; exit 1; }
	arm-none-eabi-size $@

$(BUILD)/example_host: $(STEP)/example_data.h main.c platform_host.c
	$(CC) $(CFLAGS) $(FLOAT) $(INCLUDES) main.c platform_host.c $(SOURCES) -o $@ -lm

qemu: $(BUILD)/qemu.bin
$(BUILD)/qemu.bin: $(BUILD)/example.elf
	timeout 300 $(QEMU) -kernel $< -serial file:$@.part && mv $@.part $@

host: $(BUILD)/host.bin
$(BUILD)/host.bin: $(BUILD)/example_host
	$< > $@.part && mv $@.part $@

# Processor in the loop (usm_dyn.experiments.pil writes $(BUILD)/pil_step.h, builds this with STEP
# the step's folder, and drives the run):
# the image that takes its measurements over the serial port.
pil: $(BUILD)/pil.elf
$(BUILD)/pil.elf: $(BUILD)/pil_step.h pil_main.c platform_mps2.c startup_m7.c mps2_an500.ld
	$(ARM_CC) $(ARM_FLAGS) $(CFLAGS) $(FLOAT) $(INCLUDES) -I$(BUILD) pil_main.c platform_mps2.c startup_m7.c $(PIL_SOURCES) \
	    $(ARM_LINK) -o $@

clean:
	rm -rf $(BUILD)
