/* quadcosim.controller.laws._cascade: the CPython face of cascade.c (a thin wrapper: the law
 * itself has no Python in it). See quadcosim.controller.laws.native for its use. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <string.h>

#include "cascade.h"
#include "cascade_api.h"

typedef struct {
    PyObject_HEAD
    qc_cascade c;
    double out[11];
    double achieved[4];
    int clipped[4];
} CascadeObject;

static int doubles_of(PyObject *seq, double *out, Py_ssize_t n, const char *what)
{
    PyObject *fast = PySequence_Fast(seq, what);
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd numbers expected, got %zd", what, n, PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PySequence_Fast_GET_ITEM(fast, i);
        out[i] = PyFloat_CheckExact(item) ? PyFloat_AS_DOUBLE(item) : PyFloat_AsDouble(item);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static int dict_doubles(PyObject *spec, const char *key, double *out, Py_ssize_t n)
{
    PyObject *v = PyDict_GetItemString(spec, key);
    if (v == NULL) {
        PyErr_Format(PyExc_KeyError, "cascade spec has no %s", key);
        return -1;
    }
    return doubles_of(v, out, n, key);
}

static int dict_long(PyObject *spec, const char *key, long long *out)
{
    PyObject *v = PyDict_GetItemString(spec, key);
    if (v == NULL) {
        PyErr_Format(PyExc_KeyError, "cascade spec has no %s", key);
        return -1;
    }
    *out = PyLong_AsLongLong(v);
    return *out == -1 && PyErr_Occurred() ? -1 : 0;
}

/* set_constants(spec): the laws' constants (position axes and limits, inner loop, mixer) */
static PyObject *Cascade_set_constants(CascadeObject *self, PyObject *spec)
{
    qc_cascade *c = &self->c;
    double axes[24], lim[7], mixer[3], v;
    long long ll;
    if (!PyDict_Check(spec))
        return PyErr_Format(PyExc_TypeError, "set_constants(spec: dict)");
    if (dict_doubles(spec, "axes", axes, 24) < 0 || dict_doubles(spec, "limits", lim, 7) < 0
        || dict_doubles(spec, "mixer", mixer, 3) < 0 || dict_long(spec, "inner", &ll) < 0)
        return NULL;
    for (int a = 0; a < 3; a++) {
        qc_axis *x = &c->pos.axis[a];
        double *k = axes + 8 * a;
        x->k1 = k[0];
        x->k2 = k[1];
        x->c1 = k[2];
        x->c2 = k[3];
        x->ke = k[4];
        x->kv = k[5];
        x->ki = k[6];
        x->vmax = k[7];
    }
    c->pos.m = lim[0];
    c->pos.g = lim[1];
    c->pos.sin_tilt = lim[2];
    c->pos.cos_tilt = lim[3];
    c->pos.thrust_min = lim[4];
    c->pos.thrust_max = lim[5];
    c->pos.integral_limit = lim[6];
    c->b = mixer[0];
    c->d = mixer[1];
    c->omega_max = mixer[2];
    c->inner = (int)ll;
    if (c->inner == QC_INNER_BACKSTEPPING) {
        double m[8], al[6];
        if (dict_doubles(spec, "model", m, 8) < 0 || dict_doubles(spec, "alpha", al, 6) < 0 || dict_long(spec, "gyro", &ll) < 0)
            return NULL;
        c->bs.a1 = m[0];
        c->bs.a2 = m[1];
        c->bs.a3 = m[2];
        c->bs.a4 = m[3];
        c->bs.a5 = m[4];
        c->bs.b1 = m[5];
        c->bs.b2 = m[6];
        c->bs.b3 = m[7];
        memcpy(c->bs.alpha, al, sizeof al);
        c->bs.gyro_compensation = (int)ll;
        c->feeds_omega_r = 1;
    } else if (c->inner == QC_INNER_ANFIS) {
        PyObject *channels = PyDict_GetItemString(spec, "channels");
        if (channels == NULL || !PyTuple_Check(channels) || PyTuple_GET_SIZE(channels) != 3)
            return PyErr_Format(PyExc_ValueError, "cascade spec: channels must be three (mf1, mf2, rows)");
        if (dict_doubles(spec, "anfis_limits", c->anfis.limits, 3) < 0)
            return NULL;
        for (int k = 0; k < 3; k++) {
            PyObject *ch = PyTuple_GET_ITEM(channels, k), *mf1, *mf2, *rows;
            Py_ssize_t n;
            if (!PyTuple_Check(ch) || PyTuple_GET_SIZE(ch) != 3)
                return PyErr_Format(PyExc_ValueError, "cascade spec: a channel is (mf1, mf2, rows)");
            mf1 = PyTuple_GET_ITEM(ch, 0);
            mf2 = PyTuple_GET_ITEM(ch, 1);
            rows = PyTuple_GET_ITEM(ch, 2);
            n = PySequence_Size(mf1);
            if (n < 1 || n > QC_ANFIS_MAX_MF || PySequence_Size(mf2) != n || PySequence_Size(rows) != n)
                return PyErr_Format(PyExc_ValueError, "cascade spec: 1..%d MFs per input, the same for both", QC_ANFIS_MAX_MF);
            c->anfis.ch[k].n = (int)n;
            for (Py_ssize_t j = 0; j < n; j++) {
                PyObject *a = PySequence_GetItem(mf1, j), *b = PySequence_GetItem(mf2, j), *row = PySequence_GetItem(rows, j);
                int bad = a == NULL || b == NULL || row == NULL || doubles_of(a, c->anfis.ch[k].mf1[j], 3, "mf") < 0
                          || doubles_of(b, c->anfis.ch[k].mf2[j], 3, "mf") < 0 || PySequence_Size(row) != n;
                for (Py_ssize_t i = 0; !bad && i < n; i++) {
                    PyObject *cell = PySequence_GetItem(row, i);
                    bad = cell == NULL || doubles_of(cell, c->anfis.ch[k].rows[j][i], 3, "rule") < 0;
                    Py_XDECREF(cell);
                }
                Py_XDECREF(a);
                Py_XDECREF(b);
                Py_XDECREF(row);
                if (bad) {
                    if (!PyErr_Occurred())
                        PyErr_SetString(PyExc_ValueError, "cascade spec: a rule row is n (p, q, r)");
                    return NULL;
                }
            }
        }
        c->feeds_omega_r = 0;
    } else {
        return PyErr_Format(PyExc_ValueError, "cascade spec: unknown inner loop %d", c->inner);
    }
    if (dict_long(spec, "outer_divisor", &ll) < 0)
        return NULL;
    if (ll < 1)
        return PyErr_Format(PyExc_ValueError, "outer_divisor must be >= 1");
    c->outer_divisor = (int)ll;
    (void)v;
    Py_RETURN_NONE;
}

static int Cascade_init(CascadeObject *self, PyObject *args, PyObject *kwds)
{
    PyObject *spec, *r;
    (void)kwds;
    if (!PyArg_ParseTuple(args, "O!", &PyDict_Type, &spec))
        return -1;
    memset(&self->c, 0, sizeof self->c);
    r = Cascade_set_constants(self, spec);
    if (r == NULL)
        return -1;
    Py_DECREF(r);
    return 0;
}

/* step(state13, ref11, dt) -> the 11 floats of Cascade.step_floats, or None (run the reference) */
static PyObject *Cascade_step(CascadeObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double s[13], ref[11], dt;
    PyObject *t;
    if (nargs != 3)
        return PyErr_Format(PyExc_TypeError, "step(state, ref, dt)");
    if (doubles_of(args[0], s, 13, "state") < 0 || doubles_of(args[1], ref, 11, "reference") < 0) {
        PyErr_Clear(); /* not 13 and 11 numbers: the reference says what is wrong */
        Py_RETURN_NONE;
    }
    dt = PyFloat_AsDouble(args[2]);
    if (dt == -1.0 && PyErr_Occurred()) {
        PyErr_Clear();
        Py_RETURN_NONE;
    }
    if (qc_cascade_step(&self->c, s, ref, dt, self->out) != QC_CASCADE_OK)
        Py_RETURN_NONE;
    t = PyTuple_New(11);
    if (t == NULL)
        return NULL;
    for (int i = 0; i < 11; i++) {
        PyObject *f = PyFloat_FromDouble(self->out[i]);
        if (f == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, f);
    }
    return t;
}

/* mixer() -> (achieved U1..U4, thrust, roll, pitch, yaw clipped) of the last step (MixerOutput) */
static PyObject *Cascade_mixer(CascadeObject *self, PyObject *unused)
{
    double *o = self->out, w[4];
    (void)unused;
    qc_mix_plus_full(o[3], o[4], o[5], o[6], self->c.b, self->c.d, self->c.omega_max, w, self->achieved, self->clipped);
    return Py_BuildValue("((dddd)NNNN)", self->achieved[0], self->achieved[1], self->achieved[2], self->achieved[3],
                         PyBool_FromLong(self->clipped[0]), PyBool_FromLong(self->clipped[1]), PyBool_FromLong(self->clipped[2]),
                         PyBool_FromLong(self->clipped[3]));
}

/* get_state() -> (integral3, sat5, omega_r, clamped, count, held7 or None) */
static PyObject *Cascade_get_state(CascadeObject *self, PyObject *unused)
{
    qc_cascade *c = &self->c;
    PyObject *held;
    (void)unused;
    if (c->held_valid)
        held = Py_BuildValue("(ddddddd)", c->held[0], c->held[1], c->held[2], c->held[3], c->held[4], c->held[5], c->held[6]);
    else {
        held = Py_None;
        Py_INCREF(held);
    }
    if (held == NULL)
        return NULL;
    return Py_BuildValue("((ddd)(NNNNN)dLLN)", c->pos.integral[0], c->pos.integral[1], c->pos.integral[2],
                         PyBool_FromLong(c->pos.sat[0]), PyBool_FromLong(c->pos.sat[1]), PyBool_FromLong(c->pos.sat[2]),
                         PyBool_FromLong(c->pos.sat[3]), PyBool_FromLong(c->pos.sat[4]), c->bs.omega_r, c->anfis.clamped,
                         c->count, held);
}

static PyObject *Cascade_set_state(CascadeObject *self, PyObject *args)
{
    qc_cascade *c = &self->c;
    PyObject *integral, *sat, *held;
    double omega_r, v[7];
    long long clamped, count;
    if (!PyArg_ParseTuple(args, "OOdLLO", &integral, &sat, &omega_r, &clamped, &count, &held))
        return NULL;
    if (doubles_of(integral, c->pos.integral, 3, "integral") < 0)
        return NULL;
    if (PySequence_Size(sat) != 5)
        return PyErr_Format(PyExc_ValueError, "sat: five flags");
    for (int i = 0; i < 5; i++) {
        PyObject *f = PySequence_GetItem(sat, i);
        int b;
        if (f == NULL)
            return NULL;
        b = PyObject_IsTrue(f);
        Py_DECREF(f);
        if (b < 0)
            return NULL;
        c->pos.sat[i] = b;
    }
    if (held == Py_None) {
        c->held_valid = 0;
    } else {
        if (doubles_of(held, v, 7, "held") < 0)
            return NULL;
        memcpy(c->held, v, sizeof v);
        c->held_valid = 1;
    }
    c->bs.omega_r = omega_r;
    c->anfis.clamped = clamped;
    c->count = count;
    Py_RETURN_NONE;
}

static PyMethodDef Cascade_methods[] = {
    {"step", (PyCFunction)(void (*)(void))Cascade_step, METH_FASTCALL, "step(state, ref, dt): Cascade.step_floats, or None"},
    {"mixer", (PyCFunction)Cascade_mixer, METH_NOARGS, "The last step's mixer result: (achieved, 4 clip flags)"},
    {"get_state", (PyCFunction)Cascade_get_state, METH_NOARGS, "(integral, sat, omega_r, clamped, count, held)"},
    {"set_state", (PyCFunction)Cascade_set_state, METH_VARARGS, "set_state(integral, sat, omega_r, clamped, count, held)"},
    {"set_constants", (PyCFunction)Cascade_set_constants, METH_O, "set_constants(spec): the laws' constants"},
    {NULL},
};

static PyTypeObject CascadeType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "quadcosim.controller.laws._cascade.Cascade",
    .tp_basicsize = sizeof(CascadeObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Cascade(spec): one vehicle's cascade in plain C (see quadcosim.controller.laws.native)",
    .tp_init = (initproc)Cascade_init,
    .tp_new = PyType_GenericNew,
    .tp_methods = Cascade_methods,
};

/* mix_plus(u1, u2, u3, u4, b, d, omega_max) -> (w1, w2, w3, w4): mixer.mix_plus_values's speeds */
static PyObject *mix_plus(PyObject *m, PyObject *args)
{
    double u[4], b, d, om, w[4];
    (void)m;
    if (!PyArg_ParseTuple(args, "ddddddd", &u[0], &u[1], &u[2], &u[3], &b, &d, &om))
        return NULL;
    qc_mix_plus(u[0], u[1], u[2], u[3], b, d, om, w);
    return Py_BuildValue("(dddd)", w[0], w[1], w[2], w[3]);
}

static PyMethodDef methods[] = {
    {"mix_plus", mix_plus, METH_VARARGS, "mix_plus(u1, u2, u3, u4, b, d, omega_max): the plus mixer's rotor speeds"},
    {NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "quadcosim.controller.laws._cascade",
    "One vehicle's control cascade in plain C, with this thin CPython wrapper (see quadcosim.controller.laws.native)", -1,
    methods, NULL, NULL, NULL, NULL,
};

/* What the other compiled modules take from this one (see cascade_api.h): the qc_cascade of a
 * Cascade object, so that a team's compiled step flies the very state the object holds. */
static qc_cascade *cascade_state(PyObject *obj)
{
    if (!PyObject_TypeCheck(obj, &CascadeType)) {
        PyErr_Format(PyExc_TypeError, "expected a compiled Cascade (quadcosim.controller.laws._cascade.Cascade), got %.100s",
                     Py_TYPE(obj)->tp_name);
        return NULL;
    }
    return &((CascadeObject *)obj)->c;
}

static qc_cascade_api api = {QC_CASCADE_API_VERSION, cascade_state, qc_cascade_step};

PyMODINIT_FUNC PyInit__cascade(void)
{
    PyObject *mod, *capsule;
    if (PyType_Ready(&CascadeType) < 0)
        return NULL;
    mod = PyModule_Create(&module);
    if (mod == NULL)
        return NULL;
    Py_INCREF(&CascadeType);
    if (PyModule_AddObject(mod, "Cascade", (PyObject *)&CascadeType) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    capsule = PyCapsule_New(&api, QC_CASCADE_CAPSULE, NULL);
    if (capsule == NULL || PyModule_AddObject(mod, "_C_API", capsule) < 0) {
        Py_XDECREF(capsule);
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
