/* usm_qp.h: spec section 9's bounded least-squares QP, solved by DAQP in the caller's memory.
 *
 * Part of usm-dyn (not generated). `usm codegen --controller ... --allocation qp` copies it, with
 * DAQP's C sources, into the folder it writes.
 *
 *     min 1/2 u' H u + f' u   subject to   lb <= u <= ub,   H (n x n) symmetric positive definite
 *
 * DAQP (https://github.com/darnstrom/daqp, MIT licence) is set up exactly as its one-shot
 * interface daqp_quadprog sets it up (the interface the Python allocation calls, so that both
 * give the same iterates), but every array of its workspace is carved from `work`: no
 * allocation, no global state. Define DAQP_SINGLE_PRECISION for a float build. */
#ifndef USM_QP_H
#define USM_QP_H

#include "types.h" /* DAQP's c_float */

#ifdef __cplusplus
extern "C" {
#endif

/* The work `usm_qp_solve` needs for n variables, in c_float elements (its int arrays included). */
#define USM_QP_WORK(n) (16 * ((n) + 1) + ((n) + 1) * ((n) + 2))

/* Solve the QP above; the solution in u (n). H, f, lb and ub are read only.
 * Returns DAQP's exit flag: 1 (optimal) or above on success, below 1 on failure. */
int usm_qp_solve(int n, c_float *H, c_float *f, c_float *lb, c_float *ub, c_float *u, c_float *work);

#ifdef __cplusplus
}
#endif

#endif /* USM_QP_H */
