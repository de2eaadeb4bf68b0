/* Compiled per-tick kernels of the observers (observers.py: derivative, Luenberger, steady-state
 * Kalman) and the linear laws (controllers.py: P, PV, state feedback with integral action), with
 * the friction compensation curve (friction.py) they use.
 *
 * Why hand-written C (CPython C API, METH_FASTCALL) and not CasADi code generation or Cython:
 * each call is ~40 scalar operations with branches (dead zone, stiction, saturation, anti-windup,
 * bumpless start, reference jumps) on 2-vectors; what costs is CPython's interpretation and the
 * argument conversion, not the arithmetic. CasADi's generated functions take and return dense
 * buffers through its own calling convention (more wrapping per call, and no branches on
 * state), Cython is not in requirements.lock; this file needs gcc and the Python and
 * numpy headers only, and setuptools builds it from the package's setup.py (colcon's ament_python
 * build runs it).
 *
 * One model, written once: the designs (gains, discretised matrices, the delay split, the
 * friction curve's parameters) are computed by the Python code and handed over at construction
 * (`_core_coefficients()` of each class); no physics or design constant lives here. The
 * recurrences below are the Python reference's operations in the same order (built with
 * -ffp-contract=off: no fused multiply-add), so they agree bit for bit
 * (pantograph_control/test/test_compiled_core.py, tests/test_compiled_core.py). The Python code
 * stays the reference: PANTOGRAPH_PURE_PYTHON_CORE=1, compiled=False or use_reference() selects it.
 *
 * Anything unusual goes back to the Python object that owns the kernel: inputs that are not
 * (2,) float64 arrays, pairs of floats or floats (and non-finite ones, whose error the reference
 * raises). The public arrays of the Python objects (estimate, innovation, command, error,
 * saturated, integrator, friction voltage) are the kernel's outputs: it writes into their buffers.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <pantograph_common/fast_pair.h>
#include <pantograph_common/kernel_type.h>

/* ------------------------------------------------------------------ shared helpers */
typedef struct {
    int on;
    double static_v, coulomb_v, stribeck_velocity, smoothing_velocity;
} Friction;

/* FrictionCompensation.toward_at */
static inline double friction_toward(const Friction *f, double w, double direction, double smoothing)
{
    double speed = fabs(w);
    double drop = f->static_v - f->coulomb_v;
    double fall;
    if (f->stribeck_velocity > 0) {
        double r = speed / f->stribeck_velocity;
        fall = drop * ((1.0 < r) ? 1.0 : r); /* min(r, 1.0) */
    } else {
        fall = drop;
    }
    double s = direction / smoothing;
    s = s > 1.0 ? 1.0 : (s < -1.0 ? -1.0 : s);
    return (f->static_v - fall) * s;
}

/* FrictionCompensation.voltage_at: the curve at w in the direction of w */
static inline double friction_at(const Friction *f, double w)
{
    return friction_toward(f, w, w, f->smoothing_velocity);
}

static int load_friction(PyObject *o, Friction *f)
{
    if (o == Py_None) {
        f->on = 0;
        return 0;
    }
    f->on = 1;
    return PyArg_ParseTuple(o, "dddd", &f->static_v, &f->coulomb_v, &f->stribeck_velocity,
                            &f->smoothing_velocity) ? 0 : -1;
}

/* the data of a contiguous float64 (or bool) array of n elements the kernel writes into */
static double *array_data(PyObject *o, int n, int type)
{
    if (!PyArray_Check(o) || PyArray_TYPE((PyArrayObject *)o) != type ||
        PyArray_SIZE((PyArrayObject *)o) != n || !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)o) ||
        !PyArray_ISWRITEABLE((PyArrayObject *)o)) {
        PyErr_Format(PyExc_ValueError, "the compiled core needs a writeable contiguous array of %d elements", n);
        return NULL;
    }
    return (double *)PyArray_DATA((PyArrayObject *)o);
}

static int parse_floats(PyObject *t, double *out, int n)
{
    PyObject *fast = PySequence_Fast(t, "coefficients must be a sequence");
    if (!fast)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        Py_DECREF(fast);
        PyErr_Format(PyExc_ValueError, "expected %d coefficients", n);
        return -1;
    }
    for (int i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

/* ================================================================== observers */
#define OBS_DERIVATIVE 0
#define OBS_FIXED_GAIN 1

typedef struct {
    PyObject_HEAD
    PyObject *owner, *output, *arrays; /* the Python observer, its ObserverOutput, the arrays kept alive */
    int kind;
    /* derivative */
    double ts, a[4], b[2], c[2], d, z[4];
    double *pos, *vel;
    /* fixed gain */
    double phi[2][4], g0[2][2], g1[2][2], m[2][2], dead_zone, stiction_velocity;
    double mb[2][2], band_velocity; /* the Kalman band gain (KalmanObserver band_gain); 0 = off */
    int fractional, n, size, ptr;
    Friction fr;
    double *ring_a, *ring_b;
    double *x, *inn;
} ObserverCore;

KERNEL_REFERENCES(ObserverCore, &self->owner, &self->output, &self->arrays)

static void ObserverCore_dealloc(ObserverCore *self)
{
    PyMem_Free(self->ring_a);
    PyMem_Free(self->ring_b);
    kernel_dealloc((PyObject *)self);
}

/* ObserverCore(owner, output, "derivative", (ts, a4, b2, c2, d), (pos, vel, innovation))
 * ObserverCore(owner, output, "fixed_gain", (phi_a4, phi_b4, g0_a2, g0_b2, g1_a2, g1_b2,
 *              fractional, m_a2, m_b2, dead_zone, stiction_velocity, friction|None, n_delay,
 *              band_m_a2, band_m_b2, band_velocity),
 *              (x4, innovation)) */
static int ObserverCore_init(ObserverCore *self, PyObject *args, PyObject *kwds)
{
    PyObject *owner, *output, *coef, *arrays;
    const char *kind;
    if (!PyArg_ParseTuple(args, "OOsOO!", &owner, &output, &kind, &coef, &PyTuple_Type, &arrays))
        return -1;
    if (strcmp(kind, "derivative") == 0) {
        PyObject *a, *b, *c;
        self->kind = OBS_DERIVATIVE;
        if (!PyArg_ParseTuple(coef, "dOOOd", &self->ts, &a, &b, &c, &self->d))
            return -1;
        if (parse_floats(a, self->a, 4) || parse_floats(b, self->b, 2) || parse_floats(c, self->c, 2))
            return -1;
        if (PyTuple_GET_SIZE(arrays) != 3) {
            PyErr_SetString(PyExc_ValueError, "derivative: (pos, vel, innovation)");
            return -1;
        }
        if (!(self->pos = array_data(PyTuple_GET_ITEM(arrays, 0), 2, NPY_DOUBLE)) ||
            !(self->vel = array_data(PyTuple_GET_ITEM(arrays, 1), 2, NPY_DOUBLE)) ||
            !(self->inn = array_data(PyTuple_GET_ITEM(arrays, 2), 2, NPY_DOUBLE)))
            return -1;
    } else if (strcmp(kind, "fixed_gain") == 0) {
        PyObject *pa, *pb, *g0a, *g0b, *g1a, *g1b, *ma, *mb, *fr, *mba, *mbb;
        int fractional;
        self->kind = OBS_FIXED_GAIN;
        if (!PyArg_ParseTuple(coef, "OOOOOOpOOddOiOOd", &pa, &pb, &g0a, &g0b, &g1a, &g1b, &fractional, &ma, &mb,
                              &self->dead_zone, &self->stiction_velocity, &fr, &self->n, &mba, &mbb,
                              &self->band_velocity))
            return -1;
        if (parse_floats(mba, self->mb[0], 2) || parse_floats(mbb, self->mb[1], 2))
            return -1;
        if (parse_floats(pa, self->phi[0], 4) || parse_floats(pb, self->phi[1], 4) ||
            parse_floats(g0a, self->g0[0], 2) || parse_floats(g0b, self->g0[1], 2) ||
            parse_floats(g1a, self->g1[0], 2) || parse_floats(g1b, self->g1[1], 2) ||
            parse_floats(ma, self->m[0], 2) || parse_floats(mb, self->m[1], 2) || load_friction(fr, &self->fr))
            return -1;
        self->fractional = fractional;
        if (self->n < 0 || self->n > 100000) {
            PyErr_SetString(PyExc_ValueError, "bad delay");
            return -1;
        }
        self->size = self->n + 2;
        PyMem_Free(self->ring_a);
        PyMem_Free(self->ring_b);
        self->ring_a = PyMem_Calloc(self->size, sizeof(double));
        self->ring_b = PyMem_Calloc(self->size, sizeof(double));
        if (!self->ring_a || !self->ring_b) {
            PyErr_NoMemory();
            return -1;
        }
        self->ptr = 0;
        if (PyTuple_GET_SIZE(arrays) != 2) {
            PyErr_SetString(PyExc_ValueError, "fixed_gain: (x, innovation)");
            return -1;
        }
        if (!(self->x = array_data(PyTuple_GET_ITEM(arrays, 0), 4, NPY_DOUBLE)) ||
            !(self->inn = array_data(PyTuple_GET_ITEM(arrays, 1), 2, NPY_DOUBLE)))
            return -1;
    } else {
        PyErr_Format(PyExc_ValueError, "unknown observer kind %s", kind);
        return -1;
    }
    Py_INCREF(owner);
    Py_XSETREF(self->owner, owner);
    Py_INCREF(output);
    Py_XSETREF(self->output, output);
    Py_INCREF(arrays);
    Py_XSETREF(self->arrays, arrays);
    return 0;
}

/* set_state(z4) for the derivative; set_state(ring_a, ring_b, ptr) for the fixed gain */
static PyObject *ObserverCore_set_state(ObserverCore *self, PyObject *args)
{
    if (self->kind == OBS_DERIVATIVE) {
        PyObject *z;
        if (!PyArg_ParseTuple(args, "O", &z) || parse_floats(z, self->z, 4))
            return NULL;
        Py_RETURN_NONE;
    }
    PyObject *a, *b;
    int ptr;
    if (!PyArg_ParseTuple(args, "OOi", &a, &b, &ptr))
        return NULL;
    if (ptr < 0 || ptr >= self->size) {
        PyErr_SetString(PyExc_ValueError, "bad ring pointer");
        return NULL;
    }
    if (parse_floats(a, self->ring_a, self->size) || parse_floats(b, self->ring_b, self->size))
        return NULL;
    self->ptr = ptr;
    Py_RETURN_NONE;
}

static PyObject *float_list(const double *v, int n)
{
    PyObject *l = PyList_New(n);
    if (!l)
        return NULL;
    for (int i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (!f) {
            Py_DECREF(l);
            return NULL;
        }
        PyList_SET_ITEM(l, i, f);
    }
    return l;
}

static PyObject *ObserverCore_get_state(ObserverCore *self, PyObject *unused)
{
    if (self->kind == OBS_DERIVATIVE)
        return float_list(self->z, 4);
    PyObject *a = float_list(self->ring_a, self->size);
    PyObject *b = a ? float_list(self->ring_b, self->size) : NULL;
    if (!b) {
        Py_XDECREF(a);
        return NULL;
    }
    return Py_BuildValue("(NNi)", a, b, self->ptr);
}

static int observer_inputs(ObserverCore *self, PyObject *y, PyObject *u, double *v)
{
    if (fast_pair_or_scalar(y, &v[0], &v[1]) && fast_pair_or_scalar(u, &v[2], &v[3]) &&
        isfinite(v[0] + v[1] + v[2] + v[3]))
        return 0;
    PyObject *r = PyObject_CallMethod(self->owner, "_load_inputs", "OO", y, u);
    if (!r)
        return -1;
    int ok = PyArg_ParseTuple(r, "dddd", &v[0], &v[1], &v[2], &v[3]);
    Py_DECREF(r);
    return ok ? 0 : -1;
}

/* _ModelBased._inputs */
static inline void model_inputs(ObserverCore *self, double om0, double om1, double *a0, double *b0, double *a1,
                                double *b1)
{
    int size = self->size;
    int i0 = ((self->ptr - self->n) % size + size) % size;
    int i1 = ((i0 - 1) % size + size) % size;
    *a0 = self->ring_a[i0];
    *b0 = self->ring_b[i0];
    *a1 = self->ring_a[i1];
    *b1 = self->ring_b[i1];
    double dz = self->dead_zone;
    if (dz <= 0.0)
        return;
    double vs = self->stiction_velocity;
    if (self->fr.on) {
        if (fabs(om0) <= vs && fabs(*a0) <= dz) {
            *a0 = *a1 = 0.0;
        } else {
            double f = friction_at(&self->fr, om0);
            *a0 -= f;
            *a1 -= f;
        }
        if (fabs(om1) <= vs && fabs(*b0) <= dz) {
            *b0 = *b1 = 0.0;
        } else {
            double f = friction_at(&self->fr, om1);
            *b0 -= f;
            *b1 -= f;
        }
        return;
    }
    if (fabs(om0) <= vs) {
        if (fabs(*a0) <= dz)
            *a0 = 0.0;
        if (fabs(*a1) <= dz)
            *a1 = 0.0;
    }
    if (fabs(om1) <= vs) {
        if (fabs(*b0) <= dz)
            *b0 = 0.0;
        if (fabs(*b1) <= dz)
            *b1 = 0.0;
    }
}

static PyObject *ObserverCore_update(ObserverCore *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "update() takes (measured_position, applied_voltage)");
        return NULL;
    }
    double in[4];
    if (observer_inputs(self, args[0], args[1], in) < 0)
        return NULL;
    double y0 = in[0], y1 = in[1], ua = in[2], ub = in[3];
    if (self->kind == OBS_DERIVATIVE) {
        double *pos = self->pos, *vel = self->vel, *inn = self->inn;
        double p0 = pos[0], p1 = pos[1], w0 = vel[0], w1 = vel[1], ts = self->ts;
        inn[0] = y0 - (w0 * ts + p0);
        inn[1] = y1 - (w1 * ts + p1);
        double za0 = self->z[0], zb0 = self->z[1], za1 = self->z[2], zb1 = self->z[3];
        const double *a = self->a, *b = self->b, *c = self->c;
        double d = self->d;
        vel[0] = (c[0] * za0 + c[1] * za1) + d * y0;
        vel[1] = (c[0] * zb0 + c[1] * zb1) + d * y1;
        self->z[0] = b[0] * y0 + (a[0] * za0 + a[1] * za1);
        self->z[1] = b[0] * y1 + (a[0] * zb0 + a[1] * zb1);
        self->z[2] = b[1] * y0 + (a[2] * za0 + a[3] * za1);
        self->z[3] = b[1] * y1 + (a[2] * zb0 + a[3] * zb1);
        pos[0] = y0;
        pos[1] = y1;
    } else {
        double *x = self->x;
        double th0 = x[0], th1 = x[1], om0 = x[2], om1 = x[3];
        double a0, b0, a1, b1;
        model_inputs(self, om0, om1, &a0, &b0, &a1, &b1);
        const double *p = self->phi[0], *q = self->phi[1];
        const double *g = self->g0[0], *h = self->g0[1];
        double pth0 = p[0] * th0 + p[1] * om0 + g[0] * a0;
        double pom0 = p[2] * th0 + p[3] * om0 + g[1] * a0;
        double pth1 = q[0] * th1 + q[1] * om1 + h[0] * b0;
        double pom1 = q[2] * th1 + q[3] * om1 + h[1] * b0;
        if (self->fractional) {
            const double *g1 = self->g1[0], *h1 = self->g1[1];
            pth0 += g1[0] * a1;
            pom0 += g1[1] * a1;
            pth1 += h1[0] * b1;
            pom1 += h1[1] * b1;
        }
        double i0 = y0 - pth0, i1 = y1 - pth1;
        const double *ma = self->m[0], *mb = self->m[1];
        double bv = self->band_velocity;
        if (bv > 0.0) {
            if (fabs(om0) < bv)
                ma = self->mb[0];
            if (fabs(om1) < bv)
                mb = self->mb[1];
        }
        x[0] = pth0 + ma[0] * i0;
        x[1] = pth1 + mb[0] * i1;
        x[2] = pom0 + ma[1] * i0;
        x[3] = pom1 + mb[1] * i1;
        self->inn[0] = i0;
        self->inn[1] = i1;
        int ptr = self->ptr = (self->ptr + 1) % self->size;
        self->ring_a[ptr] = ua;
        self->ring_b[ptr] = ub;
    }
    Py_INCREF(self->output);
    return self->output;
}

static PyMethodDef ObserverCore_methods[] = {
    {"update", (PyCFunction)(void (*)(void))ObserverCore_update, METH_FASTCALL, "Observer.update"},
    {"set_state", (PyCFunction)ObserverCore_set_state, METH_VARARGS, "load the state"},
    {"get_state", (PyCFunction)ObserverCore_get_state, METH_NOARGS, "the state"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject ObserverCoreType = KERNEL_TYPE(ObserverCore, "pantograph_control._ccore.ObserverCore",
    "Per-tick kernel of an observer (see the C file's header).");

/* ================================================================== controllers */
#define LAW_P 0
#define LAW_PV 1
#define LAW_SF 2
#define AW_CONDITIONAL 0
#define AW_BACK 1
#define AW_NONE 2

typedef struct {
    PyObject_HEAD
    PyObject *owner, *out_obj, *arrays;
    int law;
    /* _Base */
    double ts, gk[2], tau[2], lead[2], dead_zone, dz_thr, decay, lim, track_smoothing;
    int feedforward;
    Friction fr;
    double *err, *uns, *out, *fv, *integ;
    npy_bool *sat;
    /* laws */
    double kp[2], kv[2], k1[2], k2[2], ki[2], kb, db, ref_jump, dbt;
    int integral_mode, aw;
    /* state */
    int has_pending, offset_on, has_prev;
    double pend[2], off0, off1, prev[4], xi[2];
} ControllerCore;

KERNEL_REFERENCES(ControllerCore, &self->owner, &self->out_obj, &self->arrays)

static void ControllerCore_dealloc(ControllerCore *self)
{
    kernel_dealloc((PyObject *)self);
}

/* ControllerCore(owner, law, base, law_coefficients, (error, unsaturated, saturated, out,
 *                friction_voltage, integrator|None))
 * base = (ts, gk2, tau2, lead2, feedforward, friction|None, dead_zone, dead_zone_threshold, decay,
 *         voltage_limit, tracking_direction_smoothing); law "p": (kp2); "pv": (kp2, kv2); "sf": (k1_2, k2_2, ki2, integral_mode,
 *         anti_windup, back_calculation_gain, integrator_deadband, reference_jump,
 *         integrator_deadband_tracking) */
static int ControllerCore_init(ControllerCore *self, PyObject *args, PyObject *kwds)
{
    PyObject *owner, *base, *lawc, *arrays, *gk, *tau, *lead, *fr;
    const char *law;
    int ff;
    if (!PyArg_ParseTuple(args, "OsOOO!", &owner, &law, &base, &lawc, &PyTuple_Type, &arrays))
        return -1;
    if (!PyArg_ParseTuple(base, "dOOOpOddddd", &self->ts, &gk, &tau, &lead, &ff, &fr, &self->dead_zone,
                          &self->dz_thr, &self->decay, &self->lim, &self->track_smoothing))
        return -1;
    if (parse_floats(gk, self->gk, 2) || parse_floats(tau, self->tau, 2) || parse_floats(lead, self->lead, 2) ||
        load_friction(fr, &self->fr))
        return -1;
    self->feedforward = ff;
    if (strcmp(law, "p") == 0) {
        PyObject *kp;
        self->law = LAW_P;
        if (!PyArg_ParseTuple(lawc, "O", &kp) || parse_floats(kp, self->kp, 2))
            return -1;
    } else if (strcmp(law, "pv") == 0) {
        PyObject *kp, *kv;
        self->law = LAW_PV;
        if (!PyArg_ParseTuple(lawc, "OO", &kp, &kv) || parse_floats(kp, self->kp, 2) || parse_floats(kv, self->kv, 2))
            return -1;
    } else if (strcmp(law, "sf") == 0) {
        PyObject *k1, *k2, *ki;
        int integral;
        self->law = LAW_SF;
        if (!PyArg_ParseTuple(lawc, "OOOpidddd", &k1, &k2, &ki, &integral, &self->aw, &self->kb, &self->db,
                              &self->ref_jump, &self->dbt) ||
            parse_floats(k1, self->k1, 2) || parse_floats(k2, self->k2, 2) || parse_floats(ki, self->ki, 2))
            return -1;
        self->integral_mode = integral;
    } else {
        PyErr_Format(PyExc_ValueError, "unknown law %s", law);
        return -1;
    }
    if (PyTuple_GET_SIZE(arrays) != 6) {
        PyErr_SetString(PyExc_ValueError, "arrays: (error, unsaturated, saturated, out, friction_voltage, integrator)");
        return -1;
    }
    if (!(self->err = array_data(PyTuple_GET_ITEM(arrays, 0), 2, NPY_DOUBLE)) ||
        !(self->uns = array_data(PyTuple_GET_ITEM(arrays, 1), 2, NPY_DOUBLE)) ||
        !(self->sat = (npy_bool *)array_data(PyTuple_GET_ITEM(arrays, 2), 2, NPY_BOOL)) ||
        !(self->out = array_data(PyTuple_GET_ITEM(arrays, 3), 2, NPY_DOUBLE)) ||
        !(self->fv = array_data(PyTuple_GET_ITEM(arrays, 4), 2, NPY_DOUBLE)))
        return -1;
    if (self->law == LAW_SF) {
        if (!(self->integ = array_data(PyTuple_GET_ITEM(arrays, 5), 2, NPY_DOUBLE)))
            return -1;
    } else {
        self->integ = NULL;
    }
    Py_INCREF(owner);
    Py_XSETREF(self->owner, owner);
    Py_INCREF(PyTuple_GET_ITEM(arrays, 3));
    Py_XSETREF(self->out_obj, PyTuple_GET_ITEM(arrays, 3));
    Py_INCREF(arrays);
    Py_XSETREF(self->arrays, arrays);
    return 0;
}

/* set_state(pending|None, off0, off1, offset_on, reference_prev|None) */
static PyObject *ControllerCore_set_state(ControllerCore *self, PyObject *args)
{
    PyObject *pend, *prev;
    double off0, off1;
    int on;
    if (!PyArg_ParseTuple(args, "OddpO", &pend, &off0, &off1, &on, &prev))
        return NULL;
    double p[2] = {0.0, 0.0}, r[4] = {0.0, 0.0, 0.0, 0.0};
    if (pend != Py_None && parse_floats(pend, p, 2))
        return NULL;
    if (prev != Py_None && parse_floats(prev, r, 4))
        return NULL;
    self->has_pending = pend != Py_None;
    memcpy(self->pend, p, sizeof p);
    self->off0 = off0;
    self->off1 = off1;
    self->offset_on = on;
    self->has_prev = prev != Py_None;
    memcpy(self->prev, r, sizeof r);
    Py_RETURN_NONE;
}

static PyObject *ControllerCore_get_state(ControllerCore *self, PyObject *unused)
{
    PyObject *pend = self->has_pending ? Py_BuildValue("(dd)", self->pend[0], self->pend[1]) : Py_NewRef(Py_None);
    if (!pend)
        return NULL;
    PyObject *prev = self->has_prev ? Py_BuildValue("(dddd)", self->prev[0], self->prev[1], self->prev[2],
                                                    self->prev[3])
                                    : Py_NewRef(Py_None);
    if (!prev) {
        Py_DECREF(pend);
        return NULL;
    }
    return Py_BuildValue("(NddON)", pend, self->off0, self->off1, self->offset_on ? Py_True : Py_False, prev);
}

static PyObject *compute_reference(ControllerCore *self, PyObject *const *args, Py_ssize_t nargs)
{
    PyObject *name = PyUnicode_FromString("_compute_reference");
    if (!name)
        return NULL;
    PyObject *stack[8];
    if (nargs > 7) {
        Py_DECREF(name);
        PyErr_SetString(PyExc_TypeError, "compute() takes 5 or 7 arguments");
        return NULL;
    }
    stack[0] = self->owner;
    for (Py_ssize_t i = 0; i < nargs; i++)
        stack[i + 1] = args[i];
    PyObject *r = PyObject_VectorcallMethod(name, stack, (size_t)(nargs + 1), NULL);
    Py_DECREF(name);
    return r;
}

static PyObject *ControllerCore_compute(ControllerCore *self, PyObject *const *args, Py_ssize_t nargs)
{
    double in[14];
    int fast = nargs == 5 || nargs == 7;
    for (int i = 0; fast && i < nargs; i++)
        fast = fast_pair_or_scalar(args[i], &in[2 * i], &in[2 * i + 1]);
    if (fast) {
        double total = 0.0; /* (a finite sum proves every value finite, as in the reference) */
        for (int i = 0; i < 2 * nargs; i++)
            total += in[i];
        fast = isfinite(total);
    }
    if (!fast) /* the reference does it all (state handed over and back), raising its errors */
        return compute_reference(self, args, nargs);
    double r0 = in[0], r1 = in[1], rv0 = in[2], rv1 = in[3], ra0 = in[4], ra1 = in[5];
    double y0 = in[6], y1 = in[7], v0 = in[8], v1 = in[9];
    /* the reference when this command acts (t + lead): velocity w, acceleration b, d = w - rv */
    double w0, w1, b0, b1, d0, d1;
    if (nargs == 7) {
        w0 = in[10];
        w1 = in[11];
        b0 = in[12];
        b1 = in[13];
        d0 = w0 - rv0;
        d1 = w1 - rv1;
    } else {
        d0 = ra0 * self->lead[0];
        d1 = ra1 * self->lead[1];
        w0 = rv0 + d0;
        w1 = rv1 + d1;
        b0 = ra0;
        b1 = ra1;
    }
    double *xi = self->xi;
    /* StateFeedbackController.compute: _absorb_reference_jump */
    if (self->law == LAW_SF && !self->integral_mode && self->ref_jump > 0.0) {
        int had = self->has_prev;
        double p0 = self->prev[0], p1 = self->prev[1], p2 = self->prev[2], p3 = self->prev[3];
        self->prev[0] = r0;
        self->prev[1] = r1;
        self->prev[2] = rv0;
        self->prev[3] = rv1;
        self->has_prev = 1;
        if (had) {
            double ts = self->ts, thr = self->ref_jump;
            double d0 = r0 - (p0 + ts * p2);
            double d1 = r1 - (p1 + ts * p3);
            if (fabs(d0) > thr)
                self->integ[0] += self->k1[0] * d0 / self->ki[0];
            if (fabs(d1) > thr)
                self->integ[1] += self->k1[1] * d1 / self->ki[1];
        }
    }
    /* _Base.compute */
    double e0 = r0 - y0;
    double e1 = r1 - y1;
    double u0, u1;
    if (self->law == LAW_P) {
        u0 = self->kp[0] * e0;
        u1 = self->kp[1] * e1;
    } else if (self->law == LAW_PV) {
        const double *kp = self->kp, *kv = self->kv;
        if (self->feedforward) {
            u0 = kp[0] * e0 + (rv0 - v0) * kv[0];
            u1 = kp[1] * e1 + (rv1 - v1) * kv[1];
        } else {
            u0 = kp[0] * e0 + (-v0) * kv[0];
            u1 = kp[1] * e1 + (-v1) * kv[1];
        }
    } else {
        const double *k1 = self->k1, *k2 = self->k2, *ki = self->ki;
        xi[0] = self->integ[0];
        xi[1] = self->integ[1];
        if (self->integral_mode) {
            u0 = -(k1[0] * y0 + k2[0] * v0) - ki[0] * xi[0];
            u1 = -(k1[1] * y1 + k2[1] * v1) - ki[1] * xi[1];
        } else if (self->feedforward) {
            u0 = (k1[0] * e0 + (rv0 - v0) * k2[0]) - ki[0] * xi[0];
            u1 = (k1[1] * e1 + (rv1 - v1) * k2[1]) - ki[1] * xi[1];
        } else {
            u0 = (k1[0] * e0 + (-v0) * k2[0]) - ki[0] * xi[0];
            u1 = (k1[1] * e1 + (-v1) * k2[1]) - ki[1] * xi[1];
        }
    }
    if (self->feedforward) {
        const double *tau = self->tau, *gk = self->gk;
        u0 += (tau[0] * b0 + w0) / gk[0];
        u1 += (tau[1] * b1 + w1) / gk[1];
        if (self->fr.on) {
            double q0 = v0 + d0;
            double q1 = v1 + d1;
            double sm = self->track_smoothing;
            double f0 = w0 == 0.0 ? friction_at(&self->fr, q0) : friction_toward(&self->fr, q0, w0, sm);
            double f1 = w1 == 0.0 ? friction_at(&self->fr, q1) : friction_toward(&self->fr, q1, w1, sm);
            self->fv[0] = f0;
            self->fv[1] = f1;
            u0 += f0;
            u1 += f1;
        }
    }
    double dz = self->dead_zone;
    if (self->has_pending) {
        double t0 = self->pend[0], t1 = self->pend[1];
        self->has_pending = 0;
        double c0 = 0.0, c1 = 0.0;
        if (dz > 0.0) {
            double thr = self->dz_thr;
            if (fabs(e0) > thr && fabs(t0) >= dz)
                c0 = t0 > 0.0 ? dz : -dz;
            if (fabs(e1) > thr && fabs(t1) >= dz)
                c1 = t1 > 0.0 ? dz : -dz;
        }
        double g0 = t0 - c0, g1 = t1 - c1;
        if (self->law == LAW_SF) { /* StateFeedbackController._bumpless */
            xi[0] += (u0 - g0) / self->ki[0];
            xi[1] += (u1 - g1) / self->ki[1];
            self->off0 = self->off1 = 0.0;
            u0 = g0;
            u1 = g1;
        } else if (self->decay > 0.0) { /* _Base._bumpless */
            self->off0 = g0 - u0;
            self->off1 = g1 - u1;
        } else {
            self->off0 = self->off1 = 0.0;
        }
        u0 = (u0 + self->off0) + c0;
        u1 = (u1 + self->off1) + c1;
        self->offset_on = self->off0 != 0.0 || self->off1 != 0.0;
    } else {
        if (self->offset_on) {
            u0 += self->off0;
            u1 += self->off1;
        }
        if (dz > 0.0) {
            double thr = self->dz_thr;
            if (fabs(e0) > thr) {
                if (u0 > 0.0)
                    u0 += dz;
                else if (u0 < 0.0)
                    u0 -= dz;
            }
            if (fabs(e1) > thr) {
                if (u1 > 0.0)
                    u1 += dz;
                else if (u1 < 0.0)
                    u1 -= dz;
            }
        }
    }
    if (self->offset_on) {
        double decay = self->decay;
        self->off0 *= decay;
        self->off1 *= decay;
        if (fabs(self->off0) + fabs(self->off1) < 1e-12) {
            self->off0 = self->off1 = 0.0;
            self->offset_on = 0;
        }
    }
    double lim = self->lim;
    int s0 = fabs(u0) > lim, s1 = fabs(u1) > lim;
    double us0 = u0 > lim ? lim : (u0 < -lim ? -lim : u0);
    double us1 = u1 > lim ? lim : (u1 < -lim ? -lim : u1);
    self->err[0] = e0;
    self->err[1] = e1;
    self->uns[0] = u0;
    self->uns[1] = u1;
    self->sat[0] = (npy_bool)s0;
    self->sat[1] = (npy_bool)s1;
    self->out[0] = us0;
    self->out[1] = us1;
    if (self->law == LAW_SF) { /* StateFeedbackController._post */
        double db = self->db, dbt = self->dbt, ts = self->ts, x0, x1;
        const double *ki = self->ki;
        if (db > 0.0 || dbt > 0.0) { /* the set point's deadband, or the one while the reference moves */
            int m0 = rv0 != 0.0 || ra0 != 0.0, m1 = rv1 != 0.0 || ra1 != 0.0;
            if (fabs(e0) < (m0 ? dbt : db))
                e0 = 0.0;
            if (fabs(e1) < (m1 ? dbt : db))
                e1 = 0.0;
        }
        if (self->aw == AW_CONDITIONAL) {
            if (s0 && ((-ki[0]) * e0) * u0 > 0.0)
                e0 = 0.0;
            if (s1 && ((-ki[1]) * e1) * u1 > 0.0)
                e1 = 0.0;
            x0 = xi[0] + e0 * ts;
            x1 = xi[1] + e1 * ts;
        } else if (self->aw == AW_BACK) {
            double kb = self->kb;
            x0 = xi[0] + (e0 - ((us0 - u0) * kb) / ki[0]) * ts;
            x1 = xi[1] + (e1 - ((us1 - u1) * kb) / ki[1]) * ts;
        } else {
            x0 = xi[0] + e0 * ts;
            x1 = xi[1] + e1 * ts;
        }
        self->integ[0] = x0;
        self->integ[1] = x1;
    }
    Py_INCREF(self->out_obj);
    return self->out_obj;
}

static PyMethodDef ControllerCore_methods[] = {
    {"compute", (PyCFunction)(void (*)(void))ControllerCore_compute, METH_FASTCALL, "Controller.compute"},
    {"set_state", (PyCFunction)ControllerCore_set_state, METH_VARARGS, "load the state"},
    {"get_state", (PyCFunction)ControllerCore_get_state, METH_NOARGS, "the state"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject ControllerCoreType = KERNEL_TYPE(ControllerCore, "pantograph_control._ccore.ControllerCore",
    "Per-tick kernel of a linear controller (see the C file's header).");

KERNEL_MODULE(_ccore, "Compiled per-tick kernels of the observers and linear controllers.",
              &ObserverCoreType, &ControllerCoreType)
