/* Checks the generated USM functions against reference values computed by
 * the numpy backend (reference_thesis.txt, written by `python -m usm_dyn.experiments.c_example`).
 *
 * It is also the smallest example of calling a generated function:
 *   1. ask the function for its work sizes (<f>_work),
 *   2. allocate arg/res pointer arrays and the iw/w work arrays once,
 *   3. point arg[i] at dense, column-major inputs and res[i] at outputs,
 *   4. call <f>(arg, res, iw, w, 0); it returns 0 on success.
 * Nothing is allocated inside the generated code and it keeps no state, so
 * concurrent calls are safe when each thread owns its work arrays.
 *
 * Build and run: make -C codegen/example   (exit status 0 when all cases pass)
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "usm_thesis_model.h"

#define MAX_IO 16
#define REL_TOL 1e-9

typedef int (*eval_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
typedef int (*work_fn)(casadi_int *, casadi_int *, casadi_int *, casadi_int *);
typedef const casadi_int *(*sparsity_fn)(casadi_int);

struct function {
  const char *name;
  eval_fn eval;
  work_fn work;
  sparsity_fn sparsity_in;
  sparsity_fn sparsity_out;
};

static const struct function FUNCTIONS[] = {
    {"phi", usm_thesis_phi, usm_thesis_phi_work, usm_thesis_phi_sparsity_in, usm_thesis_phi_sparsity_out},
    {"aidc_step", usm_thesis_aidc_step, usm_thesis_aidc_step_work, usm_thesis_aidc_step_sparsity_in,
     usm_thesis_aidc_step_sparsity_out},
};

/* Number of entries of a dense input or output (sparsity: nrow, ncol, ...). */
static long dense_size(const casadi_int *sp) { return (long)(sp[0] * sp[1]); }

static double *read_values(FILE *fp, long *count) {
  double *v;
  long i;
  if (fscanf(fp, "%ld", count) != 1 || *count < 0) return NULL;
  v = malloc((size_t)(*count > 0 ? *count : 1) * sizeof(double));
  if (v == NULL) return NULL;
  for (i = 0; i < *count; ++i) {
    if (fscanf(fp, "%lf", &v[i]) != 1) {
      free(v);
      return NULL;
    }
  }
  return v;
}

static int run_case(FILE *fp, const struct function *f, int index) {
  double *in[MAX_IO] = {0}, *ref[MAX_IO] = {0}, *out[MAX_IO] = {0};
  int n_in = 0, n_out = 0, i, status = 0;
  char tag[16], name[64];
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  const casadi_real **arg;
  casadi_real **res, *w;
  casadi_int *iw;
  double worst = 0.0;

  while (fscanf(fp, "%15s", tag) == 1 && strcmp(tag, "end") != 0) {
    long count;
    int is_in = strcmp(tag, "in") == 0;
    double *v;
    if (fscanf(fp, "%63s", name) != 1 || (v = read_values(fp, &count)) == NULL) return 1;
    if ((is_in ? n_in : n_out) >= MAX_IO) return 1;
    if (count != dense_size(is_in ? f->sparsity_in(n_in) : f->sparsity_out(n_out))) {
      fprintf(stderr, "%s: %s %s has %ld values, the function expects %ld\n", f->name, tag, name, count,
              dense_size(is_in ? f->sparsity_in(n_in) : f->sparsity_out(n_out)));
      return 1;
    }
    if (is_in) in[n_in++] = v;
    else {
      ref[n_out] = v;
      out[n_out] = calloc((size_t)(count > 0 ? count : 1), sizeof(double));
      ++n_out;
    }
  }

  f->work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  arg = calloc((size_t)sz_arg + 1, sizeof(*arg));
  res = calloc((size_t)sz_res + 1, sizeof(*res));
  iw = calloc((size_t)sz_iw + 1, sizeof(*iw));
  w = calloc((size_t)sz_w + 1, sizeof(*w));
  for (i = 0; i < n_in; ++i) arg[i] = in[i];
  for (i = 0; i < n_out; ++i) res[i] = out[i];
  if (f->eval(arg, res, iw, w, 0) != 0) {
    fprintf(stderr, "%s: evaluation failed\n", f->name);
    status = 1;
  }
  for (i = 0; i < n_out && status == 0; ++i) {
    long k, n = dense_size(f->sparsity_out(i));
    double scale = 1.0, err = 0.0;
    for (k = 0; k < n; ++k) scale = fmax(scale, fabs(ref[i][k]));
    for (k = 0; k < n; ++k) err = fmax(err, fabs(out[i][k] - ref[i][k]));
    worst = fmax(worst, err / scale);
    if (!(err <= REL_TOL * scale)) status = 1;
  }
  printf("%-10s case %d: max relative error %.3e %s\n", f->name, index, worst, status ? "FAIL" : "ok");
  for (i = 0; i < MAX_IO; ++i) {
    free(in[i]);
    free(ref[i]);
    free(out[i]);
  }
  free(arg);
  free(res);
  free(iw);
  free(w);
  return status;
}

int main(int argc, char **argv) {
  const char *path = argc > 1 ? argv[1] : "reference_thesis.txt";
  FILE *fp = fopen(path, "r");
  char tag[16], name[64];
  int failures = 0, cases = 0;
  size_t k;
  if (fp == NULL) {
    fprintf(stderr, "cannot open %s\n", path);
    return 2;
  }
  while (fscanf(fp, "%15s %63s", tag, name) == 2) {
    const struct function *f = NULL;
    if (strcmp(tag, "case") != 0) break;
    for (k = 0; k < sizeof FUNCTIONS / sizeof FUNCTIONS[0]; ++k)
      if (strcmp(FUNCTIONS[k].name, name) == 0) f = &FUNCTIONS[k];
    if (f == NULL) {
      fprintf(stderr, "unknown function %s in %s\n", name, path);
      fclose(fp);
      return 2;
    }
    failures += run_case(fp, f, cases++);
  }
  fclose(fp);
  if (cases == 0) {
    fprintf(stderr, "no cases in %s\n", path);
    return 2;
  }
  printf("%d of %d cases passed\n", cases - failures, cases);
  return failures ? 1 : 0;
}
