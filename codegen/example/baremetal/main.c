/* A fixed-rate controller on a microcontroller: the generated step at its rate, static buffers only.
 *
 * At every tick of the platform's timer (SysTick on the Cortex-M7, at the step's rate) the loop reads
 * the sensors (here: the recorded samples of example_data.h), runs one controller step, sends the
 * commands to the actuators (here: the serial port: per sample the status, the timer counts the step
 * took, u_T, u_J and the states, raw little-endian) and keeps the
 * controller's states for the next sample. No heap, no stdio and no Python at run time; the step
 * itself keeps no state of its own (everything is in the buffers below).
 *
 * Built by this folder's Makefile for QEMU's Cortex-M7 board (mps2-an500) and for the host; the test
 * tests/codegen/test_baremetal.py checks that both send the same bytes' values to 1e-9. */
#include <string.h>

#include "example_data.h" /* the step's header, its generic names (STEP, STEP_N_STATE, ...) and the data */
#include "platform.h"

static STEP_REAL state[STEP_N_STATE], state_next[STEP_N_STATE];
static STEP_REAL u_T[STEP_N_U_T], u_J[STEP_N_U_J];
static STEP_REAL work[STEP_WORK];

int main(void)
{
    int k, failures = 0;
    /* The controller's states from the first measurement (the filter at the end-effector's pose). */
    if (STEP_INITIAL_STATE(example_measurements, state, work) != USM_STEP_OK) platform_stop(2);
    platform_start(STEP_RATE_HZ);
    for (k = 0; k < EXAMPLE_SAMPLES; k++) {
        int status;
        unsigned int elapsed;
        platform_wait_for_tick();
        status = STEP(example_measurements + (long)k * STEP_N_MEASUREMENT,
                      example_references + (long)k * STEP_N_REFERENCE, state, example_params, u_T, u_J, state_next,
                      work);
        elapsed = platform_elapsed();
        if (status != USM_STEP_OK) { /* keep the last command, as the header says a caller should */
            failures++;
        } else {
            memcpy(state, state_next, sizeof state);
        }
        platform_send(&status, sizeof status);
        platform_send(&elapsed, sizeof elapsed);
        platform_send(u_T, sizeof u_T);
        platform_send(u_J, sizeof u_J);
        platform_send(state, sizeof state);
    }
    platform_stop(failures == 0 ? 0 : 1);
    return 0;
}
