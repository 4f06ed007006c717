/*
 * The offline closed loop in C: the same schedule, physics calls, MoCap frames, estimator,
 * BLF range-only law, watchdog and wheel conversion as closed_loop._closed_loop with
 * controller.CircumnavigationController, float for float.
 *
 * Why it exists: the Python loop costs about 20 us per 50 Hz tick on top of MuJoCo; here a
 * tick costs a few us, most of it the Python calls below.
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
 * What it reads, it owns: Loop(schedule, mocap, physics, controller, law, drive, trace) takes
 * seven tuples whose layout is LAYOUT (glue.py's named tuples, checked against it at import).
 * Every array is taken through the buffer protocol (element type, length and writability
 * checked), held by the Loop until it is freed, and every index is checked before use.
 * Every constant comes from the live objects the Python loop runs (glue.configure).
 *
 * MuJoCo is reached through its public Python function mujoco.mj_step(model, data, nstep),
 * called once per block of physics steps between two events, as the Python loop calls it:
 * no private attribute, no library lookup, no dependence on the layout of mjData.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>
#include <math.h>
#include <stdint.h>
#include <stddef.h>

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

enum { CAPTURE = 0, COMMAND = 1, TICK = 2 };
enum { BLOCK_DONE = 0, RUN_DONE = 1, DIVERGED = 2, LAW_INPUT = 3 };

/* One array taken through the buffer protocol: the view (holding its exporter), its length in
 * elements and its stride in bytes. */
typedef struct {
    Py_buffer view;
    Py_ssize_t n, stride;
} Buf;

#define AT(b, type, i) (*(type *)((char *)(b).view.buf + (i) * (b).stride))

typedef struct {
    PyObject_HEAD
    /* schedule */
    Buf times, kinds, indices, nsteps, frame_for_tick;
    int64_t pos;
    /* MoCap */
    Buf noise, lost, cap_x, cap_y, cap_yaw, cap_valid, cap_present;
    int64_t period_ns, latency_ns;
    double two_pi;
    /* physics */
    PyObject *mj_step, *model, *data;
    Buf qfree, qvel, ctrl, warnings, warnings_seen;
    int64_t left_dof, right_dof, act_left, act_right;
    double wheel_radius;
    int64_t done;
    /* controller: estimator and watchdog */
    double tx, ty, ns_per_s;
    int64_t frame_clock, stale_after_ns;
    PyObject *hypot;
    /* law */
    double V, r_a, k, q_d, k_r_a, atan_beta, r_d, delta2, floor_, kappa, k_v;
    int64_t ccw;
    PyObject *arctan, *log;
    /* drive */
    double speed, wheel_base, unit_mps, stop_lm, stop_rm;
    int64_t max_units, stop_lu, stop_ru, stop_sat;
    /* trace columns */
    Buf t_ns, loop_period, x, y, heading, wl, wr, range_meas, rdot, turn, eta, cmd_l, cmd_r;
    Buf inside, breach, frame_lost, stale, saturated, units_l, units_r;
    int64_t rows, last_t_ns;
    /* controller state */
    int64_t last_frame, last_valid_ns, watchdog, have_last_range;
    double last_range, last_time_s, est_rdot;
    double held_r, held_rdot, held_period, held_eta;
    int64_t held_inside, held_breach;
    double omega, cmd_lm, cmd_rm;
    int64_t cmd_lu, cmd_ru, cmd_sat;
    double previous_s;
    /* what stopped the last call */
    int64_t fail_nstep;
    double fail_r, fail_rdot, fail_omega;
} Loop;

/* ------------------------------------------------------------------------- the typed config */

typedef enum { F64, I64, OBJ, ARR } Kind;
/* elem: 'd' float64, 'q' int64, 'i' int32, 'B' one byte (uint8 or bool). */
typedef struct {
    const char *name;
    Kind kind;
    char elem;
    int writable, strided;
    size_t offset;
} Field;

#define F(name) {#name, F64, 0, 0, 0, offsetof(Loop, name)}
#define I(name) {#name, I64, 0, 0, 0, offsetof(Loop, name)}
#define O(name) {#name, OBJ, 0, 0, 0, offsetof(Loop, name)}
#define A(name, elem) {#name, ARR, elem, 0, 0, offsetof(Loop, name)}
#define W(name, elem) {#name, ARR, elem, 1, 0, offsetof(Loop, name)}
#define S(name, elem) {#name, ARR, elem, 0, 1, offsetof(Loop, name)}
#define END {NULL, F64, 0, 0, 0, 0}

static const Field SCHEDULE[] = {A(times, 'q'), A(kinds, 'q'), A(indices, 'q'), A(nsteps, 'q'),
                                 A(frame_for_tick, 'q'), END};
static const Field MOCAP[] = {A(noise, 'd'), A(lost, 'B'), I(period_ns), I(latency_ns),
                              F(two_pi), W(cap_x, 'd'), W(cap_y, 'd'), W(cap_yaw, 'd'),
                              W(cap_valid, 'B'), W(cap_present, 'B'), END};
static const Field PHYSICS[] = {O(mj_step), O(model), O(data), A(qfree, 'd'), A(qvel, 'd'),
                                W(ctrl, 'd'), S(warnings, 'i'), A(warnings_seen, 'i'),
                                I(left_dof), I(right_dof), I(act_left), I(act_right),
                                F(wheel_radius), END};
static const Field CONTROLLER[] = {F(tx), F(ty), I(frame_clock), I(stale_after_ns),
                                   F(ns_per_s), O(hypot), END};
static const Field LAW[] = {F(V), F(r_a), F(k), F(q_d), F(k_r_a), F(atan_beta), F(r_d),
                            F(delta2), F(floor_), F(kappa), F(k_v), I(ccw), O(arctan), O(log),
                            END};
static const Field DRIVE[] = {F(speed), F(wheel_base), F(unit_mps), I(max_units), I(stop_lu),
                              I(stop_ru), F(stop_lm), F(stop_rm), I(stop_sat), END};
static const Field TRACE[] = {
    W(t_ns, 'q'), W(loop_period, 'd'), W(x, 'd'), W(y, 'd'), W(heading, 'd'), W(wl, 'd'),
    W(wr, 'd'), W(range_meas, 'd'), W(rdot, 'd'), W(turn, 'd'), W(eta, 'd'), W(cmd_l, 'd'),
    W(cmd_r, 'd'), W(inside, 'B'), W(breach, 'B'), W(frame_lost, 'B'), W(stale, 'B'),
    W(saturated, 'B'), W(units_l, 'i'), W(units_r, 'i'), END};

typedef struct {
    const char *name;
    const Field *fields;
} Group;

static const Group GROUPS[] = {{"schedule", SCHEDULE}, {"mocap", MOCAP}, {"physics", PHYSICS},
                               {"controller", CONTROLLER}, {"law", LAW}, {"drive", DRIVE},
                               {"trace", TRACE}, {NULL, NULL}};

/* Whether a buffer's struct format is the element kind (native byte order). */
static int format_is(const Py_buffer *v, char elem) {
    const char *f = v->format ? v->format : "B";
    if (*f == '@' || *f == '=' || *f == '<') f++;
    if (f[0] == '\0' || f[1] != '\0') return 0;
    switch (elem) {
    case 'd': return f[0] == 'd' && v->itemsize == 8;
    case 'q': return (f[0] == 'q' || f[0] == 'l') && v->itemsize == 8;
    case 'i': return (f[0] == 'i' || f[0] == 'l') && v->itemsize == 4;
    default: return (f[0] == 'B' || f[0] == '?') && v->itemsize == 1;
    }
}

static const char *elem_name(char elem) {
    return elem == 'd' ? "float64" : elem == 'q' ? "int64" : elem == 'i' ? "int32" : "uint8/bool";
}

static int take_array(PyObject *obj, const Field *f, const char *group, Buf *out) {
    int flags = PyBUF_FORMAT | (f->strided ? PyBUF_STRIDES : PyBUF_C_CONTIGUOUS) |
                (f->writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &out->view, flags) < 0) {
        PyErr_Format(PyExc_TypeError, "compiled loop: %s.%s must be a %s%s array", group,
                     f->name, f->strided ? "one-dimensional" : "C-contiguous",
                     f->writable ? " writeable" : "");
        return -1;
    }
    Py_buffer *v = &out->view;
    if (!format_is(v, f->elem) || v->ndim > 1 + (f->strided ? 0 : 1)) {
        PyBuffer_Release(v);
        PyErr_Format(PyExc_TypeError, "compiled loop: %s.%s must hold %s (format %s)", group,
                     f->name, elem_name(f->elem), v->format ? v->format : "B");
        return -1;
    }
    out->n = v->len / v->itemsize;
    out->stride = (f->strided && v->ndim == 1) ? v->strides[0] : v->itemsize;
    if (f->strided && v->ndim == 1) out->n = v->shape[0];
    return 0;
}

static int take_field(Loop *s, PyObject *item, const Field *f, const char *group) {
    char *at = (char *)s + f->offset;
    switch (f->kind) {
    case F64: {
        double x = PyFloat_AsDouble(item);
        if (x == -1.0 && PyErr_Occurred()) return -1;
        *(double *)at = x;
        return 0;
    }
    case I64: {
        long long x = PyLong_AsLongLong(item);
        if (x == -1 && PyErr_Occurred()) return -1;
        *(int64_t *)at = (int64_t)x;
        return 0;
    }
    case OBJ:
        Py_INCREF(item);
        Py_XSETREF(*(PyObject **)at, item);
        return 0;
    default:
        if (((Buf *)at)->view.obj != NULL) PyBuffer_Release(&((Buf *)at)->view);
        return take_array(item, f, group, (Buf *)at);
    }
}

/* One group's tuple into the Loop: exactly its fields, in LAYOUT order. */
static int load_group(Loop *s, PyObject *tuple, const Group *g) {
    Py_ssize_t count = 0;
    while (g->fields[count].name != NULL) count++;
    if (!PyTuple_Check(tuple) || PyTuple_GET_SIZE(tuple) != count) {
        PyErr_Format(PyExc_TypeError, "compiled loop: %s must be a tuple of %zd fields (LAYOUT)",
                     g->name, count);
        return -1;
    }
    for (Py_ssize_t i = 0; i < count; i++) {
        if (take_field(s, PyTuple_GET_ITEM(tuple, i), &g->fields[i], g->name) < 0) return -1;
    }
    return 0;
}

static void release_group(Loop *s, const Group *g) {
    for (const Field *f = g->fields; f->name != NULL; f++) {
        char *at = (char *)s + f->offset;
        if (f->kind == OBJ) Py_CLEAR(*(PyObject **)at);
        if (f->kind == ARR && ((Buf *)at)->view.obj != NULL) {
            PyBuffer_Release(&((Buf *)at)->view);
            ((Buf *)at)->view.obj = NULL;
        }
    }
}

static const Group *group_named(const char *name) {
    for (const Group *g = GROUPS; g->name != NULL; g++)
        if (strcmp(g->name, name) == 0) return g;
    return NULL;
}

static int check(int ok, const char *what) {
    if (!ok) PyErr_Format(PyExc_ValueError, "compiled loop: %s", what);
    return ok ? 0 : -1;
}

/* The lengths and constant indices the loop relies on (run-time indices: run_block). */
static int check_config(const Loop *s) {
    int64_t ticks = s->t_ns.n, frames = s->lost.n;
    if (check(s->kinds.n == s->times.n && s->indices.n == s->times.n &&
              s->nsteps.n == s->times.n, "schedule arrays of unequal lengths") < 0 ||
        check(s->frame_for_tick.n == ticks, "frame_for_tick must have one entry per tick") < 0 ||
        check(s->noise.n == 3 * frames, "noise must be (frames, 3)") < 0 ||
        check(s->cap_x.n == frames && s->cap_y.n == frames && s->cap_yaw.n == frames &&
              s->cap_valid.n == frames && s->cap_present.n == frames,
              "capture buffers must have one entry per frame") < 0 ||
        check(s->qfree.n == 7, "qfree must be the free joint's 7 qpos") < 0 ||
        check(0 <= s->left_dof && s->left_dof < s->qvel.n && 0 <= s->right_dof &&
              s->right_dof < s->qvel.n, "wheel dof outside qvel") < 0 ||
        check(0 <= s->act_left && s->act_left < s->ctrl.n && 0 <= s->act_right &&
              s->act_right < s->ctrl.n, "wheel actuator outside ctrl") < 0 ||
        check(s->warnings_seen.n == s->warnings.n, "warnings_seen must match warnings") < 0 ||
        check(s->period_ns > 0 && s->ns_per_s > 0, "clock units must be > 0") < 0)
        return -1;
    const Buf *cols[] = {&s->loop_period, &s->x, &s->y, &s->heading, &s->wl, &s->wr,
                         &s->range_meas, &s->rdot, &s->turn, &s->eta, &s->cmd_l, &s->cmd_r,
                         &s->inside, &s->breach, &s->frame_lost, &s->stale, &s->saturated,
                         &s->units_l, &s->units_r};
    for (size_t i = 0; i < sizeof cols / sizeof cols[0]; i++)
        if (check(cols[i]->n == ticks, "trace columns of unequal lengths") < 0) return -1;
    return 0;
}

static int wheels(Loop *s, double omega);

static void release_all(Loop *s) {
    for (const Group *g = GROUPS; g->name != NULL; g++) release_group(s, g);
}

static int Loop_init(Loop *self, PyObject *args, PyObject *Py_UNUSED(kwds)) {
    Py_ssize_t n = PyTuple_GET_SIZE(args), count = 0;
    while (GROUPS[count].name != NULL) count++;
    if (n != count) {
        PyErr_Format(PyExc_TypeError, "Loop takes %zd groups (LAYOUT), got %zd", count, n);
        return -1;
    }
    release_all(self);
    for (Py_ssize_t i = 0; i < count; i++)
        if (load_group(self, PyTuple_GET_ITEM(args, i), &GROUPS[i]) < 0) return -1;
    if (check_config(self) < 0) return -1;
    self->pos = 0;
    self->done = 0;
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
    if (wheels(self, 0.0) < 0)  /* before the first valid frame: straight ahead at V */
        return check(0, "the initial wheel command is not finite");
    return 0;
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
    const double *q = (const double *)s->qfree.view.buf; /* x, y, z, qw, qx, qy, qz */
    double qw = q[3], qx = q[4], qy = q[5], qz = q[6];
    *x = q[0];
    *y = q[1];
    *yaw = atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz));
}

static int warnings_changed(const Loop *s) {
    for (Py_ssize_t i = 0; i < s->warnings.n; i++) {
        if (AT(s->warnings, int32_t, i) != AT(s->warnings_seen, int32_t, i)) return 1;
    }
    return 0;
}

/* mujoco.mj_step(model, data, n): KheperaPhysics.step's call; -1 with an exception. */
static int step(Loop *s, int64_t n) {
    PyObject *count = PyLong_FromLongLong(n);
    if (count == NULL) return -1;
    PyObject *args[3] = {s->model, s->data, count};
    PyObject *res = PyObject_Vectorcall(s->mj_step, args, 3, NULL);
    Py_DECREF(count);
    if (res == NULL) return -1;
    Py_DECREF(res);
    return 0;
}

/* MocapSensor.measure of frame n (0 <= n < frames, checked by the caller). */
static void capture(Loop *s, int64_t n) {
    double x, y, yaw;
    AT(s->cap_present, uint8_t, n) = 1;
    if (AT(s->lost, uint8_t, n)) {
        AT(s->cap_valid, uint8_t, n) = 0;
        AT(s->cap_x, double, n) = AT(s->cap_y, double, n) = AT(s->cap_yaw, double, n) = NAN;
        return;
    }
    pose(s, &x, &y, &yaw);
    const double *d = (const double *)s->noise.view.buf + 3 * n;
    AT(s->cap_valid, uint8_t, n) = 1;
    AT(s->cap_x, double, n) = x + d[0];
    AT(s->cap_y, double, n) = y + d[1];
    AT(s->cap_yaw, double, n) = remainder(yaw + d[2], s->two_pi);
}

/* ------------------------------------------------------------------------- the controller */

/* unicycle_to_wheels(speed, omega); -1 when omega is not finite (Python's round would raise). */
static int wheels(Loop *s, double omega) {
    double half = 0.5 * omega * s->wheel_base;
    double lf = (s->speed - half) / s->unit_mps, rf = (s->speed + half) / s->unit_mps;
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

/* blf.blf_range_only_scalar: 0, or 1 for a non-finite input, -1 with an exception. */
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
    double w = V / r * (1.0 - sn) - s->k_v * q / r + s->kappa * c / gap;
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

/* CircumnavigationController.tick with frame f (-1: none; -1 <= f < frames, checked by the
 * caller); 0, LAW_INPUT (fail_* set, state untouched), -1 error. */
static int tick(Loop *s, int64_t now_ns, int64_t f, int64_t *lost) {
    *lost = 0;
    int present = f >= 0 && AT(s->cap_present, uint8_t, f);
    if (present) AT(s->cap_present, uint8_t, f) = 0; /* frames.pop(f) */
    if (present && f != s->last_frame) {
        if (!AT(s->cap_valid, uint8_t, f)) {
            s->last_frame = f;
            *lost = 1;
        } else {
            int64_t stamp_ns = s->frame_clock ? f * s->period_ns : now_ns;
            double now_s = (double)stamp_ns / s->ns_per_s, r, rdot, period;
            if (call2(s->hypot, AT(s->cap_x, double, f) - s->tx,
                      AT(s->cap_y, double, f) - s->ty, &r) < 0)
                return -1;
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

/* TraceWriter.row k (0 <= k < ticks, checked by the caller); under the watchdog the
 * controller's stop command (drive.STOP as the controller holds it). */
static void row(Loop *s, int64_t k, int64_t t_ns, int64_t lost) {
    double now_s = (double)t_ns / s->ns_per_s;
    int wd = (int)s->watchdog;
    AT(s->t_ns, int64_t, k) = t_ns;
    AT(s->loop_period, double, k) = now_s - s->previous_s;
    s->previous_s = now_s;
    pose(s, &AT(s->x, double, k), &AT(s->y, double, k), &AT(s->heading, double, k));
    AT(s->wl, double, k) = AT(s->qvel, double, s->left_dof) * s->wheel_radius;
    AT(s->wr, double, k) = AT(s->qvel, double, s->right_dof) * s->wheel_radius;
    AT(s->range_meas, double, k) = s->held_r;
    AT(s->rdot, double, k) = s->held_rdot;
    AT(s->turn, double, k) = wd ? 0.0 : s->omega;
    AT(s->eta, double, k) = s->held_eta;
    AT(s->inside, uint8_t, k) = (uint8_t)s->held_inside;
    AT(s->breach, uint8_t, k) = (uint8_t)s->held_breach;
    AT(s->frame_lost, uint8_t, k) = (uint8_t)lost;
    AT(s->stale, uint8_t, k) = (uint8_t)wd;
    AT(s->cmd_l, double, k) = wd ? s->stop_lm : s->cmd_lm;
    AT(s->cmd_r, double, k) = wd ? s->stop_rm : s->cmd_rm;
    AT(s->saturated, uint8_t, k) = (uint8_t)(wd ? s->stop_sat : s->cmd_sat);
    AT(s->units_l, int32_t, k) = (int32_t)(wd ? s->stop_lu : s->cmd_lu);
    AT(s->units_r, int32_t, k) = (int32_t)(wd ? s->stop_ru : s->cmd_ru);
    s->rows = k + 1;
    s->last_t_ns = t_ns;
}

/* ------------------------------------------------------------------------- the loop */

static PyObject *out_of_range(const char *what, int64_t p, int64_t value) {
    PyErr_Format(PyExc_IndexError, "compiled loop: event %lld: %s %lld out of range",
                 (long long)p, what, (long long)value);
    return NULL;
}

static PyObject *Loop_run_block(Loop *self, PyObject *arg) {
    int64_t flush_ns = (int64_t)PyLong_AsLongLong(arg);
    if (flush_ns == -1 && PyErr_Occurred()) return NULL;
    Loop *s = self;
    if (s->times.view.obj == NULL) return check(0, "not configured"), NULL;
    const int64_t ticks = s->t_ns.n, frames = s->lost.n;
    while (s->pos < s->times.n) {
        int64_t p = s->pos, n = AT(s->nsteps, int64_t, p), t = AT(s->times, int64_t, p);
        int64_t i = AT(s->indices, int64_t, p), kind = AT(s->kinds, int64_t, p);
        if (n < 0) return out_of_range("nsteps", p, n);
        if (n) {
            if (step(s, n) < 0) return NULL;
            s->done += n;
            if (warnings_changed(s)) {  /* the run ends here: this call is not resumed */
                s->fail_nstep = n;
                return PyLong_FromLong(DIVERGED);
            }
        }
        if (kind == TICK) {
            if (i < 0 || i >= ticks) return out_of_range("tick", p, i);
            int64_t f = AT(s->frame_for_tick, int64_t, i), lost;
            if (f < -1 || f >= frames) return out_of_range("frame", p, f);
            int status = tick(s, t, f, &lost);
            if (status < 0) return NULL;
            if (status == LAW_INPUT) return PyLong_FromLong(LAW_INPUT);
            row(s, i, t, lost);
            s->pos = p + 1;
            if (t >= flush_ns) return PyLong_FromLong(BLOCK_DONE);
            continue;
        }
        if (kind == COMMAND) { /* tick i's command, as its row holds it (set_wheel_speeds) */
            if (i < 0 || i >= s->rows) return out_of_range("command of tick", p, i);
            AT(s->ctrl, double, s->act_left) = AT(s->cmd_l, double, i) / s->wheel_radius;
            AT(s->ctrl, double, s->act_right) = AT(s->cmd_r, double, i) / s->wheel_radius;
        } else if (kind == CAPTURE) {
            if (i < 0 || i >= frames) return out_of_range("capture of frame", p, i);
            capture(s, i);
        } else {
            return out_of_range("event kind", p, kind);
        }
        s->pos = p + 1;
    }
    return PyLong_FromLong(RUN_DONE);
}

static void Loop_dealloc(Loop *self) {
    release_all(self);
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
    .tp_doc = "Loop(schedule, mocap, physics, controller, law, drive, trace): one run's closed "
              "loop; each argument a tuple laid out as LAYOUT[name] (glue.py builds them).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Loop_init,
    .tp_dealloc = (destructor)Loop_dealloc,
    .tp_methods = Loop_methods,
    .tp_members = Loop_members,
};

/* ------------------------------------------------------------------------- probes
 * Each piece above called alone, for tests/test_compiled_parity.py: the function-by-function
 * parity with the Python it mirrors (as MJX tests itself against MuJoCo). */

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
    s.qfree.view.buf = q;
    pose(&s, &x, &y, &yaw);
    return Py_BuildValue("(ddd)", x, y, yaw);
}

/* probe_capture(qfree7, (dx, dy, dyaw), lost, two_pi) -> (valid, x, y, yaw) */
static PyObject *probe_capture(PyObject *Py_UNUSED(m), PyObject *args) {
    double q[7], d[3], cx, cy, cyaw, two_pi;
    int lost_in;
    uint8_t lost, valid, present;
    if (!PyArg_ParseTuple(args, "(ddddddd)(ddd)pd", &q[0], &q[1], &q[2], &q[3], &q[4], &q[5],
                          &q[6], &d[0], &d[1], &d[2], &lost_in, &two_pi))
        return NULL;
    lost = (uint8_t)lost_in;
    Loop s = {0};
    s.qfree.view.buf = q;
    s.noise.view.buf = d;
    s.two_pi = two_pi;
    Buf *one[] = {&s.lost, &s.cap_x, &s.cap_y, &s.cap_yaw, &s.cap_valid, &s.cap_present};
    void *at[] = {&lost, &cx, &cy, &cyaw, &valid, &present};
    size_t sizes[] = {1, 8, 8, 8, 1, 1};
    for (int i = 0; i < 6; i++) {
        one[i]->view.buf = at[i];
        one[i]->stride = (Py_ssize_t)sizes[i];
        one[i]->n = 1;
    }
    capture(&s, 0);
    return Py_BuildValue("(Oddd)", valid ? Py_True : Py_False, cx, cy, cyaw);
}

/* A Loop on the stack holding one group (the probes'); released by release_group. */
static int probe_load(Loop *s, const char *name, PyObject *tuple) {
    const Group *g = group_named(name);
    if (load_group(s, tuple, g) < 0) {
        release_group(s, g);
        return -1;
    }
    return 0;
}

/* probe_wheels(drive, omega) -> (left_units, right_units, left_mps, right_mps, saturated),
 * or None where the Python conversion raises (a non-finite omega). */
static PyObject *probe_wheels(PyObject *Py_UNUSED(m), PyObject *args) {
    PyObject *drive;
    double omega;
    if (!PyArg_ParseTuple(args, "O!d", &PyTuple_Type, &drive, &omega)) return NULL;
    Loop s = {0};
    if (probe_load(&s, "drive", drive) < 0) return NULL;
    int status = wheels(&s, omega);
    release_group(&s, group_named("drive"));
    if (status < 0) Py_RETURN_NONE;
    return Py_BuildValue("(LLddO)", (long long)s.cmd_lu, (long long)s.cmd_ru, s.cmd_lm, s.cmd_rm,
                         s.cmd_sat ? Py_True : Py_False);
}

/* probe_law(law, r, rdot) -> (omega, eta, inside, breach), or None where the Python law
 * raises (a non-finite input). */
static PyObject *probe_law(PyObject *Py_UNUSED(m), PyObject *args) {
    PyObject *law;
    double r, rdot, omega = NAN, e = NAN;
    int64_t inside = 0, breach = 0;
    if (!PyArg_ParseTuple(args, "O!dd", &PyTuple_Type, &law, &r, &rdot)) return NULL;
    Loop s = {0};
    if (probe_load(&s, "law", law) < 0) return NULL;
    int status = blf_range_only(&s, r, rdot, &omega, &e, &inside, &breach);
    release_group(&s, group_named("law"));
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

/* LAYOUT: {group: (field, ...)} in the order Loop takes them. */
static PyObject *layout(void) {
    PyObject *out = PyDict_New();
    for (const Group *g = GROUPS; out != NULL && g->name != NULL; g++) {
        Py_ssize_t count = 0;
        while (g->fields[count].name != NULL) count++;
        PyObject *names = PyTuple_New(count);
        for (Py_ssize_t i = 0; names != NULL && i < count; i++) {
            PyObject *name = PyUnicode_FromString(g->fields[i].name);
            if (name == NULL) Py_CLEAR(names);
            else PyTuple_SET_ITEM(names, i, name);
        }
        if (names == NULL || PyDict_SetItemString(out, g->name, names) < 0) Py_CLEAR(out);
        Py_XDECREF(names);
    }
    return out;
}

PyMODINIT_FUNC PyInit__loop(void) {
    if (PyType_Ready(&LoopType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    PyObject *groups = layout();
    if (groups == NULL || PyModule_AddObject(m, "LAYOUT", groups) < 0) {
        Py_XDECREF(groups);
        Py_DECREF(m);
        return NULL;
    }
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
