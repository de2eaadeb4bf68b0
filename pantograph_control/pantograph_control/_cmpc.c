/* Compiled per-solve kernel of the MPC (mpc.py: MpcController.solve, the stacked form of _Stacked).
 *
 * What it does: the vector part of a solve whose plan keeps every bound, on the work vector and
 * matrices that mpc._Stacked builds once (no model, weight or design constant lives here):
 * check the inputs, shift the delay line, write the reference rows, their finite-difference
 * velocities, the clipped feed-forward inputs and the initial augmented states into the work
 * vector, form the unconstrained plan v = K w[:z_end] of both joints, and, when it keeps the input
 * bounds |v - d| <= clamp of both joints, the clipped plan, the predicted angles and velocities
 * and the command sequence. Anything else goes back to Python: unusual inputs (not float64
 * arrays, pairs of floats; non-finite values, whose error the Python path raises) before any
 * state changes, and a plan that leaves a bound (the QP solver's case) after the work vector is
 * written. Python (mpc.py) stays the reference: the stacked numpy form computes the same products
 * (PANTOGRAPH_PURE_PYTHON_CORE=1 or MpcController(compiled=False) selects it) and the per-joint
 * form _solve_reference is the test reference (pantograph_control/test/test_mpc_fast.py: agreement
 * within 1e-9; the products sum in another order than BLAS, so not bit for bit).
 *
 * Work vector layout (mpc._Stacked):
 *   [pos (N, 2) | vel (N, 2) | uff_0 (nb_0 + N) | uff_1 (nb_1 + N) | 1 | z0_0 | z0_1 | v_0 (N) | v_1 (N)]
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <pantograph_common/fast_pair.h>
#include <pantograph_common/kernel_type.h>

typedef struct {
    PyObject_HEAD
    PyObject *arrays; /* the arrays kept alive */
    int n, nb[2], m_line, uff_start, uff_rows, z[2], z_start, z_end, v[2], p_cols;
    double clamp;
    double *w, *line, *dist, *grad, *f, *k, *p_pos, *p_vel;
} MpcKernel;

/* a contiguous float64 array of n elements (writeable if asked) */
static double *array_data(PyObject *o, Py_ssize_t n, int writeable)
{
    if (!PyArray_Check(o) || PyArray_TYPE((PyArrayObject *)o) != NPY_DOUBLE ||
        PyArray_SIZE((PyArrayObject *)o) != n || !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)o) ||
        (writeable && !PyArray_ISWRITEABLE((PyArrayObject *)o))) {
        PyErr_Format(PyExc_ValueError, "the MPC kernel needs a contiguous float64 array of %zd elements", n);
        return NULL;
    }
    return (double *)PyArray_DATA((PyArrayObject *)o);
}

KERNEL_REFERENCES(MpcKernel, &self->arrays)

static void MpcKernel_dealloc(MpcKernel *self)
{
    kernel_dealloc((PyObject *)self);
}

/* MpcKernel(n, (nb_0, nb_1), m_line, clamp, (w, line, dist, grad, f, k, p_pos, p_vel)) */
static int MpcKernel_init(MpcKernel *self, PyObject *args, PyObject *kwds)
{
    PyObject *arrays;
    int n, nb0, nb1, m_line;
    double clamp;
    if (!PyArg_ParseTuple(args, "i(ii)idO!", &n, &nb0, &nb1, &m_line, &clamp, &PyTuple_Type, &arrays))
        return -1;
    if (n < 2 || nb0 < 1 || nb1 < 1 || m_line < nb0 || m_line < nb1 || PyTuple_GET_SIZE(arrays) != 8) {
        PyErr_SetString(PyExc_ValueError, "MpcKernel: bad dimensions");
        return -1;
    }
    self->n = n;
    self->nb[0] = nb0;
    self->nb[1] = nb1;
    self->m_line = m_line;
    self->clamp = clamp;
    self->uff_start = 4 * n;
    self->uff_rows = nb0 + nb1 + 2 * n;
    int one = self->uff_start + self->uff_rows;
    self->z_start = one + 1;
    self->z[0] = self->z_start;
    self->z[1] = self->z[0] + 2 + nb0;
    self->z_end = self->z[1] + 2 + nb1;
    self->v[0] = self->z_end;
    self->v[1] = self->z_end + n;
    int size = self->z_end + 2 * n;
    self->p_cols = size - self->z_start;
    Py_ssize_t shapes[8] = {size, 2 * m_line, 2, (Py_ssize_t)n * n, (Py_ssize_t)self->uff_rows * 2 * n,
                            (Py_ssize_t)2 * n * self->z_end, (Py_ssize_t)2 * n * self->p_cols,
                            (Py_ssize_t)2 * n * self->p_cols};
    double **ptrs[8] = {&self->w, &self->line, &self->dist, &self->grad, &self->f, &self->k, &self->p_pos,
                        &self->p_vel};
    for (int i = 0; i < 8; i++) {
        *ptrs[i] = array_data(PyTuple_GET_ITEM(arrays, i), shapes[i], i < 3);
        if (!*ptrs[i])
            return -1;
    }
    Py_INCREF(arrays);
    Py_XSETREF(self->arrays, arrays);
    return 0;
}

static inline double clip(double x, double lo, double hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}

/* solve(x0, u_prev, preview, dist or None, pp, pv, u_seq) -> None (Python path, nothing changed)
 * or flags: bit j = joint j's unconstrained plan keeps its bounds; 4 = both did, and the clipped
 * plan, pp[2:] / pv[2:] (predicted angles / velocities, (N, 2) row-major) and u_seq (N, 2) are written. */
static PyObject *MpcKernel_solve(MpcKernel *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "solve takes 7 arguments");
        return NULL;
    }
    const int n = self->n;
    double x0[2][2], up[2], d[2];
    PyObject *o = args[0];
    if (!PyArray_Check(o) || PyArray_TYPE((PyArrayObject *)o) != NPY_DOUBLE || PyArray_NDIM((PyArrayObject *)o) != 2 ||
        PyArray_DIM((PyArrayObject *)o, 0) != 2 || PyArray_DIM((PyArrayObject *)o, 1) != 2)
        Py_RETURN_NONE;
    {
        char *p = PyArray_BYTES((PyArrayObject *)o);
        npy_intp s0 = PyArray_STRIDE((PyArrayObject *)o, 0), s1 = PyArray_STRIDE((PyArrayObject *)o, 1);
        for (int j = 0; j < 2; j++)
            for (int c = 0; c < 2; c++)
                x0[j][c] = *(double *)(p + j * s0 + c * s1);
    }
    if (!fast_pair(args[1], &up[0], &up[1]))
        Py_RETURN_NONE;
    o = args[2];
    if (!PyArray_CheckExact(o) || PyArray_TYPE((PyArrayObject *)o) != NPY_DOUBLE)
        Py_RETURN_NONE;
    PyArrayObject *pa = (PyArrayObject *)o;
    npy_intp rows, rs, cs;
    if (PyArray_NDIM(pa) == 1 && PyArray_DIM(pa, 0) == 2) {
        rows = 1;
        rs = 0;
        cs = PyArray_STRIDE(pa, 0);
    } else if (PyArray_NDIM(pa) == 2 && PyArray_DIM(pa, 1) == 2 && PyArray_DIM(pa, 0) >= 1) {
        rows = PyArray_DIM(pa, 0);
        rs = PyArray_STRIDE(pa, 0);
        cs = PyArray_STRIDE(pa, 1);
    } else {
        Py_RETURN_NONE;
    }
    char *pp_ref = PyArray_BYTES(pa);
    if (args[3] == Py_None) {
        d[0] = self->dist[0];
        d[1] = self->dist[1];
    } else if (!fast_pair(args[3], &d[0], &d[1])) {
        Py_RETURN_NONE;
    }
    double *pp = PyArray_Check(args[4]) ? (double *)PyArray_DATA((PyArrayObject *)args[4]) : NULL;
    double *pv = PyArray_Check(args[5]) ? (double *)PyArray_DATA((PyArrayObject *)args[5]) : NULL;
    double *us = PyArray_Check(args[6]) ? (double *)PyArray_DATA((PyArrayObject *)args[6]) : NULL;
    if (!array_data(args[4], 2 * n + 2, 1) || !array_data(args[5], 2 * n + 2, 1) || !array_data(args[6], 2 * n, 1))
        return NULL;
    /* every input finite, else the Python path raises the error */
    int finite = isfinite(x0[0][0]) && isfinite(x0[0][1]) && isfinite(x0[1][0]) && isfinite(x0[1][1]) &&
                 isfinite(up[0]) && isfinite(up[1]) && isfinite(d[0]) && isfinite(d[1]);
    for (npy_intp r = 0; finite && r < rows; r++)
        finite = isfinite(*(double *)(pp_ref + r * rs)) && isfinite(*(double *)(pp_ref + r * rs + cs));
    if (!finite)
        Py_RETURN_NONE;

    /* ---- all inputs valid: state changes from here on */
    double *w = self->w, *line = self->line;
    for (int i = self->m_line - 1; i > 0; i--) {
        line[2 * i] = line[2 * i - 2];
        line[2 * i + 1] = line[2 * i - 1];
    }
    line[0] = up[0];
    line[1] = up[1];
    self->dist[0] = d[0];
    self->dist[1] = d[1];
    double *pos = w, *vel = w + 2 * n;
    for (int i = 0; i < n; i++) {
        npy_intp r = i < rows ? i : rows - 1;
        pos[2 * i] = *(double *)(pp_ref + r * rs);
        pos[2 * i + 1] = *(double *)(pp_ref + r * rs + cs);
    }
    for (int i = 0; i < n; i++) {
        double s0 = 0.0, s1 = 0.0;
        const double *g = self->grad + (Py_ssize_t)i * n;
        for (int c = 0; c < n; c++) {
            s0 += g[c] * pos[2 * c];
            s1 += g[c] * pos[2 * c + 1];
        }
        vel[2 * i] = s0;
        vel[2 * i + 1] = s1;
    }
    for (int j = 0; j < 2; j++) {
        double *z = w + self->z[j];
        z[0] = x0[j][0];
        z[1] = x0[j][1];
        for (int l = 0; l < self->nb[j]; l++)
            z[2 + l] = line[2 * l + j] + d[j];
    }
    const double c = self->clamp;
    for (int r = 0; r < self->uff_rows; r++) {
        const double *fr = self->f + (Py_ssize_t)r * 2 * n;
        double s = 0.0;
        for (int q = 0; q < 2 * n; q++)
            s += fr[q] * vel[q];
        w[self->uff_start + r] = clip(s, -c, c);
    }
    int flags = 0;
    for (int j = 0; j < 2; j++) {
        int keeps = 1;
        for (int i = 0; i < n; i++) {
            const double *kr = self->k + (Py_ssize_t)(j * n + i) * self->z_end;
            double s = 0.0;
            for (int q = 0; q < self->z_end; q++)
                s += kr[q] * w[q];
            w[self->v[j] + i] = s;
            keeps = keeps && fabs(s - d[j]) <= c; /* false for a non-finite s */
        }
        if (keeps)
            flags |= 1 << j;
    }
    if (flags != 3)
        return PyLong_FromLong(flags);
    for (int j = 0; j < 2; j++)
        for (int i = 0; i < n; i++)
            w[self->v[j] + i] = clip(w[self->v[j] + i], d[j] - c, d[j] + c);
    pp[0] = x0[0][0];
    pp[1] = x0[1][0];
    pv[0] = x0[0][1];
    pv[1] = x0[1][1];
    const double *pin = w + self->z_start;
    for (int r = 0; r < 2 * n; r++) {
        const double *a = self->p_pos + (Py_ssize_t)r * self->p_cols, *b = self->p_vel + (Py_ssize_t)r * self->p_cols;
        double s = 0.0, t = 0.0;
        for (int q = 0; q < self->p_cols; q++) {
            s += a[q] * pin[q];
            t += b[q] * pin[q];
        }
        pp[2 + r] = s;
        pv[2 + r] = t;
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < 2; j++)
            us[2 * i + j] = clip(w[self->v[j] + i] - d[j], -c, c);
    return PyLong_FromLong(7);
}

static PyMethodDef MpcKernel_methods[] = {
    {"solve", (PyCFunction)(void (*)(void))MpcKernel_solve, METH_FASTCALL, "MpcController.solve's vector part"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject MpcKernelType = KERNEL_TYPE(MpcKernel, "pantograph_control._cmpc.MpcKernel",
    "Per-solve kernel of the MPC (see the C file's header).");

KERNEL_MODULE(_cmpc, "Compiled per-solve kernel of the MPC.", &MpcKernelType)
