/* Compiled per-tick kernel of pantograph_sim.plant.PantographPlant.
 *
 * Why hand-written C (CPython C API, METH_FASTCALL) and not CasADi code generation or Cython:
 * the per-tick work is a handful of scalar recurrences with branches (friction modes, event
 * times in closed form, a delay ring, encoder rounding), not a symbolic expression graph, so
 * CasADi's generated code would not cover it; Cython is not in requirements.lock and would add a
 * build dependency on CI. The cost to remove is Python's interpretation and numpy's dispatch on
 * 2-vectors, which one C file removes with nothing but gcc and the Python headers (and
 * numpy's, which requirements.lock installs).
 *
 * One model, written once: every coefficient (motor constants, friction curve parameters, the
 * delay split into sub-steps, the exact ZOH coefficients phi1/phi2 of the fixed-tau branch, the
 * encoder resolution, ...) is computed by the Python model (plant.py, motor.py) and handed over
 * by PantographPlant._core_coefficients(); there is no physics constant in this file. The code
 * below evaluates motor.advance / PantographPlant.step / measure with the same floating-point
 * operations in the same order (no FMA contraction: built with -ffp-contract=off), so it agrees
 * with the Python reference bit for bit (pantograph_sim/test/test_compiled_plant.py and
 * tests/test_compiled_core.py check it). The Python code stays the reference; this kernel is
 * used when it is built (PANTOGRAPH_PURE_PYTHON_CORE=1 or compiled=False selects the reference).
 *
 * What is not here: anything that is not per tick, and rare per-tick branches, call back into
 * the Python object that owns the kernel: parsing an unusual voltage argument (and raising its
 * error), the sub-step schedule of a step in which an input disturbance switches on, and drawing
 * a new block of measurement noise (once per 1024 steps).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <pantograph_common/fast_pair.h>
#include <pantograph_common/kernel_type.h>

#define STUCK 0
#define BAND 1
#define FAST 2
#define MAX_EVENTS 12
#define MAX_SUB 8
#define MAX_SINES 16
#define NOISE_BLOCK 1024

typedef struct {
    double k_pos, k_neg, v_static, v_kinetic, w_s, slope, tau0;
} Motor;

typedef struct {
    double s0, h;
    int old_a, old_b;
    int has_fa, has_fb;
    double fa1, fa2, fb1, fb2;
} Sub;

typedef struct {
    double freq, aa, ab, pa, pb;
} Sine;

typedef struct {
    PyObject_HEAD
    PyObject *owner; /* the PantographPlant (callbacks) */
    /* coefficients */
    double dt, lim_a, lim_b, coupling, tau_r, inv_lim2, res;
    int ma, mb, cfg_tau, quantise;
    Motor ca, cb;
    Sub base[MAX_SUB];
    int n_base;
    /* state */
    double tha, wa, thb, wb, off_a, off_b;
    int mode_a, sg_a, mode_b, sg_b;
    long long k;
    double *hist_a, *hist_b; /* rings of ma + 2 / mb + 2, newest at ptr */
    int ptr_a, ptr_b;
    /* disturbance */
    int dist_has_input;
    double dist_t0, in_step_time, in_step_a, in_step_b, noise_std;
    Sine in_s[MAX_SINES], out_s[MAX_SINES], meas_s[MAX_SINES];
    int n_in, n_out, n_meas;
    /* noise */
    long long noise_j;
    double noise[2 * NOISE_BLOCK];
} PlantCore;

/* ------------------------------------------------------------------ motor.py, line by line */
static inline void phi12(double a, double t, double *p1, double *p2)
{
    double x = a * t;
    if (-1e-3 < x && x < 1e-3) {
        *p1 = t * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x / 24.0)));
        *p2 = t * t * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x / 120.0)));
        return;
    }
    double em1 = expm1(x);
    *p1 = em1 / a;
    *p2 = (em1 - x) / (a * a);
}

static inline double time_to(double a, double z)
{
    double az = a * z;
    if (-1e-12 < az && az < 1e-12)
        return z;
    if (az <= -1.0)
        return INFINITY;
    return log1p(az) / a;
}

static void advance(double *theta_p, double *omega_p, int *mode_p, int *sgn_p, double v, double h,
                    const Motor *c, double tau, int has_fast, double fp1, double fp2)
{
    double theta = *theta_p, omega = *omega_p;
    int mode = *mode_p, sgn = *sgn_p;
    double ke = v >= 0.0 ? c->k_pos : c->k_neg;
    double ws = c->w_s, vs = c->v_static;
    double t_left = h;
    double a, d0, target, p1, p2;
    for (int it = 0; it < MAX_EVENTS; it++) {
        if (mode == STUCK) {
            if (-vs <= v && v <= vs) {
                *theta_p = theta; *omega_p = 0.0; *mode_p = STUCK; *sgn_p = 0;
                return;
            }
            sgn = v > 0.0 ? 1 : -1;
            omega = 0.0;
            mode = ws > 0.0 ? BAND : FAST;
            continue;
        }
        if (mode == FAST) {
            a = -1.0 / tau;
            d0 = (ke * (v - sgn * c->v_kinetic) - omega) / tau;
            if (has_fast && t_left == h) {
                p1 = fp1; p2 = fp2;
            } else {
                phi12(a, t_left, &p1, &p2);
            }
            double w1 = omega + d0 * p1;
            if (sgn * w1 >= ws || d0 == 0.0) {
                *theta_p = theta + omega * t_left + d0 * p2; *omega_p = w1; *mode_p = FAST; *sgn_p = sgn;
                return;
            }
            target = sgn * ws;
        } else { /* BAND */
            a = (ke * c->slope - 1.0) / tau;
            d0 = (ke * (v - sgn * vs) + ke * c->slope * omega - omega) / tau;
            if (d0 == 0.0) {
                *theta_p = theta + omega * t_left; *omega_p = omega; *mode_p = BAND; *sgn_p = sgn;
                return;
            }
            target = sgn * d0 > 0.0 ? sgn * ws : 0.0;
        }
        double t_ev = time_to(a, (target - omega) / d0);
        if (t_ev >= t_left) {
            phi12(a, t_left, &p1, &p2);
            *theta_p = theta + omega * t_left + d0 * p2; *omega_p = omega + d0 * p1;
            *mode_p = mode; *sgn_p = sgn;
            return;
        }
        phi12(a, t_ev, &p1, &p2);
        theta += omega * t_ev + d0 * p2;
        omega = target;
        t_left -= t_ev;
        if (target != 0.0) {
            mode = mode == BAND ? FAST : BAND;
            continue;
        }
        if (-vs <= v && v <= vs) {
            *theta_p = theta; *omega_p = 0.0; *mode_p = STUCK; *sgn_p = 0;
            return;
        }
        sgn = v > 0.0 ? 1 : -1;
        mode = ws > 0.0 ? BAND : FAST;
    }
    *theta_p = theta + omega * t_left; *omega_p = omega; *mode_p = mode; *sgn_p = sgn;
}

static inline void sum_sines(const Sine *s, int n, double t, double *a, double *b)
{
    double sa = 0.0, sb = 0.0;
    for (int i = 0; i < n; i++) {
        double w = s[i].freq * t;
        double va = s[i].aa * sin(w + s[i].pa), vb = s[i].ab * sin(w + s[i].pb);
        sa += va;
        sb += vb;
    }
    *a = sa;
    *b = sb;
}

/* ------------------------------------------------------------------ parsing helpers */
static int as_double(PyObject *o, double *v)
{
    *v = PyFloat_AsDouble(o);
    return (*v == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int as_int(PyObject *o, int *v)
{
    long x = PyLong_AsLong(o);
    if (x == -1 && PyErr_Occurred())
        return -1;
    *v = (int)x;
    return 0;
}

/* each item of seq, a sequence of at most max items, through item(t, out, i), and their count
 * into *n: 0, or -1 with an exception set (not_seq if seq is not a sequence, too_many if it is
 * longer) */
static int load_items(PyObject *seq, Py_ssize_t max, const char *not_seq, const char *too_many,
                      int (*item)(PyObject *t, void *out, Py_ssize_t i), void *out, int *n)
{
    PyObject *fast = PySequence_Fast(seq, not_seq);
    if (!fast)
        return -1;
    Py_ssize_t m = PySequence_Fast_GET_SIZE(fast);
    if (m > max) {
        Py_DECREF(fast);
        PyErr_SetString(PyExc_ValueError, too_many);
        return -1;
    }
    for (Py_ssize_t i = 0; i < m; i++) {
        if (item(PySequence_Fast_GET_ITEM(fast, i), out, i) < 0) {
            Py_DECREF(fast);
            return -1;
        }
    }
    *n = (int)m;
    Py_DECREF(fast);
    return 0;
}

/* (freq, aa, ab, pa, pb) into ((Sine *)out)[i] */
static int sine_item(PyObject *t, void *out, Py_ssize_t i)
{
    Sine *s = (Sine *)out + i;
    return PyArg_ParseTuple(t, "ddddd", &s->freq, &s->aa, &s->ab, &s->pa, &s->pb) ? 0 : -1;
}

static int load_sines(PyObject *seq, Sine *out, int *n)
{
    return load_items(seq, MAX_SINES, "sines must be a sequence", "too many sinusoids for the compiled plant",
                      sine_item, out, n);
}

/* (s0, h, old_a, old_b, fca or None, fcb or None) into ((Sub *)out)[i] */
static int sub_item(PyObject *t, void *out, Py_ssize_t i)
{
    Sub *sub = (Sub *)out + i;
    PyObject *fca, *fcb;
    int oa, ob;
    if (!PyArg_ParseTuple(t, "ddppOO", &sub->s0, &sub->h, &oa, &ob, &fca, &fcb))
        return -1;
    sub->old_a = oa;
    sub->old_b = ob;
    sub->has_fa = fca != Py_None;
    sub->has_fb = fcb != Py_None;
    if (sub->has_fa && !PyArg_ParseTuple(fca, "dd", &sub->fa1, &sub->fa2))
        return -1;
    if (sub->has_fb && !PyArg_ParseTuple(fcb, "dd", &sub->fb1, &sub->fb2))
        return -1;
    return 0;
}

/* the schedule's tuples into subs */
static int load_schedule(PyObject *seq, Sub *subs, int *n)
{
    return load_items(seq, MAX_SUB, "schedule must be a sequence", "too many sub-steps for the compiled plant",
                      sub_item, subs, n);
}

static int load_motor(PyObject *t, Motor *m)
{
    return PyArg_ParseTuple(t, "ddddddd", &m->k_pos, &m->k_neg, &m->v_static, &m->v_kinetic, &m->w_s,
                            &m->slope, &m->tau0) ? 0 : -1;
}

/* ------------------------------------------------------------------ type */
KERNEL_REFERENCES(PlantCore, &self->owner)

static void PlantCore_dealloc(PlantCore *self)
{
    PyMem_Free(self->hist_a);
    PyMem_Free(self->hist_b);
    kernel_dealloc((PyObject *)self);
}

/* PlantCore(owner, coefficients): coefficients = (dt, lim_a, lim_b, coupling, cfg_tau, tau_r,
 * inv_lim2, res, quantise, ma, mb, motor_a (7), motor_b (7), base schedule) */
static int PlantCore_init(PlantCore *self, PyObject *args, PyObject *kwds)
{
    PyObject *owner, *mota, *motb, *sched;
    int cfg_tau, quantise;
    if (!PyArg_ParseTuple(args, "O(dddd" "pdddp" "iiOOO)", &owner, &self->dt, &self->lim_a, &self->lim_b,
                          &self->coupling, &cfg_tau, &self->tau_r, &self->inv_lim2, &self->res, &quantise,
                          &self->ma, &self->mb, &mota, &motb, &sched))
        return -1;
    self->cfg_tau = cfg_tau;
    self->quantise = quantise;
    if (self->ma < 0 || self->mb < 0 || self->ma > 100000 || self->mb > 100000) {
        PyErr_SetString(PyExc_ValueError, "bad delay split");
        return -1;
    }
    if (load_motor(mota, &self->ca) < 0 || load_motor(motb, &self->cb) < 0)
        return -1;
    if (load_schedule(sched, self->base, &self->n_base) < 0)
        return -1;
    PyMem_Free(self->hist_a);
    PyMem_Free(self->hist_b);
    self->hist_a = PyMem_Calloc(self->ma + 2, sizeof(double));
    self->hist_b = PyMem_Calloc(self->mb + 2, sizeof(double));
    if (!self->hist_a || !self->hist_b) {
        PyErr_NoMemory();
        return -1;
    }
    self->ptr_a = self->ptr_b = 0;
    self->noise_j = -1;
    Py_INCREF(owner);
    Py_XSETREF(self->owner, owner);
    return 0;
}

/* ring element -1 - i (i = 0: newest) */
#define RING(buf, size, ptr, i) ((buf)[(((ptr) - (i)) % (size) + (size)) % (size)])

/* set_state(tha, wa, mode_a, sg_a, thb, wb, mode_b, sg_b, k, off_a, off_b, hist_a, hist_b) */
static PyObject *PlantCore_set_state(PlantCore *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 13) {
        PyErr_SetString(PyExc_TypeError, "set_state takes 13 arguments");
        return NULL;
    }
    double v[2][2];
    int md[2][2];
    long long k;
    if (as_double(args[0], &v[0][0]) || as_double(args[1], &v[0][1]) || as_int(args[2], &md[0][0]) ||
        as_int(args[3], &md[0][1]) || as_double(args[4], &v[1][0]) || as_double(args[5], &v[1][1]) ||
        as_int(args[6], &md[1][0]) || as_int(args[7], &md[1][1]))
        return NULL;
    k = PyLong_AsLongLong(args[8]);
    if (k == -1 && PyErr_Occurred())
        return NULL;
    double oa, ob;
    if (as_double(args[9], &oa) || as_double(args[10], &ob))
        return NULL;
    for (int m = 0; m < 2; m++) {
        PyObject *seq = PySequence_Fast(args[11 + m], "history must be a sequence");
        if (!seq)
            return NULL;
        int size = (m == 0 ? self->ma : self->mb) + 2;
        if (PySequence_Fast_GET_SIZE(seq) != size) {
            Py_DECREF(seq);
            PyErr_SetString(PyExc_ValueError, "history of the wrong length");
            return NULL;
        }
        double *buf = m == 0 ? self->hist_a : self->hist_b;
        for (int i = 0; i < size; i++) { /* oldest first, newest last (a deque) */
            if (as_double(PySequence_Fast_GET_ITEM(seq, i), &buf[i])) {
                Py_DECREF(seq);
                return NULL;
            }
        }
        Py_DECREF(seq);
        if (m == 0)
            self->ptr_a = size - 1;
        else
            self->ptr_b = size - 1;
    }
    self->tha = v[0][0]; self->wa = v[0][1]; self->mode_a = md[0][0]; self->sg_a = md[0][1];
    self->thb = v[1][0]; self->wb = v[1][1]; self->mode_b = md[1][0]; self->sg_b = md[1][1];
    self->k = k;
    self->off_a = oa;
    self->off_b = ob;
    self->noise_j = -1;
    Py_RETURN_NONE;
}

static PyObject *ring_list(const double *buf, int size, int ptr)
{
    PyObject *l = PyList_New(size);
    if (!l)
        return NULL;
    for (int i = 0; i < size; i++) { /* oldest first */
        PyObject *f = PyFloat_FromDouble(RING(buf, size, ptr, size - 1 - i));
        if (!f) {
            Py_DECREF(l);
            return NULL;
        }
        PyList_SET_ITEM(l, i, f);
    }
    return l;
}

static PyObject *PlantCore_get_state(PlantCore *self, PyObject *unused)
{
    PyObject *ha = ring_list(self->hist_a, self->ma + 2, self->ptr_a);
    PyObject *hb = ha ? ring_list(self->hist_b, self->mb + 2, self->ptr_b) : NULL;
    if (!hb) {
        Py_XDECREF(ha);
        return NULL;
    }
    return Py_BuildValue("(ddiiddiiLddNN)", self->tha, self->wa, self->mode_a, self->sg_a, self->thb, self->wb,
                         self->mode_b, self->sg_b, self->k, self->off_a, self->off_b, ha, hb);
}

/* set_disturbance(has_input, t0, input_step_time, step_a, step_b, input_sines, output_sines,
 * measurement_sines, noise_std); sines as (frequency, amp_a, amp_b, phase_a, phase_b) */
static PyObject *PlantCore_set_disturbance(PlantCore *self, PyObject *args)
{
    int has_input;
    PyObject *ins, *outs, *meas;
    double t0, st, sa, sb, ns;
    if (!PyArg_ParseTuple(args, "pddddOOOd", &has_input, &t0, &st, &sa, &sb, &ins, &outs, &meas, &ns))
        return NULL;
    Sine a[MAX_SINES], b[MAX_SINES], c[MAX_SINES];
    int na, nb, nc;
    if (load_sines(ins, a, &na) || load_sines(outs, b, &nb) || load_sines(meas, c, &nc))
        return NULL;
    memcpy(self->in_s, a, sizeof a);
    memcpy(self->out_s, b, sizeof b);
    memcpy(self->meas_s, c, sizeof c);
    self->n_in = na; self->n_out = nb; self->n_meas = nc;
    self->dist_has_input = has_input;
    self->dist_t0 = t0;
    self->in_step_time = st;
    self->in_step_a = sa;
    self->in_step_b = sb;
    self->noise_std = ns;
    Py_RETURN_NONE;
}

static inline void input_dist(PlantCore *self, double t, double *a, double *b)
{
    double tr = t - self->dist_t0;
    if (tr < 0.0) {
        *a = *b = 0.0;
        return;
    }
    double x = 0.0, y = 0.0;
    if (tr >= self->in_step_time) {
        x = self->in_step_a;
        y = self->in_step_b;
    }
    if (self->n_in) {
        double sa, sb;
        sum_sines(self->in_s, self->n_in, tr, &sa, &sb);
        x += sa;
        y += sb;
    }
    *a = x;
    *b = y;
}

static int take_voltage(PlantCore *self, PyObject *arg, double *va, double *vb)
{
    if (fast_pair(arg, va, vb) && isfinite(*va) && isfinite(*vb))
        return 0;
    /* the reference's parser: other types, and the error of a bad value */
    PyObject *name = PyUnicode_FromString("_parse_voltage");
    if (!name)
        return -1;
    PyObject *r = PyObject_CallMethodOneArg(self->owner, name, arg);
    Py_DECREF(name);
    if (!r)
        return -1;
    int ok = PyArg_ParseTuple(r, "dd", va, vb);
    Py_DECREF(r);
    return ok ? 0 : -1;
}

static PyObject *PlantCore_step(PlantCore *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 1) {
        PyErr_SetString(PyExc_TypeError, "step() takes one argument (voltage)");
        return NULL;
    }
    double va, vb;
    if (take_voltage(self, args[0], &va, &vb) < 0)
        return NULL;
    double la = self->lim_a, lb = self->lim_b;
    va = va > la ? la : (va < -la ? -la : va);
    vb = vb > lb ? lb : (vb < -lb ? -lb : vb);
    int sa = self->ma + 2, sb = self->mb + 2;
    self->ptr_a = (self->ptr_a + 1) % sa;
    self->hist_a[self->ptr_a] = va;
    self->ptr_b = (self->ptr_b + 1) % sb;
    self->hist_b[self->ptr_b] = vb;
    double ua_new = RING(self->hist_a, sa, self->ptr_a, self->ma);
    double ua_old = RING(self->hist_a, sa, self->ptr_a, self->ma + 1);
    double ub_new = RING(self->hist_b, sb, self->ptr_b, self->mb);
    double ub_old = RING(self->hist_b, sb, self->ptr_b, self->mb + 1);
    double c = self->coupling;
    double dt = self->dt;
    double t0 = (double)self->k * dt;
    double ta, tb;
    if (self->cfg_tau) {
        double s = (self->tha * self->tha + self->thb * self->thb) * self->inv_lim2;
        double f = 1.0 - self->tau_r * (s < 1.0 ? s : 1.0);
        ta = self->ca.tau0 * f;
        tb = self->cb.tau0 * f;
    } else {
        ta = self->ca.tau0;
        tb = self->cb.tau0;
    }
    const Sub *sched = self->base;
    int n_sub = self->n_base;
    Sub local[MAX_SUB];
    int dist_in = self->dist_has_input && t0 + dt > self->dist_t0;
    if (dist_in) {
        double b1 = self->dist_t0, b2 = self->dist_t0 + self->in_step_time;
        if ((t0 < b1 && b1 < t0 + dt) || (t0 < b2 && b2 < t0 + dt)) {
            /* a switch inside this step: the reference's schedule (cut there) */
            PyObject *r = PyObject_CallMethod(self->owner, "_schedule_with_disturbance", "d", t0);
            if (!r)
                return NULL;
            int bad = load_schedule(r, local, &n_sub);
            Py_DECREF(r);
            if (bad)
                return NULL;
            sched = local;
        }
    }
    double tha = self->tha, wa = self->wa, thb = self->thb, wb = self->wb;
    int mda = self->mode_a, sga = self->sg_a, mdb = self->mode_b, sgb = self->sg_b;
    for (int i = 0; i < n_sub; i++) {
        const Sub *s = &sched[i];
        double ua = s->old_a ? ua_old : ua_new;
        double ub = s->old_b ? ub_old : ub_new;
        double na = ua + c * ub;
        double nb = ub + c * ua;
        if (dist_in) {
            double da, db;
            input_dist(self, t0 + s->s0 + 0.5 * s->h, &da, &db);
            na += da;
            nb += db;
        }
        advance(&tha, &wa, &mda, &sga, na, s->h, &self->ca, ta, s->has_fa, s->fa1, s->fa2);
        advance(&thb, &wb, &mdb, &sgb, nb, s->h, &self->cb, tb, s->has_fb, s->fb1, s->fb2);
    }
    self->tha = tha; self->wa = wa; self->mode_a = mda; self->sg_a = sga;
    self->thb = thb; self->wb = wb; self->mode_b = mdb; self->sg_b = sgb;
    self->k += 1;
    Py_RETURN_NONE;
}

static int noise_at(PlantCore *self, double *na, double *nb)
{
    long long k = self->k;
    long long j = k / NOISE_BLOCK; /* k >= 0 */
    if (j != self->noise_j) {
        /* the reference draws the block (numpy's generator, seeded by (seed, j)) */
        PyObject *r = PyObject_CallMethod(self->owner, "_noise_at", "L", k);
        if (!r)
            return -1;
        Py_DECREF(r);
        PyObject *block = PyObject_GetAttrString(self->owner, "_noise_block");
        if (!block)
            return -1;
        PyObject *fast = PySequence_Fast(block, "noise block must be a sequence");
        Py_DECREF(block);
        if (!fast)
            return -1;
        if (PySequence_Fast_GET_SIZE(fast) != NOISE_BLOCK) {
            Py_DECREF(fast);
            PyErr_SetString(PyExc_ValueError, "noise block of the wrong size");
            return -1;
        }
        for (int i = 0; i < NOISE_BLOCK; i++) {
            PyObject *row = PySequence_Fast_GET_ITEM(fast, i);
            if (!PyArg_ParseTuple(row, "dd", &self->noise[2 * i], &self->noise[2 * i + 1])) {
                /* lists are not tuples: accept a 2-list as well */
                PyErr_Clear();
                PyObject *a = PySequence_GetItem(row, 0), *b = a ? PySequence_GetItem(row, 1) : NULL;
                int bad = !b || as_double(a, &self->noise[2 * i]) || as_double(b, &self->noise[2 * i + 1]);
                Py_XDECREF(a);
                Py_XDECREF(b);
                if (bad) {
                    Py_DECREF(fast);
                    return -1;
                }
            }
        }
        Py_DECREF(fast);
        self->noise_j = j;
    }
    long long i = k - j * NOISE_BLOCK;
    *na = self->noise[2 * i];
    *nb = self->noise[2 * i + 1];
    return 0;
}

static PyObject *PlantCore_measure(PlantCore *self, PyObject *unused)
{
    double t = (double)self->k * self->dt;
    double oa = 0.0, ob = 0.0;
    if (self->n_out) {
        double tr = t - self->dist_t0;
        if (!(tr < 0.0))
            sum_sines(self->out_s, self->n_out, tr, &oa, &ob);
    }
    double ya = self->tha - self->off_a + oa;
    double yb = self->thb - self->off_b + ob;
    if (self->quantise) {
        double r = self->res;
        ya = floor(ya / r + 0.5) * r;
        yb = floor(yb / r + 0.5) * r;
    }
    if (self->n_meas) {
        double tr = t - self->dist_t0;
        if (tr >= 0.0) {
            double ma, mb;
            sum_sines(self->meas_s, self->n_meas, tr, &ma, &mb);
            ya += ma;
            yb += mb;
        }
    }
    if (self->noise_std > 0.0) {
        double na, nb;
        if (noise_at(self, &na, &nb) < 0)
            return NULL;
        ya += self->noise_std * na;
        yb += self->noise_std * nb;
    }
    npy_intp dim = 2;
    PyObject *out = PyArray_SimpleNew(1, &dim, NPY_DOUBLE);
    if (!out)
        return NULL;
    double *d = (double *)PyArray_DATA((PyArrayObject *)out);
    d[0] = ya;
    d[1] = yb;
    return out;
}

static PyMethodDef PlantCore_methods[] = {
    {"step", (PyCFunction)(void (*)(void))PlantCore_step, METH_FASTCALL, "PantographPlant.step"},
    {"measure", (PyCFunction)PlantCore_measure, METH_NOARGS, "PantographPlant.measure"},
    {"set_state", (PyCFunction)(void (*)(void))PlantCore_set_state, METH_FASTCALL, "load the state"},
    {"get_state", (PyCFunction)PlantCore_get_state, METH_NOARGS, "the state"},
    {"set_disturbance", (PyCFunction)PlantCore_set_disturbance, METH_VARARGS, "load the disturbance"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject PlantCoreType = KERNEL_TYPE(PlantCore, "pantograph_sim._cplant.PlantCore",
    "Per-tick kernel of PantographPlant (state and coefficients; see the C file's header).");

KERNEL_MODULE(_cplant, "Compiled per-tick kernel of the pantograph plant.", &PlantCoreType)
