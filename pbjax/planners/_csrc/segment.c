/* pbjax.planners._segment: the exact segment test of pbjax.planners._grid.ExactGrid in C.
 *
 * The OMPL planners call the motion validator once per collision check, hundreds of thousands
 * of times per solve on 3D maps; in Python the walk over the segment's cells was about three
 * quarters of a solve. These functions are the same walk, operation for operation in double
 * precision (built with -ffp-contract=off, so no fused multiply-add changes a rounding), over
 * the same C-ordered byte views ExactGrid keeps: their answers are those of ExactGrid._free2 /
 * _free3, which stay the reference (tests/planners/test_segment_c.py compares them).
 *
 * Plain CPython C API, no JAX: the OMPL worker processes import it.
 *
 *   free2(view0, view1, n0, n1, margin, a0, a1, b0, b1) -> bool
 *   free3(view0, view1, view2, n0, n1, n2, margin, a0, a1, a2, b0, b1, b2) -> bool
 *
 * view_k is the grid's bytes (0 free, 1 blocked) transposed so that axis k is last (the other
 * axes in order before it), n_i the grid's shape. Non-finite coordinates answer False.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

/* One view: its bytes and its shape (the grid's axes permuted, the walked axis last). */
typedef struct {
    const unsigned char *blk;
    long long n[3];
} view_t;

static int run_blocked(const unsigned char *blk, long long base, long long first, long long last) {
    return memchr(blk + base + first, 1, (size_t)(last - first + 1)) != NULL;
}

/* The parameters t in [lo, hi] at which a + t d lies in slab i (cell i widened by the margin m):
 * [*t0, *t1]; 0 when there are none. d != 0. */
static int slab(long long i, double a, double d, double m, double lo, double hi, double *t0, double *t1) {
    double ta = ((double)i - 0.5 - m - a) / d;
    double tb = ((double)i + 0.5 + m - a) / d;
    if (ta > tb) { double t = ta; ta = tb; tb = t; }
    *t0 = ta > lo ? ta : lo;
    *t1 = tb < hi ? tb : hi;
    return !(*t0 > *t1);
}

/* The cells [*first, *last] that the coordinates c0..c1 (either order) touch, widened by the
 * margin; 0 when they leave the axis' n cells (outside counts as blocked). */
static int cells(double c0, double c1, double m, long long n, long long *first, long long *last) {
    if (c0 > c1) { double t = c0; c0 = c1; c1 = t; }
    double f = ceil(c0 - 0.5 - m), l = floor(c1 + 0.5 + m);
    if (f < 0 || l >= (double)n) return 0;
    *first = (long long)f;
    *last = (long long)l;
    return 1;
}

/* ExactGrid._free2 */
static int walk2(double a0, double a1, double b0, double b1, const view_t *v, double m) {
    long long n1 = v->n[1], rf, rl, cf, cl;
    double d0 = b0 - a0, d1 = b1 - a1;
    if (!cells(a0, b0, m, v->n[0], &rf, &rl)) return 0;
    for (long long r = rf; r <= rl; r++) {
        double c0 = a1, c1 = b1, t0, t1;
        if (d0 != 0.0) {
            if (!slab(r, a0, d0, m, 0.0, 1.0, &t0, &t1)) continue;
            c0 = a1 + t0 * d1;
            c1 = a1 + t1 * d1;
        }
        if (!cells(c0, c1, m, n1, &cf, &cl)) return 0;
        if (run_blocked(v->blk, r * n1, cf, cl)) return 0;
    }
    return 1;
}

/* ExactGrid._free3 */
static int walk3(const double a[3], const double b[3], const view_t *v, double m) {
    long long n1 = v->n[1], n2 = v->n[2], zf, zl, rf, rl, cf, cl;
    double d0 = b[0] - a[0], d1 = b[1] - a[1], d2 = b[2] - a[2];
    if (!cells(a[0], b[0], m, v->n[0], &zf, &zl)) return 0;
    for (long long z = zf; z <= zl; z++) {
        double s0 = 0.0, s1 = 1.0;
        if (d0 != 0.0 && !slab(z, a[0], d0, m, 0.0, 1.0, &s0, &s1)) continue;
        if (!cells(a[1] + s0 * d1, a[1] + s1 * d1, m, n1, &rf, &rl)) return 0;
        for (long long r = rf; r <= rl; r++) {
            double t0 = s0, t1 = s1;
            if (d1 != 0.0 && !slab(r, a[1], d1, m, s0, s1, &t0, &t1)) continue;
            if (!cells(a[2] + t0 * d2, a[2] + t1 * d2, m, n2, &cf, &cl)) return 0;
            if (run_blocked(v->blk, (z * n1 + r) * n2, cf, cl)) return 0;
        }
    }
    return 1;
}

/* Reads args[i] as a double (a float or an int); -1 with an exception set on failure. */
static int get_double(PyObject *o, double *out) {
    double x = PyFloat_AsDouble(o);
    if (x == -1.0 && PyErr_Occurred()) return -1;
    *out = x;
    return 0;
}

static int get_view(PyObject *o, Py_ssize_t need, const unsigned char **blk) {
    if (!PyBytes_Check(o)) {
        PyErr_SetString(PyExc_TypeError, "views must be bytes");
        return -1;
    }
    if (PyBytes_GET_SIZE(o) != need) {
        PyErr_Format(PyExc_ValueError, "view of %zd bytes for a grid of %zd cells", PyBytes_GET_SIZE(o), need);
        return -1;
    }
    *blk = (const unsigned char *)PyBytes_AS_STRING(o);
    return 0;
}

static PyObject *free2(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 9) {
        PyErr_Format(PyExc_TypeError, "free2 takes 9 arguments (view0, view1, n0, n1, margin, a0, a1, b0, b1), got %zd", nargs);
        return NULL;
    }
    long long n0 = PyLong_AsLongLong(args[2]), n1 = PyLong_AsLongLong(args[3]);
    if (PyErr_Occurred()) return NULL;
    double m, a0, a1, b0, b1;
    if (get_double(args[4], &m) || get_double(args[5], &a0) || get_double(args[6], &a1) ||
        get_double(args[7], &b0) || get_double(args[8], &b1))
        return NULL;
    view_t v0, v1;
    if (get_view(args[0], (Py_ssize_t)(n0 * n1), &v0.blk) || get_view(args[1], (Py_ssize_t)(n0 * n1), &v1.blk)) return NULL;
    if (!isfinite(a0) || !isfinite(a1) || !isfinite(b0) || !isfinite(b1)) Py_RETURN_FALSE;
    int ok;
    if (fabs(b1 - a1) >= fabs(b0 - a0)) { /* walk axis 1 as runs: the view with axis 1 last */
        v1.n[0] = n0; v1.n[1] = n1;
        ok = walk2(a0, a1, b0, b1, &v1, m);
    } else {
        v0.n[0] = n1; v0.n[1] = n0;
        ok = walk2(a1, a0, b1, b0, &v0, m);
    }
    return PyBool_FromLong(ok);
}

static PyObject *free3(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 13) {
        PyErr_Format(PyExc_TypeError,
                     "free3 takes 13 arguments (view0, view1, view2, n0, n1, n2, margin, a0, a1, a2, b0, b1, b2), got %zd", nargs);
        return NULL;
    }
    long long n[3];
    for (int k = 0; k < 3; k++) n[k] = PyLong_AsLongLong(args[3 + k]);
    if (PyErr_Occurred()) return NULL;
    double m, a[3], b[3];
    if (get_double(args[6], &m)) return NULL;
    for (int k = 0; k < 3; k++)
        if (get_double(args[7 + k], &a[k]) || get_double(args[10 + k], &b[k])) return NULL;
    view_t views[3];
    for (int k = 0; k < 3; k++)
        if (get_view(args[k], (Py_ssize_t)(n[0] * n[1] * n[2]), &views[k].blk)) return NULL;
    for (int k = 0; k < 3; k++)
        if (!isfinite(a[k]) || !isfinite(b[k])) Py_RETURN_FALSE;
    /* the longest axis is walked last (the first of equals, as Python's max does) */
    int last = 0;
    for (int k = 1; k < 3; k++)
        if (fabs(b[k] - a[k]) > fabs(b[last] - a[last])) last = k;
    int perm[3], j = 0;
    for (int k = 0; k < 3; k++)
        if (k != last) perm[j++] = k;
    perm[2] = last;
    view_t *v = &views[last];
    double pa[3], pb[3];
    for (int k = 0; k < 3; k++) {
        v->n[k] = n[perm[k]];
        pa[k] = a[perm[k]];
        pb[k] = b[perm[k]];
    }
    return PyBool_FromLong(walk3(pa, pb, v, m));
}

static PyMethodDef methods[] = {
    {"free2", (PyCFunction)(void (*)(void))free2, METH_FASTCALL,
     "free2(view0, view1, n0, n1, margin, a0, a1, b0, b1) -> bool: ExactGrid.segment_free2 in C."},
    {"free3", (PyCFunction)(void (*)(void))free3, METH_FASTCALL,
     "free3(view0, view1, view2, n0, n1, n2, margin, a0, a1, a2, b0, b1, b2) -> bool: ExactGrid.segment_free3 in C."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_segment",
    "The exact segment test of pbjax.planners._grid.ExactGrid, compiled (no JAX).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__segment(void) { return PyModule_Create(&module); }
