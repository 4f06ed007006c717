/*
 * The offline closed loop in C: the same schedule, physics calls, MoCap frames, estimator,
 * BLF range-only law, watchdog and wheel conversion as loop._closed_loop with
 * controller.CircumnavigationController, float for float.
 *
 * Why it exists: the Python loop costs about 20 us per 50 Hz tick on top of MuJoCo; here a
 * tick costs about 1-2 us, most of it the three Python calls below.
 *
 * How it stays identical to the Python path:
 *   - every expression is written in the Python code's evaluation order, and the file is
 *     compiled with -ffp-contract=off (no fused multiply-add) and without -ffast-math;
 *   - numpy's arctan and log and Python's math.hypot are called through Python (numpy's SIMD
 *     loops and CPython's hypot are not libm's and differ in the last bit on some inputs);
 *   - math.atan2 and math.remainder are libm's atan2 and remainder (remainder is exact);
 *   - round() is CPython's float.__round__ (round half to even).
 * tests/test_compiled_loop.py compares every trace column and event of both paths;
 * tests/test_compiled_parity.py each function below with its Python original (the probes).
 *
 * MuJoCo is reached without its headers: mj_step's address comes from the already loaded
 * libmujoco (ctypes), mjModel* and mjData* from the bindings' _address, and qpos, qvel, ctrl
 * and the warning counters as addresses of the numpy views onto mjData.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>
#include <math.h>
#include <stdint.h>

/* The drift guard (fingerprint.py): setup.py writes twin_fingerprint.h at build time with the
 * fingerprint of the Python code this file mirrors. Built any other way, the fingerprint is
 * empty and never matches, so the Python loop runs. */
#if defined(__has_include)
#if __has_include("twin_fingerprint.h")
#include "twin_fingerprint.h"
#endif
#endif
#ifndef TWIN_FINGERPRINT
#define TWIN_FINGERPRINT ""
#endif

typedef void (*mj_step_fn)(const void *model, void *data);

enum { CAPTURE = 0, COMMAND = 1, TICK = 2 };
enum { BLOCK_DONE = 0, RUN_DONE = 1, DIVERGED = 2, LAW_INPUT = 3 };

typedef struct {
    PyObject_HEAD
    /* schedule */
    int64_t n_events, pos;
    const int64_t *nsteps, *times, *kinds, *indices, *frame_for_tick;
    /* MoCap */
    const double *noise; /* (frame_count, 3): dx, dy, dyaw */
    const uint8_t *lost;
    int64_t period_ns, latency_ns, frame_count;
    double *cap_x, *cap_y, *cap_yaw;
    uint8_t *cap_valid, *cap_present;
    /* physics */
    mj_step_fn mj_step;
    void *model, *data;
    const double *qfree, *qvel;
    double *ctrl;
    int64_t left_dof, right_dof, act_left, act_right;
    double wheel_radius;
    const char *warn_base;
    int64_t warn_stride, warn_count;
    const int32_t *warn_seen;
    int64_t done;
    /* controller constants */
    double V, tx, ty, r_a, k, q_d, k_r_a, atan_beta, r_d, delta2, floor_, kappa, kV;
    double wheel_base, unit_mps;
    int64_t max_units, stale_after_ns, frame_clock, ccw;
    /* controller state */
    int64_t last_frame, last_valid_ns, watchdog, have_last_range;
    double last_range, last_time_s, est_rdot;
    double held_r, held_rdot, held_period, held_eta;
    int64_t held_inside, held_breach;
    double omega, cmd_lm, cmd_rm;
    int64_t cmd_lu, cmd_ru, cmd_sat;
    double previous_s;
    /* trace columns */
    int64_t *t_ns;
    double *loop_period, *x, *y, *heading, *wl, *wr, *range_meas, *rdot, *turn, *eta;
    double *cmd_l, *cmd_r;
    uint8_t *inside, *breach, *frame_lost, *stale, *saturated;
    int32_t *units_l, *units_r;
    int64_t rows, last_t_ns;
    /* Python callables */
    PyObject *hypot, *arctan, *log;
    /* what stopped the last call */
    int64_t fail_nstep;
    double fail_r, fail_rdot, fail_omega;
} Loop;

static int wheels(Loop *s, double omega);

/* ------------------------------------------------------------------------- config parsing */

/* cfg[key] (borrowed), or NULL with a KeyError naming the key. */
static PyObject *lookup(PyObject *cfg, const char *key) {
    PyObject *v = PyDict_GetItemString(cfg, key);
    if (v == NULL) PyErr_Format(PyExc_KeyError, "compiled loop config: missing %s", key);
    return v;
}

static int get_i64(PyObject *cfg, const char *key, int64_t *out) {
    PyObject *v = lookup(cfg, key);
    if (v == NULL) return -1;
    long long x = PyLong_AsLongLong(v);
    if (x == -1 && PyErr_Occurred()) return -1;
    *out = (int64_t)x;
    return 0;
}

static int get_ptr(PyObject *cfg, const char *key, void **out) {
    PyObject *v = lookup(cfg, key);
    if (v == NULL) return -1;
    unsigned long long x = PyLong_AsUnsignedLongLong(v);
    if (PyErr_Occurred()) return -1;
    *out = (void *)(uintptr_t)x;
    return 0;
}

static int get_f64(PyObject *cfg, const char *key, double *out) {
    PyObject *v = lookup(cfg, key);
    if (v == NULL) return -1;
    double x = PyFloat_AsDouble(v);
    if (x == -1.0 && PyErr_Occurred()) return -1;
    *out = x;
    return 0;
}

static int get_obj(PyObject *cfg, const char *key, PyObject **out) {
    PyObject *v = lookup(cfg, key);
    if (v == NULL) return -1;
    Py_INCREF(v);
    Py_XSETREF(*out, v);
    return 0;
}

#define I64(name) if (get_i64(cfg, #name, &self->name) < 0) return -1
#define F64(name) if (get_f64(cfg, #name, &self->name) < 0) return -1
#define PTR(name) if (get_ptr(cfg, #name, (void **)&self->name) < 0) return -1
#define OBJ(name) if (get_obj(cfg, #name, &self->name) < 0) return -1

/* The controller's constants and Python callables (glue.controller_constants). */
static int load_controller(Loop *self, PyObject *cfg) {
    F64(V); F64(tx); F64(ty); F64(r_a); F64(k); F64(q_d); F64(k_r_a); F64(atan_beta); F64(r_d);
    F64(delta2); F64(floor_); F64(kappa); F64(kV); F64(wheel_base); F64(unit_mps);
    I64(max_units); I64(stale_after_ns); I64(frame_clock); I64(ccw);
    OBJ(hypot); OBJ(arctan); OBJ(log);
    return 0;
}

static int Loop_init(Loop *self, PyObject *args, PyObject *Py_UNUSED(kwds)) {
    PyObject *cfg;
    if (!PyArg_ParseTuple(args, "O!", &PyDict_Type, &cfg)) return -1;
    I64(n_events); PTR(nsteps); PTR(times); PTR(kinds); PTR(indices); PTR(frame_for_tick);
    PTR(noise); PTR(lost); I64(period_ns); I64(latency_ns); I64(frame_count);
    PTR(cap_x); PTR(cap_y); PTR(cap_yaw); PTR(cap_valid); PTR(cap_present);
    PTR(mj_step); PTR(model); PTR(data); PTR(qfree); PTR(qvel); PTR(ctrl);
    I64(left_dof); I64(right_dof); I64(act_left); I64(act_right); F64(wheel_radius);
    PTR(warn_base); I64(warn_stride); I64(warn_count); PTR(warn_seen);
    if (load_controller(self, cfg) < 0) return -1;
    PTR(t_ns); PTR(loop_period); PTR(x); PTR(y); PTR(heading); PTR(wl); PTR(wr);
    PTR(range_meas); PTR(rdot); PTR(turn); PTR(eta); PTR(cmd_l); PTR(cmd_r);
    PTR(inside); PTR(breach); PTR(frame_lost); PTR(stale); PTR(saturated);
    PTR(units_l); PTR(units_r);
    I64(done);
    self->pos = 0;
    self->last_frame = -1;
    self->last_valid_ns = 0;
    self->watchdog = 0;
    self->have_last_range = 0;
    self->last_range = NAN;
    self->last_time_s = 0.0;
    self->est_rdot = 0.0;
    self->held_r = NAN; self->held_rdot = NAN; self->held_period = 0.0; self->held_eta = NAN;
    self->held_inside = 0; self->held_breach = 0;
    self->omega = 0.0;
    self->previous_s = NAN;
    self->rows = 0;
    self->last_t_ns = 0;
    return wheels(self, 0.0);  /* before the first valid frame: straight ahead at V */
}

/* ------------------------------------------------------------------------- maths as Python */

static double python_round(double x) {
    double rounded = round(x);
    if (fabs(x - rounded) == 0.5) rounded = 2.0 * round(x / 2.0);
    return rounded;
}

/* f(x) for a Python callable returning a float (np.float64 is one); -1 with an exception. */
static int call1(PyObject *f, double x, double *out) {
    PyObject *arg = PyFloat_FromDouble(x);
    if (arg == NULL) return -1;
    PyObject *res = PyObject_CallOneArg(f, arg);
    Py_DECREF(arg);
    if (res == NULL) return -1;
    *out = PyFloat_AsDouble(res);
    Py_DECREF(res);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int call2(PyObject *f, double a, double b, double *out) {
    PyObject *args[2] = {PyFloat_FromDouble(a), PyFloat_FromDouble(b)};
    if (args[0] == NULL || args[1] == NULL) {
        Py_XDECREF(args[0]);
        Py_XDECREF(args[1]);
        return -1;
    }
    PyObject *res = PyObject_Vectorcall(f, args, 2, NULL);
    Py_DECREF(args[0]);
    Py_DECREF(args[1]);
    if (res == NULL) return -1;
    *out = PyFloat_AsDouble(res);
    Py_DECREF(res);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

/* ------------------------------------------------------------------------- the plant */

static void pose(const Loop *s, double *x, double *y, double *yaw) {
    const double *q = s->qfree; /* x, y, z, qw, qx, qy, qz */
    double qw = q[3], qx = q[4], qy = q[5], qz = q[6];
    *x = q[0];
    *y = q[1];
    *yaw = atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz));
}

static int warnings_changed(const Loop *s) {
    for (int64_t i = 0; i < s->warn_count; i++) {
        if (*(const int32_t *)(s->warn_base + i * s->warn_stride) != s->warn_seen[i]) return 1;
    }
    return 0;
}

static void capture(Loop *s, int64_t n) {
    double x, y, yaw;
    s->cap_present[n] = 1;
    if (s->lost[n]) {
        s->cap_valid[n] = 0;
        s->cap_x[n] = s->cap_y[n] = s->cap_yaw[n] = NAN;
        return;
    }
    pose(s, &x, &y, &yaw);
    const double *d = s->noise + 3 * n;
    s->cap_valid[n] = 1;
    s->cap_x[n] = x + d[0];
    s->cap_y[n] = y + d[1];
    s->cap_yaw[n] = remainder(yaw + d[2], 2 * M_PI);
}

/* ------------------------------------------------------------------------- the controller */

/* unicycle_to_wheels(V, omega); -1 when omega is not finite (Python's round would raise). */
static int wheels(Loop *s, double omega) {
    double half = 0.5 * omega * s->wheel_base;
    double lf = (s->V - half) / s->unit_mps, rf = (s->V + half) / s->unit_mps;
    if (!isfinite(lf) || !isfinite(rf)) return -1;
    double lr = python_round(lf), rr = python_round(rf);
    /* beyond +-1e15 units the clamp gives the same result; keeps the casts defined */
    lr = lr > 1e15 ? 1e15 : (lr < -1e15 ? -1e15 : lr);
    rr = rr > 1e15 ? 1e15 : (rr < -1e15 ? -1e15 : rr);
    int64_t left = (int64_t)lr, right = (int64_t)rr, m = s->max_units;
    s->cmd_sat = !(-m <= left && left <= m && -m <= right && right <= m);
    if (s->cmd_sat) {
        left = left > m ? m : (left < -m ? -m : left);
        right = right > m ? m : (right < -m ? -m : right);
    }
    s->cmd_lu = left;
    s->cmd_ru = right;
    s->cmd_lm = (double)left * s->unit_mps;
    s->cmd_rm = (double)right * s->unit_mps;
    return 0;
}

/* laws.blf_range_only_scalar: 0, or 1 for a non-finite input, -1 with an exception. */
static int blf_range_only(Loop *s, double r, double rdot, double *omega, double *e,
                          int64_t *inside, int64_t *breach) {
    if (!(isfinite(r) && isfinite(rdot))) return 1;
    double V = s->V;
    double rd = rdot > V ? V : (rdot < -V ? -V : rdot);
    if (r < s->r_a) {
        *omega = 0.0;
        *e = NAN;
        *inside = 1;
        *breach = 0;
        return 0;
    }
    double sn = sqrt(V * V - rd * rd) / V, c = -rd / V;
    double a = r * r - s->r_a * s->r_a;
    double q = sqrt(0.0 > a ? 0.0 : a);
    double at, lg;
    if (call1(s->arctan, q / s->r_a, &at) < 0 || call1(s->log, s->r_d / r, &lg) < 0) return -1;
    double phi_r = s->k * (q - s->q_d) - s->k_r_a * (at - s->atan_beta) + lg;
    double ev = 1.0 - sn + phi_r;
    double gap = s->delta2 - ev * ev;
    int64_t b = gap < s->floor_;
    if (b) gap = s->floor_;
    double w = V / r * (1.0 - sn) - s->kV * q / r + s->kappa * c / gap;
    *omega = s->ccw ? -w : w;
    *e = ev;
    *inside = 0;
    *breach = b;
    return 0;
}

/* RangeRateEstimator.update's difference (after a watchdog stop the estimate restarts). */
static void euler(const Loop *s, double r, double now_s, double *rdot, double *period) {
    if (!(s->have_last_range && !s->watchdog)) {
        *rdot = 0.0;
        *period = NAN;
    } else {
        *period = now_s - s->last_time_s;
        *rdot = *period > 0 ? (r - s->last_range) / *period : s->est_rdot;
    }
}

/* CircumnavigationController.tick; 0, LAW_INPUT (fail_* set, state untouched), -1 error. */
static int tick(Loop *s, int64_t now_ns, int64_t f, int64_t *lost) {
    *lost = 0;
    int present = f >= 0 && s->cap_present[f];
    if (present) s->cap_present[f] = 0; /* frames.pop(f) */
    if (present && f != s->last_frame) {
        if (!s->cap_valid[f]) {
            s->last_frame = f;
            *lost = 1;
        } else {
            int64_t stamp_ns = s->frame_clock ? f * s->period_ns : now_ns;
            double now_s = (double)stamp_ns / 1e9, r, rdot, period;
            if (call2(s->hypot, s->cap_x[f] - s->tx, s->cap_y[f] - s->ty, &r) < 0) return -1;
            euler(s, r, now_s, &rdot, &period);
            double omega = NAN, e = NAN;
            int64_t inside = 0, breach = 0;
            int status = blf_range_only(s, r, rdot, &omega, &e, &inside, &breach);
            if (status < 0) return -1;
            if (status == 0 && wheels(s, omega) < 0) status = 1;
            if (status == 1) {
                s->fail_r = r;
                s->fail_rdot = rdot;
                s->fail_omega = omega;
                return LAW_INPUT;
            }
            s->last_frame = f;
            s->last_valid_ns = f * s->period_ns + s->latency_ns;
            s->watchdog = 0;
            s->have_last_range = 1;
            s->last_range = r;
            s->last_time_s = now_s;
            s->est_rdot = rdot;
            s->held_r = r;
            s->held_rdot = rdot;
            s->held_period = period;
            s->held_eta = e;
            s->held_inside = inside;
            s->held_breach = breach;
            s->omega = omega;
        }
    }
    if (now_ns - s->last_valid_ns > s->stale_after_ns) s->watchdog = 1;
    return 0;
}

static void row(Loop *s, int64_t k, int64_t t_ns, int64_t lost) {
    double now_s = (double)t_ns / 1e9;
    int wd = (int)s->watchdog;
    s->t_ns[k] = t_ns;
    s->loop_period[k] = now_s - s->previous_s;
    s->previous_s = now_s;
    pose(s, &s->x[k], &s->y[k], &s->heading[k]);
    s->wl[k] = s->qvel[s->left_dof] * s->wheel_radius;
    s->wr[k] = s->qvel[s->right_dof] * s->wheel_radius;
    s->range_meas[k] = s->held_r;
    s->rdot[k] = s->held_rdot;
    s->turn[k] = wd ? 0.0 : s->omega;
    s->eta[k] = s->held_eta;
    s->inside[k] = (uint8_t)s->held_inside;
    s->breach[k] = (uint8_t)s->held_breach;
    s->frame_lost[k] = (uint8_t)lost;
    s->stale[k] = (uint8_t)wd;
    s->cmd_l[k] = wd ? 0.0 : s->cmd_lm;
    s->cmd_r[k] = wd ? 0.0 : s->cmd_rm;
    s->saturated[k] = (uint8_t)(wd ? 0 : s->cmd_sat);
    s->units_l[k] = (int32_t)(wd ? 0 : s->cmd_lu);
    s->units_r[k] = (int32_t)(wd ? 0 : s->cmd_ru);
    s->rows = k + 1;
    s->last_t_ns = t_ns;
}

/* ------------------------------------------------------------------------- the loop */

static PyObject *Loop_run_block(Loop *self, PyObject *arg) {
    int64_t flush_ns = (int64_t)PyLong_AsLongLong(arg);
    if (flush_ns == -1 && PyErr_Occurred()) return NULL;
    Loop *s = self;
    while (s->pos < s->n_events) {
        int64_t p = s->pos, n = s->nsteps[p], t = s->times[p], i = s->indices[p];
        if (n) {
            for (int64_t j = 0; j < n; j++) s->mj_step(s->model, s->data);
            s->done += n;
            if (warnings_changed(s)) {  /* the run ends here: this call is not resumed */
                s->fail_nstep = n;
                return PyLong_FromLong(DIVERGED);
            }
        }
        switch (s->kinds[p]) {
        case TICK: {
            int64_t lost;
            int status = tick(s, t, s->frame_for_tick[i], &lost);
            if (status < 0) return NULL;
            if (status == LAW_INPUT) return PyLong_FromLong(LAW_INPUT);
            row(s, i, t, lost);
            s->pos = p + 1;
            if (t >= flush_ns) return PyLong_FromLong(BLOCK_DONE);
            continue;
        }
        case COMMAND: /* tick i's command, as its row holds it (set_wheel_speeds) */
            s->ctrl[s->act_left] = s->cmd_l[i] / s->wheel_radius;
            s->ctrl[s->act_right] = s->cmd_r[i] / s->wheel_radius;
            break;
        default:
            capture(s, i);
        }
        s->pos = p + 1;
    }
    return PyLong_FromLong(RUN_DONE);
}

static void Loop_dealloc(Loop *self) {
    Py_XDECREF(self->hypot);
    Py_XDECREF(self->arctan);
    Py_XDECREF(self->log);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyMethodDef Loop_methods[] = {
    {"run_block", (PyCFunction)Loop_run_block, METH_O,
     "run_block(flush_ns) -> status: run events until a tick at or after flush_ns [ns] is in "
     "the trace (0), the schedule ends (1), the physics raised a warning (2), or the law got an "
     "input Python would reject (3)."},
    {NULL}};

static PyMemberDef Loop_members[] = {
    {"rows", T_LONGLONG, offsetof(Loop, rows), READONLY, "rows written"},
    {"done", T_LONGLONG, offsetof(Loop, done), READONLY, "physics steps taken"},
    {"last_t_ns", T_LONGLONG, offsetof(Loop, last_t_ns), READONLY, "time of the last row [ns]"},
    {"fail_nstep", T_LONGLONG, offsetof(Loop, fail_nstep), READONLY, "steps of the failed call"},
    {"fail_r", T_DOUBLE, offsetof(Loop, fail_r), READONLY, "range at the rejected tick [m]"},
    {"fail_rdot", T_DOUBLE, offsetof(Loop, fail_rdot), READONLY, "range rate there [m/s]"},
    {"fail_omega", T_DOUBLE, offsetof(Loop, fail_omega), READONLY, "turn rate there [rad/s]"},
    {NULL}};

static PyTypeObject LoopType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "twin.sim.compiled._loop.Loop",
    .tp_basicsize = sizeof(Loop),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "One run's closed loop; see compiled_loop.py for the configuration.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Loop_init,
    .tp_dealloc = (destructor)Loop_dealloc,
    .tp_methods = Loop_methods,
    .tp_members = Loop_members,
};

/* ------------------------------------------------------------------------- probes
 * Each piece above called alone, for tests/test_compiled_parity.py: the function-by-function
 * parity with the Python it mirrors (as MJX tests itself against MuJoCo). */

static void probe_release(Loop *s) {
    Py_XDECREF(s->hypot);
    Py_XDECREF(s->arctan);
    Py_XDECREF(s->log);
}

static PyObject *probe_round(PyObject *Py_UNUSED(m), PyObject *arg) {
    double x = PyFloat_AsDouble(arg);
    if (x == -1.0 && PyErr_Occurred()) return NULL;
    return PyFloat_FromDouble(python_round(x));
}

/* probe_pose(qfree7) -> (x, y, yaw) */
static PyObject *probe_pose(PyObject *Py_UNUSED(m), PyObject *args) {
    double q[7];
    if (!PyArg_ParseTuple(args, "(ddddddd)", &q[0], &q[1], &q[2], &q[3], &q[4], &q[5], &q[6]))
        return NULL;
    Loop s = {0};
    double x, y, yaw;
    s.qfree = q;
    pose(&s, &x, &y, &yaw);
    return Py_BuildValue("(ddd)", x, y, yaw);
}

/* probe_capture(qfree7, (dx, dy, dyaw), lost) -> (valid, x, y, yaw) */
static PyObject *probe_capture(PyObject *Py_UNUSED(m), PyObject *args) {
    double q[7], d[3], cx, cy, cyaw;
    int lost_in;
    uint8_t lost, valid, present;
    if (!PyArg_ParseTuple(args, "(ddddddd)(ddd)p", &q[0], &q[1], &q[2], &q[3], &q[4], &q[5],
                          &q[6], &d[0], &d[1], &d[2], &lost_in))
        return NULL;
    lost = (uint8_t)lost_in;
    Loop s = {0};
    s.qfree = q;
    s.noise = d;
    s.lost = &lost;
    s.cap_x = &cx;
    s.cap_y = &cy;
    s.cap_yaw = &cyaw;
    s.cap_valid = &valid;
    s.cap_present = &present;
    capture(&s, 0);
    return Py_BuildValue("(Oddd)", valid ? Py_True : Py_False, cx, cy, cyaw);
}

/* probe_wheels(constants, omega) -> (left_units, right_units, left_mps, right_mps, saturated),
 * or None where the Python conversion raises (a non-finite omega). */
static PyObject *probe_wheels(PyObject *Py_UNUSED(m), PyObject *args) {
    PyObject *cfg;
    double omega;
    if (!PyArg_ParseTuple(args, "O!d", &PyDict_Type, &cfg, &omega)) return NULL;
    Loop s = {0};
    Loop *self = &s;
    if (load_controller(self, cfg) < 0) {
        probe_release(self);
        return NULL;
    }
    int status = wheels(self, omega);
    probe_release(self);
    if (status < 0) Py_RETURN_NONE;
    return Py_BuildValue("(LLddO)", (long long)s.cmd_lu, (long long)s.cmd_ru, s.cmd_lm, s.cmd_rm,
                         s.cmd_sat ? Py_True : Py_False);
}

/* probe_law(constants, r, rdot) -> (omega, eta, inside, breach), or None where the Python law
 * raises (a non-finite input). */
static PyObject *probe_law(PyObject *Py_UNUSED(m), PyObject *args) {
    PyObject *cfg;
    double r, rdot, omega = NAN, e = NAN;
    int64_t inside = 0, breach = 0;
    if (!PyArg_ParseTuple(args, "O!dd", &PyDict_Type, &cfg, &r, &rdot)) return NULL;
    Loop s = {0};
    if (load_controller(&s, cfg) < 0) {
        probe_release(&s);
        return NULL;
    }
    int status = blf_range_only(&s, r, rdot, &omega, &e, &inside, &breach);
    probe_release(&s);
    if (status < 0) return NULL;
    if (status == 1) Py_RETURN_NONE;
    return Py_BuildValue("(ddOO)", omega, e, inside ? Py_True : Py_False,
                         breach ? Py_True : Py_False);
}

/* probe_euler([(r, now_s, restart), ...]) -> [(rdot, period), ...]: the estimate over a
 * sequence of valid frames; restart: a watchdog stop came before this frame. */
static PyObject *probe_euler(PyObject *Py_UNUSED(m), PyObject *arg) {
    PyObject *seq = PySequence_Fast(arg, "probe_euler: a sequence of (r, now_s, restart)");
    if (seq == NULL) return NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    PyObject *out = PyList_New(n);
    Loop s = {0};
    for (Py_ssize_t i = 0; out != NULL && i < n; i++) {
        double r, now_s, rdot, period;
        int restart;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(seq, i), "ddp", &r, &now_s, &restart)) {
            Py_CLEAR(out);
            break;
        }
        s.watchdog = restart;
        euler(&s, r, now_s, &rdot, &period);
        s.watchdog = 0;
        s.have_last_range = 1;
        s.last_range = r;
        s.last_time_s = now_s;
        s.est_rdot = rdot;
        PyList_SET_ITEM(out, i, Py_BuildValue("(dd)", rdot, period));
    }
    Py_DECREF(seq);
    return out;
}

static PyMethodDef module_methods[] = {
    {"probe_round", probe_round, METH_O, "python_round(x): round half to even"},
    {"probe_pose", probe_pose, METH_VARARGS, "pose() of a free joint's qpos"},
    {"probe_capture", probe_capture, METH_VARARGS, "capture() of one MoCap frame"},
    {"probe_wheels", probe_wheels, METH_VARARGS, "wheels(): the wheel command of omega"},
    {"probe_law", probe_law, METH_VARARGS, "blf_range_only() of (r, rdot)"},
    {"probe_euler", probe_euler, METH_O, "euler() over a sequence of frames"},
    {NULL}};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, .m_name = "_loop", .m_doc = "The offline closed loop in C.",
    .m_size = -1, .m_methods = module_methods};

PyMODINIT_FUNC PyInit__loop(void) {
    if (PyType_Ready(&LoopType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    if (PyModule_AddStringConstant(m, "FINGERPRINT", TWIN_FINGERPRINT) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&LoopType);
    if (PyModule_AddObject(m, "Loop", (PyObject *)&LoopType) < 0) {
        Py_DECREF(&LoopType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
