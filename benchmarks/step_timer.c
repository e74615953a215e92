/* Times a generated controller step in a plain C loop on the host (benchmarks/embedded.py).
 *
 * Compiled with the step's folder and its example_data.h (the recorded samples): runs every sample
 * in order, feeding the states back, `rounds` times, and prints the median time per step [ns] over
 * the rounds and the number of steps whose status was not 0. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "example_data.h"

static STEP_REAL state[STEP_N_STATE], state_next[STEP_N_STATE], u_T[STEP_N_U_T], u_J[STEP_N_U_J];
static STEP_REAL work[STEP_WORK];

static int compare(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    int rounds = argc > 1 ? atoi(argv[1]) : 20, r, k, failed = 0;
    double *per_step = malloc(sizeof(double) * (size_t)rounds);
    for (r = 0; r < rounds; r++) {
        struct timespec t0, t1;
        if (STEP_INITIAL_STATE(example_measurements, state, work) != USM_STEP_OK) return 2;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (k = 0; k < EXAMPLE_SAMPLES; k++) {
            if (STEP(example_measurements + (long)k * STEP_N_MEASUREMENT,
                     example_references + (long)k * STEP_N_REFERENCE, state, example_params, u_T, u_J, state_next,
                     work) != USM_STEP_OK)
                failed++;
            else
                memcpy(state, state_next, sizeof state);
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        per_step[r] = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / EXAMPLE_SAMPLES;
    }
    qsort(per_step, (size_t)rounds, sizeof(double), compare);
    printf("%.1f %d\n", per_step[rounds / 2], failed);
    free(per_step);
    return 0;
}
