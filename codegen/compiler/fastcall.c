/* _usm_fastcall: the thin binding between Python and the generated functions.
 *
 * Part of usm-dyn (not generated). usm_dyn.codegen.compiler.binding compiles it on first
 * use with the system C compiler and the Python headers, into the codegen cache.
 *
 * A Kernel wraps one casadi-generated function
 *     int f(const double **arg, double **res, long long *iw, double *w, int mem)
 * with its argument and work arrays allocated once. A call hands the
 * function the memory of the caller's float64 numpy arrays (no copy of the
 * inputs) and returns new numpy arrays (matrices in Fortran order, as casadi
 * writes them), after checking each input's type and size and, where asked,
 * that it is finite, within bounds and holds a unit quaternion. The checks run
 * in C, so a call costs about a microsecond above the function itself; when a
 * check fails the call raises ValueError(input index, reason), and the Python
 * side re-validates to give the user the full message.
 *
 * Batches (a leading dimension N) and fixed-step rollouts loop in C over the
 * same function. Not thread safe: one Kernel per thread.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef int (*casadi_fn)(const double **arg, double **res, long long *iw, double *w, int mem);

typedef struct {
    Py_ssize_t start, stop;
    double bound;
} Range;

typedef struct {
    int finite;        /* check every entry is finite */
    int n_ranges;      /* |entry| <= bound on each range */
    Range *ranges;
    Py_ssize_t unit_start, unit_stop; /* | |v[start:stop]| - 1 | <= unit_tol, if stop > start */
    double unit_tol;
} Check;

typedef struct {
    PyObject_HEAD
    casadi_fn fn;
    int n_in, n_out, n_free;
    int check_outputs;   /* every output entry must be finite */
    Py_ssize_t *in_size, *out_size;
    npy_intp *out_rows, *out_cols;
    Check *checks;
    double **bound_data; /* owned copies of the bound (constant) inputs */
    double *scalars;     /* one slot per input, for Python floats */
    const double **arg;
    double **res;
    long long *iw;
    double *w;
} Kernel;

/* ValueError((index, reason)): input `index` (or output -1 - index) failed a check. */
static PyObject *input_error(int index, const char *reason) {
    PyObject *value = Py_BuildValue("(is)", index, reason);
    if (value) {
        PyErr_SetObject(PyExc_ValueError, value);
        Py_DECREF(value);
    }
    return NULL;
}

static void kernel_free_checks(Kernel *k) {
    if (k->checks) {
        for (int i = 0; i < k->n_in; i++) free(k->checks[i].ranges);
    }
}

static void Kernel_dealloc(Kernel *k) {
    kernel_free_checks(k);
    if (k->bound_data) {
        for (int i = 0; i < k->n_in; i++) free(k->bound_data[i]);
    }
    free(k->bound_data);
    free(k->checks);
    free(k->in_size);
    free(k->out_size);
    free(k->out_rows);
    free(k->out_cols);
    free(k->scalars);
    free(k->arg);
    free(k->res);
    free(k->iw);
    free(k->w);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

static Py_ssize_t *sizes_of(PyObject *seq, int *n) {
    PyObject *fast = PySequence_Fast(seq, "sizes must be a sequence");
    if (!fast) return NULL;
    *n = (int)PySequence_Fast_GET_SIZE(fast);
    Py_ssize_t *out = calloc((size_t)(*n > 0 ? *n : 1), sizeof(Py_ssize_t));
    for (int i = 0; i < *n; i++) {
        out[i] = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(fast, i));
    }
    Py_DECREF(fast);
    if (PyErr_Occurred()) {
        free(out);
        return NULL;
    }
    return out;
}

static int Kernel_init(Kernel *k, PyObject *args, PyObject *kwds) {
    unsigned long long address;
    PyObject *ins, *rows, *cols;
    Py_ssize_t sz_arg, sz_res, sz_iw, sz_w;
    int n_cols;
    (void)kwds;
    if (!PyArg_ParseTuple(args, "KOOOnnnn", &address, &ins, &rows, &cols, &sz_arg, &sz_res, &sz_iw, &sz_w))
        return -1;
    k->fn = (casadi_fn)(size_t)address;
    Py_ssize_t *r = sizes_of(rows, &k->n_out), *c = sizes_of(cols, &n_cols);
    if (!(k->in_size = sizes_of(ins, &k->n_in)) || !r || !c || n_cols != k->n_out) {
        free(r);
        free(c);
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "output rows and cols differ in number");
        return -1;
    }
    k->out_size = calloc((size_t)k->n_out + 1, sizeof(Py_ssize_t));
    k->out_rows = calloc((size_t)k->n_out + 1, sizeof(npy_intp));
    k->out_cols = calloc((size_t)k->n_out + 1, sizeof(npy_intp));
    for (int i = 0; i < k->n_out; i++) {
        k->out_size[i] = r[i] * c[i];
        k->out_rows[i] = r[i];
        k->out_cols[i] = c[i];
    }
    free(r);
    free(c);
    if (sz_arg < k->n_in || sz_res < k->n_out) {
        PyErr_SetString(PyExc_ValueError, "work sizes smaller than the number of inputs or outputs");
        return -1;
    }
    k->n_free = k->n_in;
    k->checks = calloc((size_t)k->n_in + 1, sizeof(Check));
    k->bound_data = calloc((size_t)k->n_in + 1, sizeof(double *));
    k->scalars = calloc((size_t)k->n_in + 1, sizeof(double));
    k->arg = calloc((size_t)sz_arg + 1, sizeof(double *));
    k->res = calloc((size_t)sz_res + 1, sizeof(double *));
    k->iw = calloc((size_t)sz_iw + 1, sizeof(long long));
    k->w = calloc((size_t)sz_w + 1, sizeof(double));
    if (!k->checks || !k->bound_data || !k->scalars || !k->arg || !k->res || !k->iw || !k->w) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* set_check(index, finite, ranges [(start, stop, bound)], unit_start, unit_stop, unit_tol) */
static PyObject *Kernel_set_check(Kernel *k, PyObject *args) {
    int index, finite;
    PyObject *ranges;
    Py_ssize_t us, ue;
    double tol;
    if (!PyArg_ParseTuple(args, "ipOnnd", &index, &finite, &ranges, &us, &ue, &tol)) return NULL;
    if (index < 0 || index >= k->n_in) {
        PyErr_SetString(PyExc_IndexError, "no such input");
        return NULL;
    }
    PyObject *fast = PySequence_Fast(ranges, "ranges must be a sequence");
    if (!fast) return NULL;
    Check *c = &k->checks[index];
    free(c->ranges);
    c->n_ranges = (int)PySequence_Fast_GET_SIZE(fast);
    c->ranges = calloc((size_t)c->n_ranges + 1, sizeof(Range));
    for (int i = 0; i < c->n_ranges; i++) {
        PyObject *item = PySequence_Fast_GET_ITEM(fast, i);
        if (!PyArg_ParseTuple(item, "nnd", &c->ranges[i].start, &c->ranges[i].stop, &c->ranges[i].bound)) {
            Py_DECREF(fast);
            return NULL;
        }
    }
    Py_DECREF(fast);
    c->finite = finite;
    c->unit_start = us;
    c->unit_stop = ue;
    c->unit_tol = tol;
    Py_RETURN_NONE;
}

/* bind(constants): the last len(constants) inputs, copied once */
static PyObject *Kernel_bind(Kernel *k, PyObject *args) {
    PyObject *constants;
    if (!PyArg_ParseTuple(args, "O", &constants)) return NULL;
    PyObject *fast = PySequence_Fast(constants, "constants must be a sequence");
    if (!fast) return NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(fast);
    if (n > k->n_in) {
        Py_DECREF(fast);
        PyErr_SetString(PyExc_ValueError, "more constants than inputs");
        return NULL;
    }
    int first = k->n_in - (int)n;
    for (Py_ssize_t j = 0; j < n; j++) {
        int i = first + (int)j;
        Py_buffer view;
        if (PyObject_GetBuffer(PySequence_Fast_GET_ITEM(fast, j), &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
            Py_DECREF(fast);
            return NULL;
        }
        if (view.format == NULL || strcmp(view.format, "d") != 0
            || view.len != k->in_size[i] * (Py_ssize_t)sizeof(double)) {
            PyBuffer_Release(&view);
            Py_DECREF(fast);
            return input_error(i, "a constant of the wrong type or size");
        }
        free(k->bound_data[i]);
        k->bound_data[i] = malloc((size_t)view.len + sizeof(double));
        memcpy(k->bound_data[i], view.buf, (size_t)view.len);
        PyBuffer_Release(&view);
    }
    Py_DECREF(fast);
    k->n_free = first;
    Py_RETURN_NONE;
}

static const char *check_values(const Check *c, const double *v, Py_ssize_t n) {
    if (c->finite) {
        for (Py_ssize_t i = 0; i < n; i++)
            if (!isfinite(v[i])) return "not finite";
    }
    for (int r = 0; r < c->n_ranges; r++) {
        for (Py_ssize_t i = c->ranges[r].start; i < c->ranges[r].stop && i < n; i++)
            if (fabs(v[i]) > c->ranges[r].bound) return "beyond its bound";
    }
    if (c->unit_stop > c->unit_start) {
        double s = 0.0;
        for (Py_ssize_t i = c->unit_start; i < c->unit_stop && i < n; i++) s += v[i] * v[i];
        if (fabs(sqrt(s) - 1.0) > c->unit_tol) return "not a unit quaternion";
    }
    return NULL;
}

/* The data of free input i: a C-contiguous float64 array of its size (or, in
 * a batch, of n times its size), or a float for a scalar input. */
static const double *input_data(Kernel *k, PyObject *obj, int i, Py_ssize_t n, int *batched) {
    *batched = 0;
    if (PyArray_Check(obj)) {
        PyArrayObject *a = (PyArrayObject *)obj;
        if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(a)) {
            input_error(i, "not a contiguous float64 array");
            return NULL;
        }
        npy_intp items = PyArray_SIZE(a);
        /* A batch stacks items along a leading dimension n: (n,) for a scalar
         * input, (n, size) otherwise (Python flattens each matrix item). */
        int stacked = n > 0 && PyArray_NDIM(a) == (k->in_size[i] == 1 ? 1 : 2) && PyArray_DIM(a, 0) == n
                      && items == n * k->in_size[i];
        if (stacked) {
            *batched = 1;
            return (const double *)PyArray_DATA(a);
        }
        /* One item: a vector (ndim 1), or a 0-d array for a scalar; a (size, 1)
         * column is refused, as the numpy backend refuses it, not read as a vector. */
        int one_item = PyArray_NDIM(a) == 1 || (PyArray_NDIM(a) == 0 && k->in_size[i] == 1);
        if (items == k->in_size[i] && one_item) return (const double *)PyArray_DATA(a);
        input_error(i, items == k->in_size[i] ? "not a vector (ndim 1)" : "wrong size");
        return NULL;
    }
    if (PyFloat_CheckExact(obj) && k->in_size[i] == 1) {
        k->scalars[i] = PyFloat_AS_DOUBLE(obj);
        return &k->scalars[i];
    }
    input_error(i, "not a contiguous float64 array");
    return NULL;
}

/* A new output array: (rows,) for a vector, (rows, cols) in Fortran order for a
 * matrix; with a batch, (n, size) or (n, cols, rows) in C order (swap its last axes). */
static PyObject *new_output(Kernel *k, int o, Py_ssize_t n) {
    npy_intp r = k->out_rows[o], c = k->out_cols[o];
    int matrix = r > 1 && c > 1;
    if (n > 0) {
        npy_intp dims[3] = {n, matrix ? c : r * c, r};
        return PyArray_SimpleNew(matrix ? 3 : 2, dims, NPY_DOUBLE);
    }
    if (!matrix) {
        npy_intp dims[1] = {r * c};
        return PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    }
    npy_intp dims[2] = {r, c};
    return PyArray_New(&PyArray_Type, 2, dims, NPY_DOUBLE, NULL, NULL, 0, NPY_ARRAY_F_CONTIGUOUS, NULL);
}

/* The shared body of __call__ and batch: n = 0 for one call. Returns a tuple of outputs. */
static PyObject *evaluate(Kernel *k, PyObject *inputs, Py_ssize_t n) {
    if (!PyTuple_Check(inputs) && !PyList_Check(inputs)) {
        PyErr_SetString(PyExc_TypeError, "inputs must be a tuple or a list");
        return NULL;
    }
    PyObject *ins = PySequence_Fast(inputs, "inputs must be a sequence");
    if (!ins) return NULL;
    int n_in = (int)PySequence_Fast_GET_SIZE(ins);
    PyObject *outs = NULL;
    const double *data[64];
    int batched[64];
    if (n_in != k->n_free || n_in > 64 || k->n_out > 64) {
        PyErr_Format(PyExc_TypeError, "expected %d inputs, got %d", k->n_free, n_in);
        goto fail;
    }
    for (int i = 0; i < n_in; i++) {
        data[i] = input_data(k, PySequence_Fast_GET_ITEM(ins, i), i, n, &batched[i]);
        if (!data[i]) goto fail;
    }
    outs = PyTuple_New(k->n_out);
    if (!outs) goto fail;
    for (int o = 0; o < k->n_out; o++) {
        PyObject *a = new_output(k, o, n);
        if (!a) goto fail;
        PyTuple_SET_ITEM(outs, o, a);
    }
    for (int i = k->n_free; i < k->n_in; i++) k->arg[i] = k->bound_data[i];
    Py_ssize_t items = n > 0 ? n : 1;
    for (Py_ssize_t j = 0; j < items; j++) {
        for (int i = 0; i < n_in; i++) {
            const double *v = data[i] + (batched[i] ? j * k->in_size[i] : 0);
            if (j == 0 || batched[i]) {
                const char *why = check_values(&k->checks[i], v, k->in_size[i]);
                if (why) {
                    input_error(i, why);
                    goto fail;
                }
            }
            k->arg[i] = v;
        }
        for (int o = 0; o < k->n_out; o++)
            k->res[o] = (double *)PyArray_DATA((PyArrayObject *)PyTuple_GET_ITEM(outs, o)) + j * k->out_size[o];
        if (k->fn(k->arg, k->res, k->iw, k->w, 0) != 0) {
            PyErr_SetString(PyExc_RuntimeError, "the generated function returned an error");
            goto fail;
        }
        if (k->check_outputs) {
            for (int o = 0; o < k->n_out; o++) {
                for (Py_ssize_t e = 0; e < k->out_size[o]; e++) {
                    if (!isfinite(k->res[o][e])) {
                        input_error(-1 - o, "not finite");
                        goto fail;
                    }
                }
            }
        }
    }
    Py_DECREF(ins);
    return outs;
fail:
    Py_XDECREF(outs);
    Py_DECREF(ins);
    return NULL;
}

/* k(inputs) -> outputs: one evaluation. */
static PyObject *Kernel_call(Kernel *k, PyObject *args, PyObject *kwds) {
    (void)kwds;
    if (PyTuple_GET_SIZE(args) != 1) {
        PyErr_SetString(PyExc_TypeError, "k(inputs): one tuple of inputs");
        return NULL;
    }
    return evaluate(k, PyTuple_GET_ITEM(args, 0), 0);
}

/* batch(n, inputs) -> outputs: n evaluations; an input of n times its size is
 * taken item by item (a leading dimension n), one of its size is shared. */
static PyObject *Kernel_batch(Kernel *k, PyObject *args) {
    Py_ssize_t n;
    PyObject *inputs;
    if (!PyArg_ParseTuple(args, "nO", &n, &inputs)) return NULL;
    if (n < 1) {
        PyErr_SetString(PyExc_ValueError, "a batch needs at least one item");
        return NULL;
    }
    return evaluate(k, inputs, n);
}

/* rollout(x0 (N*nx), U (N*T*nu), X (N*(T+1)*nx), N, T): x_{t+1} = f(x_t, u_t, constants)
 * for N robots over T steps; inputs 0 and 1 of the function are x and u, output 0 is x_next. */
static PyObject *Kernel_rollout(Kernel *k, PyObject *args) {
    PyObject *x0_obj, *u_obj, *x_obj;
    Py_ssize_t N, T;
    if (!PyArg_ParseTuple(args, "OOOnn", &x0_obj, &u_obj, &x_obj, &N, &T)) return NULL;
    if (k->n_free != 2 || k->n_out < 1 || k->out_size[0] != k->in_size[0]) {
        PyErr_SetString(PyExc_TypeError, "rollout needs a step function f(x, u, bound constants) -> x_next");
        return NULL;
    }
    Py_ssize_t nx = k->in_size[0], nu = k->in_size[1];
    Py_buffer bx0, bu, bx;
    if (PyObject_GetBuffer(x0_obj, &bx0, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (PyObject_GetBuffer(u_obj, &bu, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&bx0);
        return NULL;
    }
    if (PyObject_GetBuffer(x_obj, &bx, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&bx0);
        PyBuffer_Release(&bu);
        return NULL;
    }
    PyObject *result = NULL;
    if (strcmp(bx0.format, "d") || strcmp(bu.format, "d") || strcmp(bx.format, "d")
        || bx0.len != N * nx * (Py_ssize_t)sizeof(double) || bu.len != N * T * nu * (Py_ssize_t)sizeof(double)
        || bx.len != N * (T + 1) * nx * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "rollout arrays of the wrong type or size");
        goto done;
    }
    const double *x0 = bx0.buf, *U = bu.buf;
    double *X = bx.buf;
    for (int i = k->n_free; i < k->n_in; i++) k->arg[i] = k->bound_data[i];
    Py_ssize_t bad_robot = -1, bad_step = -1;
    int failed = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < N && !failed && bad_robot < 0; r++) {
        double *xr = X + r * (T + 1) * nx;
        memcpy(xr, x0 + r * nx, (size_t)nx * sizeof(double));
        for (Py_ssize_t s = 0; s < T; s++) {
            k->arg[0] = xr + s * nx;
            k->arg[1] = U + (r * T + s) * nu;
            k->res[0] = xr + (s + 1) * nx;
            for (int o = 1; o < k->n_out; o++) k->res[o] = NULL;
            if (k->fn(k->arg, k->res, k->iw, k->w, 0) != 0) {
                failed = 1;
                break;
            }
            for (Py_ssize_t i = 0; i < nx; i++) {
                if (!isfinite(xr[(s + 1) * nx + i])) {
                    bad_robot = r;
                    bad_step = s;
                    break;
                }
            }
            if (bad_robot >= 0) break;
        }
    }
    Py_END_ALLOW_THREADS
    if (failed) {
        PyErr_SetString(PyExc_RuntimeError, "the generated step function returned an error");
        goto done;
    }
    if (bad_robot >= 0) {
        PyObject *value = Py_BuildValue("(snn)", "not finite", bad_robot, bad_step);
        if (value) {
            PyErr_SetObject(PyExc_FloatingPointError, value);
            Py_DECREF(value);
        }
        goto done;
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&bx0);
    PyBuffer_Release(&bu);
    PyBuffer_Release(&bx);
    return result;
}

static PyObject *Kernel_check_outputs(Kernel *k, PyObject *args) {
    int flag;
    if (!PyArg_ParseTuple(args, "p", &flag)) return NULL;
    k->check_outputs = flag;
    Py_RETURN_NONE;
}

static PyMethodDef Kernel_methods[] = {
    {"check_outputs", (PyCFunction)Kernel_check_outputs, METH_VARARGS,
     "check_outputs(flag): raise ValueError((-1 - output, 'not finite')) for a non-finite output"},
    {"set_check", (PyCFunction)Kernel_set_check, METH_VARARGS,
     "set_check(index, finite, ranges, unit_start, unit_stop, unit_tol): what a call checks of an input"},
    {"bind", (PyCFunction)Kernel_bind, METH_VARARGS, "bind(constants): copy the last inputs once"},
    {"batch", (PyCFunction)Kernel_batch, METH_VARARGS, "batch(n, inputs) -> outputs: n evaluations in C"},
    {"rollout", (PyCFunction)Kernel_rollout, METH_VARARGS,
     "rollout(x0, U, X, N, T): N robots over T steps of x_next = f(x, u)"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "_usm_fastcall.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Kernel(address, input_sizes, output_rows, output_cols, sz_arg, sz_res, sz_iw, sz_w): one generated "
              "function",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Kernel_init,
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_call = (ternaryfunc)Kernel_call,
    .tp_methods = Kernel_methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "_usm_fastcall",
    .m_doc = "The thin binding of usm-dyn's generated functions.",
    .m_size = -1,
};

PyMODINIT_FUNC PyInit__usm_fastcall(void) {
    import_array();
    if (PyType_Ready(&KernelType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
