# Build the generated USM functions and the harness with the embedded flags,
# then run it against the reference values (see harness.c).
#   make -C codegen/example                 # generates into build/gen with `usm codegen`
#   make -C codegen/example GEN=<dir>       # or uses sources generated elsewhere
#   make -C codegen/example OPT=-O1         # another optimisation level (the test suite's, to build faster)
CC     ?= cc
OPT    ?= -O2
CFLAGS := -std=c99 $(OPT) -Wall -Wextra -Werror -pedantic
USM    ?= ../../.venv/bin/usm
BUILD  ?= build
GEN    ?= $(BUILD)/gen

.PHONY: run clean

run: $(BUILD)/harness
	$(BUILD)/harness reference_thesis.txt

$(GEN)/usm_thesis_model.c:
	$(USM) codegen --variant thesis --out $(GEN)

$(BUILD)/harness: harness.c $(GEN)/usm_thesis_model.c
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -I$(GEN) harness.c $(GEN)/usm_thesis_model.c -o $@ -lm

clean:
	rm -rf build
