/* c_timer: the in-C time of one generated function, in a plain C loop.
 *
 * usage: c_timer LIBRARY SYMBOL INPUTS N REPEAT
 *   LIBRARY  a compiled usm-dyn library (libusm.so in the codegen cache)
 *   SYMBOL   the casadi function's C name, e.g. usm_thesis_forward_dynamics
 *   INPUTS   a file of doubles: every input, dense and column-major, in order
 *   N        calls per repeat; REPEAT repeats
 * prints the best time per call in nanoseconds. Built and run by
 * `python -m benchmarks` (benchmarks/__main__.py, section 4). */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef long long int casadi_int;
typedef int (*eval_t)(const double **, double **, casadi_int *, double *, int);
typedef int (*work_t)(casadi_int *, casadi_int *, casadi_int *, casadi_int *);
typedef casadi_int (*count_t)(void);
typedef const casadi_int *(*sparsity_t)(casadi_int);

static void *sym(void *lib, const char *base, const char *suffix) {
  char name[512];
  snprintf(name, sizeof name, "%s%s", base, suffix);
  void *p = dlsym(lib, name);
  if (!p) { fprintf(stderr, "c_timer: no symbol %s\n", name); exit(2); }
  return p;
}

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv) {
  if (argc != 6) { fprintf(stderr, "usage: c_timer LIBRARY SYMBOL INPUTS N REPEAT\n"); return 2; }
  void *lib = dlopen(argv[1], RTLD_NOW);
  if (!lib) { fprintf(stderr, "c_timer: %s\n", dlerror()); return 2; }
  const char *f = argv[2];
  /* POSIX's way from dlsym's object pointer to a function pointer (ISO C has none). */
  eval_t eval; work_t work; count_t n_in, n_out; sparsity_t sp_in, sp_out;
  *(void **)&eval = sym(lib, f, "");
  *(void **)&work = sym(lib, f, "_work");
  *(void **)&n_in = sym(lib, f, "_n_in");
  *(void **)&n_out = sym(lib, f, "_n_out");
  *(void **)&sp_in = sym(lib, f, "_sparsity_in");
  *(void **)&sp_out = sym(lib, f, "_sparsity_out");
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  const double **arg = calloc((size_t)sz_arg + 1, sizeof *arg);
  double **res = calloc((size_t)sz_res + 1, sizeof *res);
  casadi_int *iw = calloc((size_t)sz_iw + 1, sizeof *iw);
  double *w = calloc((size_t)sz_w + 1, sizeof *w);
  FILE *in = fopen(argv[3], "rb");
  if (!in) { fprintf(stderr, "c_timer: cannot open %s\n", argv[3]); return 2; }
  for (casadi_int i = 0; i < n_in(); i++) {
    const casadi_int *s = sp_in(i);
    size_t n = (size_t)(s[0] * s[1]);
    double *a = malloc((n + 1) * sizeof *a);
    if (fread(a, sizeof *a, n, in) != n) { fprintf(stderr, "c_timer: %s is short at input %lld\n", argv[3], i); return 2; }
    arg[i] = a;
  }
  fclose(in);
  for (casadi_int i = 0; i < n_out(); i++) {
    const casadi_int *s = sp_out(i);
    res[i] = malloc((size_t)(s[0] * s[1] + 1) * sizeof **res);
  }
  long n = atol(argv[4]), repeat = atol(argv[5]);
  double best = 1e30, sink = 0.0;
  for (long r = 0; r < repeat; r++) {
    double t0 = now();
    for (long k = 0; k < n; k++) {
      if (eval(arg, res, iw, w, 0)) { fprintf(stderr, "c_timer: %s failed\n", f); return 1; }
      sink += res[0][0];
    }
    double dt = (now() - t0) / (double)n;
    if (dt < best) best = dt;
  }
  printf("%.1f\n", best * 1e9);
  return sink != sink ? 3 : 0; /* a NaN output is an error of the inputs */
}
