/* usm_qp.c: DAQP over the caller's memory (see usm_qp.h). Part of usm-dyn (not generated).
 *
 * What daqp_quadprog does for a QP with simple bounds only (DAQP 0.11, api.c): the workspace of
 * allocate_daqp_workspace and the LDP arrays of allocate_daqp_ldp, then daqp_update_ldp with the
 * masks of setup_daqp_ldp, then daqp_solve's path. The arrays point into `work` instead of the heap.
 * Without general constraints, binaries or a hierarchy DAQP takes no other memory on this path. */
#include "usm_qp.h"

#include <string.h>

#include "api.h"
#include "auxiliary.h"
#include "constants.h"
#include "daqp.h"
#include "utils.h"

/* The next `count` elements of `*cursor`, moved past. */
static c_float *take(c_float **cursor, int count)
{
    c_float *out = *cursor;
    *cursor += count;
    return out;
}

/* `count` ints in whole c_float elements: the int arrays share the buffer, aligned as c_float. */
static int *take_ints(c_float **cursor, int count)
{
    int elements = (int)((count * (int)sizeof(int) + (int)sizeof(c_float) - 1) / (int)sizeof(c_float));
    return (int *)(void *)take(cursor, elements);
}

int usm_qp_solve(int n, c_float *H, c_float *f, c_float *lb, c_float *ub, c_float *u, c_float *work)
{
    DAQPProblem qp;
    DAQPSettings settings;
    DAQPWorkspace ws;
    DAQPResult res;
    c_float *cursor = work;
    int *sense;
    int i, flag;

    memset(&ws, 0, sizeof ws);
    memset(&res, 0, sizeof res);
    daqp_default_settings(&settings);
    ws.settings = &settings;

    sense = take_ints(&cursor, n);
    for (i = 0; i < n; i++) sense[i] = 0;
    qp.n = n;
    qp.m = n;
    qp.ms = n;
    qp.H = H;
    qp.f = f;
    qp.A = NULL;
    qp.bupper = ub;
    qp.blower = lb;
    qp.sense = sense;
    qp.break_points = NULL;
    qp.nh = 0;
    qp.problem_type = 0;

    /* allocate_daqp_workspace(ws, n, 0) */
    ws.n = n;
    ws.lam = take(&cursor, n + 1);
    ws.lam_star = take(&cursor, n + 1);
    ws.WS = take_ints(&cursor, n + 1);
    ws.D = take(&cursor, n + 1);
    ws.xldl = take(&cursor, n + 1);
    ws.zldl = take(&cursor, n + 1);
    ws.L = take(&cursor, (n + 1) * (n + 2) / 2);
    ws.u = take(&cursor, n);
    for (i = 0; i < n; i++) ws.u[i] = 0;
    ws.x = ws.u;
    ws.xold = take(&cursor, n);
    ws.prox_mask = take_ints(&cursor, n);
    for (i = 0; i < n; i++) ws.prox_mask[i] = 0;
    ws.outer_iter = 1;
    reset_daqp_workspace(&ws);

    /* allocate_daqp_ldp(ws, n, m = n, ms = n, alloc_R = 1, alloc_v = 1) */
    ws.scaling = take(&cursor, n);
    for (i = 0; i < n; i++) ws.scaling[i] = 1;
    ws.M = NULL; /* n x (m - ms): no general constraints */
    ws.Mu = NULL;
    ws.dupper = take(&cursor, n);
    ws.dlower = take(&cursor, n);
    ws.sense = take_ints(&cursor, n);
    ws.Rinv = take(&cursor, (n + 1) * n / 2);
    ws.v = take(&cursor, n);

    flag = daqp_update_ldp(DAQP_UPDATE_unconstrained | DAQP_UPDATE_eliminate | DAQP_UPDATE_M | DAQP_UPDATE_d |
                               DAQP_UPDATE_sense | DAQP_UPDATE_Rinv | DAQP_UPDATE_v,
                           &ws, &qp);
    if (flag < 0) return flag;
    if (ws.n_prox > 0) return DAQP_EXIT_NONCONVEX; /* H not positive definite: a proximal solve would need more */

    /* daqp_solve's path for this problem (no equality reduction, hierarchy, binaries, AVI or
     * proximal terms), called directly so that the rest of DAQP (whose AVI and branch-and-bound
     * solvers recurse) is neither reached nor linked. */
    res.x = u;
    res.lam = take(&cursor, n);
    ws.outer_iter = 1;
    if (!(ws.state & DAQP_STATE_UNCONSTRAINED)) {
        res.exitflag = daqp_ldp(&ws);
        if (res.exitflag > 0) {
            ldp2qp_solution(&ws);
            daqp_refine_primal(&ws);
            if ((ws.state & DAQP_STATE_NOISE_FLOOR) && daqp_violates_hard(&ws)) res.exitflag = DAQP_EXIT_OPTIMAL_INEXACT;
        }
    } else {
        ws.iterations = 1;
        ws.fval = 0;
        ws.soft_slack = 0;
        res.exitflag = DAQP_EXIT_OPTIMAL;
    }
    daqp_extract_result(&res, &ws);
    return res.exitflag;
}
