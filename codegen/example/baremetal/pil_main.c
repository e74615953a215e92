/* Processor in the loop: the generated step on the Cortex-M7, against the robot simulated on the host.
 *
 * The host (usm_dyn.experiments.pil) drives the loop over the serial port, one message per sample:
 *   'P' params (N_PARAMS reals), state (N_STATE)   -> 'p'                 once, at the start
 *   'S' measurement (N_MEASUREMENT), reference (N_REFERENCE)
 *                                                  -> status (int), elapsed timer counts (unsigned),
 *                                                     u_T (N_U_T), u_J (N_U_J), the states the step read
 *   'Q'                                            -> the program stops (semihosting exit 0)
 * every real raw little-endian, as the step's type. The controller's states live here, as on the
 * robot's computer; the host integrates the plant over each period under the command it receives.
 * Static buffers only: no heap, no stdio. */
#include <string.h>

#include "pil_step.h" /* the step's header and its generic names (STEP, STEP_N_STATE, ...), written by the host */
#include "platform.h"

static STEP_REAL params[STEP_N_PARAMS], state[STEP_N_STATE], state_next[STEP_N_STATE];
static STEP_REAL measurement[STEP_N_MEASUREMENT], reference[STEP_N_REFERENCE];
static STEP_REAL u_T[STEP_N_U_T], u_J[STEP_N_U_J];
static STEP_REAL work[STEP_WORK];

int main(void)
{
    platform_start(STEP_RATE_HZ);
    for (;;) {
        unsigned char op;
        platform_receive(&op, 1);
        if (op == 'P') {
            platform_receive(params, sizeof params);
            platform_receive(state, sizeof state);
            op = 'p';
            platform_send(&op, 1);
        } else if (op == 'S') {
            int status;
            unsigned int elapsed, start;
            platform_receive(measurement, sizeof measurement);
            platform_receive(reference, sizeof reference);
            start = platform_elapsed();
            status = STEP(measurement, reference, state, params, u_T, u_J, state_next, work);
            elapsed = platform_elapsed() - start;
            platform_send(&status, sizeof status);
            platform_send(&elapsed, sizeof elapsed);
            platform_send(u_T, sizeof u_T);
            platform_send(u_J, sizeof u_J);
            platform_send(state, sizeof state);
            if (status == USM_STEP_OK) memcpy(state, state_next, sizeof state);
        } else if (op == 'Q') {
            platform_stop(0);
        } else {
            platform_stop(4); /* not a message of this protocol */
        }
    }
}
