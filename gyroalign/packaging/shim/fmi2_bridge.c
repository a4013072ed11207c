/* FMI 2.0 co-simulation to Python: our replacement for pythonfmu's binary.
 *
 * Loaded by fmi2_loader.c (the FMU's <modelIdentifier>.so) once a libpython is
 * in the process's global scope; written from the FMI 2.0 standard. The FMUs
 * stay pythonfmu slaves built by pythonfmu's builder: the slave class in
 * resources/ is a pythonfmu Fmi2Slave (components/common/fmu_adapter.py,
 * CoreSlave), and this file drives it. Why not the stock binary (pythonfmu
 * 0.7.0, the newest release):
 *   - its interpreter finalisation reads memory an exit handler already freed:
 *     hosts abort at exit (the FMU Compliance Checker, plain fmpy scripts);
 *   - it passes the FMU's messages to the host's logger as printf format
 *     strings: a '%' in a parameter value crashed fmusim and fmpy;
 *   - it cannot return fmi2Error (exceptions become fmi2Fatal), ignores the
 *     Python side's statuses, and enforces no state machine;
 *   - it needs libpython preloaded by the host;
 *   - each get/set enters Python (1.4-1.9 us a call).
 *
 * Design:
 *   Interpreter: a running one (Python hosts) is used as it is. Otherwise one
 *   is started, isolated from the host's environment (PyConfig isolated: no
 *   PYTHONHOME/PYTHONPATH, no user site), with the home and sys.path recorded
 *   at build time, no signal handlers; and it is never finalised: numpy cannot
 *   be re-initialised in one process, and finalising at exit is what crashed
 *   the stock binary. The process's exit simply ends it.
 *   Values: every Real/Integer/Boolean of the slave lives in its float64 array
 *   `_v` (by value reference); the bridge holds that buffer and does
 *   fmi2Get/Set of numbers in C, checking type and causality from the slave's
 *   `_table` (one byte per variable: type | causality << 2) without the GIL.
 *   Strings, initialisation, steps and FMU states call the slave's methods
 *   (`_exit_init`, `_step` return an fmi2Status).
 *   State machine (FMI 2.0 §4.2.4): instantiated -> (setupExperiment)
 *   -> initialisation mode -> stepComplete -> terminated; an fmi2Error puts
 *   the instance in the error state, where only get, getStatus, setFMUstate,
 *   reset and free are allowed. A fixed parameter can be set only before
 *   leaving initialisation mode, an input until terminate, an output or local
 *   never. doStep's discard (an input out of range) leaves the state
 *   unchanged, so the next good input continues the run.
 *   Logging: the slave's messages (its log_queue) and the bridge's own reach
 *   the host's logger after every call as text, never as a format string
 *   (fmi2_log_text: '%' doubled, no arguments). Warnings and worse always;
 *   lower ones only with logging on.
 *   FMU state: the slave's pickled state plus the bridge's state machine state.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_api.h"

#define EXPORT __attribute__((visibility("default")))

enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING };
enum { C_PARAMETER, C_INPUT, C_OUTPUT, C_LOCAL };
typedef enum { S_INSTANTIATED, S_INIT, S_STEP, S_TERMINATED, S_ERROR } State;
static const char *const STATE_NAME[] = {"instantiated", "initialization mode", "step complete", "terminated",
                                         "error"};
static const char *const TYPE_NAME[] = {"Real", "Integer", "Boolean", "String"};
static const char *const CAUSALITY_NAME[] = {"parameter", "input", "output", "local"};

typedef struct {
    char *name;
    fmi2CallbackFunctions host;
    int logging_on, visible;
    State state;
    double start, time; /* start time; end of the last successful step */
    char *resources;    /* the resources folder (a path) */
    PyObject *slave, *queue;
    Py_buffer values; /* the slave's _v */
    double *v;
    size_t n;
    unsigned char *table; /* per value reference: type | causality << 2 */
    char **names;
    PyObject *strings; /* the UTF-8 bytes handed out by the last fmi2GetString */
} Instance;

typedef struct { /* an FMU state: the slave's pickled state and ours */
    PyObject *slave;
    State state;
    double start, time;
} Snapshot;

/* -- logging ---------------------------------------------------------------------- */
static void emit(Instance *x, fmi2Status status, const char *category, const char *text)
{
    if (status >= fmi2Warning || x->logging_on)
        fmi2_log_text(&x->host, x->name, status, category, text);
}

static const char *category_of(fmi2Status s)
{
    static const char *const c[] = {"logAll", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                    "logStatusFatal", "logAll"};
    return c[s <= fmi2Pending ? s : fmi2Pending];
}

/* the bridge's own message; returns ``status`` */
static fmi2Status say(Instance *x, fmi2Status status, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static fmi2Status say(Instance *x, fmi2Status status, const char *fmt, ...)
{
    char text[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    emit(x, status, category_of(status), text);
    return status;
}

/* the slave's queued messages (pythonfmu LogMsg: status, category, msg), then clear the queue; GIL held */
static void drain(Instance *x)
{
    if (!x->queue || PyList_GET_SIZE(x->queue) == 0)
        return;
    Py_ssize_t n = PyList_GET_SIZE(x->queue);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *m = PyList_GET_ITEM(x->queue, i);
        PyObject *st = PyObject_GetAttrString(m, "status"), *cat = PyObject_GetAttrString(m, "category"),
                 *msg = PyObject_GetAttrString(m, "msg");
        long s = st ? PyLong_AsLong(st) : fmi2Error;
        const char *c = cat && PyUnicode_Check(cat) ? PyUnicode_AsUTF8(cat) : NULL;
        const char *t = msg && PyUnicode_Check(msg) ? PyUnicode_AsUTF8(msg) : NULL;
        if (s < fmi2OK || s > fmi2Pending)
            s = fmi2Error;
        PyErr_Clear();
        emit(x, (fmi2Status)s, c ? c : category_of((fmi2Status)s), t ? t : "(unreadable message)");
        Py_XDECREF(st);
        Py_XDECREF(cat);
        Py_XDECREF(msg);
    }
    PyList_SetSlice(x->queue, 0, n, NULL);
    PyErr_Clear();
}

/* a Python exception as an fmi2Error message naming ``what``; GIL held */
static fmi2Status python_error(Instance *x, const char *what)
{
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyObject *s = value ? PyObject_Str(value) : NULL;
    const char *tn = type ? ((PyTypeObject *)type)->tp_name : "error";
    const char *text = s ? PyUnicode_AsUTF8(s) : NULL;
    PyErr_Clear();
    say(x, fmi2Error, "%s: %s: %s: %s", x->name, what, tn, text ? text : "(no message)");
    Py_XDECREF(s);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    return fmi2Error;
}

/* -- the interpreter -------------------------------------------------------------- */
static pthread_once_t python_once = PTHREAD_ONCE_INIT;
static char python_failure[1024]; /* empty once an interpreter runs */

static void start_python(void)
{
    if (Py_IsInitialized())
        return;
    PyConfig config;
    PyConfig_InitIsolatedConfig(&config);
    config.install_signal_handlers = 0;
    config.site_import = 0; /* the recorded sys.path already holds what site added at build time */
    config.module_search_paths_set = 1;
    PyStatus st = PyConfig_SetBytesString(&config, &config.home, GA_PYTHON_HOME);
    for (const char *const *p = GA_PYTHON_PATH; *p && !PyStatus_Exception(st); p++) {
        wchar_t *w = Py_DecodeLocale(*p, NULL);
        st = w ? PyWideStringList_Append(&config.module_search_paths, w) : PyStatus_NoMemory();
        PyMem_RawFree(w);
    }
    if (!PyStatus_Exception(st))
        st = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (PyStatus_Exception(st)) {
        snprintf(python_failure, sizeof python_failure, "starting Python (home %s) failed in %s: %s", GA_PYTHON_HOME,
                 st.func ? st.func : "?", st.err_msg ? st.err_msg : "?");
        return;
    }
    PyEval_SaveThread(); /* release the GIL; every call takes it with PyGILState_Ensure */
}

/* -- the slave -------------------------------------------------------------------- */
static void unbind(Instance *x)
{
    if (x->v)
        PyBuffer_Release(&x->values);
    x->v = NULL;
    Py_CLEAR(x->queue);
    Py_CLEAR(x->slave);
    Py_CLEAR(x->strings);
    if (x->names)
        for (size_t i = 0; i < x->n; i++)
            free(x->names[i]);
    free(x->names);
    free(x->table);
    x->names = NULL;
    x->table = NULL;
    x->n = 0;
}

/* construct the slave and take its values buffer, table, names and log queue; GIL held */
static fmi2Status bind(Instance *x)
{
    PyObject *sys_path = PySys_GetObject("path"); /* borrowed */
    PyObject *dir = PyUnicode_DecodeFSDefault(x->resources);
    if (!sys_path || !dir)
        return python_error(x, "sys.path");
    int has = PySequence_Contains(sys_path, dir);
    if (has == 0)
        PyList_Insert(sys_path, 0, dir);
    Py_DECREF(dir);
    PyObject *mod = PyImport_ImportModule(GA_SLAVE_MODULE);
    if (!mod)
        return python_error(x, "import " GA_SLAVE_MODULE);
    PyObject *cls = PyObject_GetAttrString(mod, GA_MODEL_IDENTIFIER);
    Py_DECREF(mod);
    if (!cls)
        return python_error(x, "the slave class " GA_MODEL_IDENTIFIER);
    PyObject *args = PyTuple_New(0);
    PyObject *kw = Py_BuildValue("{s:s,s:N,s:O}", "instance_name", x->name, "resources",
                                 PyUnicode_DecodeFSDefault(x->resources), "visible", x->visible ? Py_True : Py_False);
    x->slave = args && kw ? PyObject_Call(cls, args, kw) : NULL;
    Py_XDECREF(args);
    Py_XDECREF(kw);
    Py_DECREF(cls);
    if (!x->slave)
        return python_error(x, "constructing the slave");
    x->queue = PyObject_GetAttrString(x->slave, "log_queue");
    PyObject *v = PyObject_GetAttrString(x->slave, "_v");
    PyObject *table = PyObject_GetAttrString(x->slave, "_table");
    PyObject *names = PyObject_GetAttrString(x->slave, "_names");
    fmi2Status s = fmi2OK;
    if (!x->queue || !PyList_Check(x->queue) || !v || !table || !PyBytes_Check(table) || !names ||
        !PyList_Check(names)) {
        s = PyErr_Occurred() ? python_error(x, "the slave's _v, _table, _names, log_queue")
                             : say(x, fmi2Error, "%s: the slave is not a gyroalign CoreSlave", x->name);
    } else if (PyObject_GetBuffer(v, &x->values, PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) < 0) {
        s = python_error(x, "the slave's _v buffer");
    } else {
        x->v = x->values.buf;
        x->n = (size_t)PyBytes_GET_SIZE(table);
        if (x->values.itemsize != 8 || strcmp(x->values.format ? x->values.format : "B", "d") ||
            (size_t)(x->values.len / 8) != x->n || (size_t)PyList_GET_SIZE(names) != x->n) {
            s = say(x, fmi2Error, "%s: the slave's _v (%zd bytes), _table (%zu) and _names disagree", x->name,
                    x->values.len, x->n);
        } else {
            x->table = malloc(x->n);
            x->names = calloc(x->n, sizeof *x->names);
            if (!x->table || !x->names)
                s = say(x, fmi2Error, "%s: out of memory", x->name);
            else {
                memcpy(x->table, PyBytes_AS_STRING(table), x->n);
                for (size_t i = 0; i < x->n && s == fmi2OK; i++) {
                    const char *nm = PyUnicode_AsUTF8(PyList_GET_ITEM(names, i));
                    if (!nm || !(x->names[i] = strdup(nm)))
                        s = python_error(x, "the slave's _names");
                }
            }
        }
    }
    Py_XDECREF(v);
    Py_XDECREF(table);
    Py_XDECREF(names);
    drain(x);
    return s;
}

/* call slave.<method>(args...) and return its fmi2Status (an int result; None = OK); GIL held */
static fmi2Status call(Instance *x, const char *method, PyObject *args)
{
    if (!args)
        return python_error(x, method);
    PyObject *f = PyObject_GetAttrString(x->slave, method);
    PyObject *r = f ? PyObject_Call(f, args, NULL) : NULL;
    Py_XDECREF(f);
    Py_DECREF(args);
    fmi2Status s = fmi2OK;
    if (!r)
        s = python_error(x, method);
    else if (PyLong_Check(r)) {
        long v = PyLong_AsLong(r);
        s = v >= fmi2OK && v <= fmi2Fatal ? (fmi2Status)v : fmi2Error;
    }
    Py_XDECREF(r);
    drain(x);
    return s;
}

/* -- state machine ---------------------------------------------------------------------- */
#define ALLOWED(...) (allowed_in(x->state, (State[]){__VA_ARGS__}, sizeof((State[]){__VA_ARGS__}) / sizeof(State)))
static int allowed_in(State s, const State *ok, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (ok[i] == s)
            return 1;
    return 0;
}

static fmi2Status refuse(Instance *x, const char *function)
{
    return say(x, fmi2Error, "%s: %s is not allowed in state '%s' (FMI 2.0 co-simulation state machine)", x->name,
               function, STATE_NAME[x->state]);
}

/* an fmi2Error from the model puts the instance in the error state */
static fmi2Status settle(Instance *x, fmi2Status s, State on_success)
{
    if (s >= fmi2Error)
        x->state = S_ERROR;
    else if (s <= fmi2Warning)
        x->state = on_success;
    return s;
}

#define INSTANCE Instance *x = (Instance *)c

/* -- life cycle ------------------------------------------------------------------------- */
static char *resource_path(const char *uri)
{
    /* file:///a/b, file:/a/b, file://localhost/a/b, or a plain path; %XX decoded */
    const char *p = uri;
    if (!strncmp(p, "file://localhost/", 17))
        p += 16;
    else if (!strncmp(p, "file:///", 8))
        p += 7;
    else if (!strncmp(p, "file:/", 6))
        p += 5;
    char *out = malloc(strlen(p) + 1), *o = out;
    if (!out)
        return NULL;
    for (; *p; p++) {
        unsigned hi, lo;
        if (p[0] == '%' && sscanf(p + 1, "%1x%1x", &hi, &lo) == 2) {
            *o++ = (char)(hi * 16 + lo);
            p += 2;
        } else
            *o++ = *p;
    }
    while (o > out + 1 && o[-1] == '/')
        o--;
    *o = '\0';
    return out;
}

static void destroy(Instance *x)
{
    if (!x)
        return;
    if (x->slave || x->v) {
        PyGILState_STATE g = PyGILState_Ensure();
        unbind(x);
        PyGILState_Release(g);
    }
    free(x->name);
    free(x->resources);
    free(x);
}

static fmi2Component instantiate FMI2_INSTANTIATE_PARAMS
{
    if (!functions)
        return NULL;
    Instance *x = calloc(1, sizeof *x);
    if (!x || !(x->name = strdup(instanceName ? instanceName : "?"))) {
        fmi2_log_text(functions, instanceName, fmi2Error, "logStatusError", "out of memory");
        free(x);
        return NULL;
    }
    x->host = *functions;
    x->logging_on = loggingOn;
    x->visible = visible;
    if (fmuType != fmi2CoSimulation) {
        say(x, fmi2Error, "%s: this FMU supports co-simulation only (fmuType %d)", x->name, (int)fmuType);
        goto fail;
    }
    if (!guid || strcmp(guid, GA_GUID)) {
        say(x, fmi2Error, "%s: GUID %s does not match the FMU's %s (modelDescription.xml from another build?)",
            x->name, guid ? guid : "(null)", GA_GUID);
        goto fail;
    }
    if (!resources || !(x->resources = resource_path(resources))) {
        say(x, fmi2Error, "%s: no fmuResourceLocation given (the FMU's Python code is in resources/)", x->name);
        goto fail;
    }
    pthread_once(&python_once, start_python);
    if (python_failure[0]) {
        say(x, fmi2Error, "%s: %s", x->name, python_failure);
        goto fail;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    fmi2Status s = bind(x);
    PyGILState_Release(g);
    if (s > fmi2Warning)
        goto fail;
    x->state = S_INSTANTIATED;
    return x;
fail:
    destroy(x);
    return NULL;
}

static void free_instance(fmi2Component c) { destroy((Instance *)c); }

static fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t nc, const fmi2String cat[])
{
    INSTANCE;
    (void)nc;
    (void)cat;
    x->logging_on = on;
    return fmi2OK;
}

static fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                                      fmi2Boolean stopDefined, fmi2Real stop)
{
    INSTANCE;
    if (!ALLOWED(S_INSTANTIATED))
        return refuse(x, "fmi2SetupExperiment");
    if (!isfinite(start) || (stopDefined && !(stop >= start)))
        return say(x, fmi2Error, "%s: fmi2SetupExperiment: start time %.17g, stop time %.17g: need a finite start "
                   "and stop >= start", x->name, start, stopDefined ? stop : NAN);
    PyGILState_STATE g = PyGILState_Ensure();
    fmi2Status s = call(x, "setup_experiment", Py_BuildValue("(dNN)", start,
                                                              stopDefined ? PyFloat_FromDouble(stop) : Py_NewRef(Py_None),
                                                              tolDefined ? PyFloat_FromDouble(tol) : Py_NewRef(Py_None)));
    PyGILState_Release(g);
    if (s <= fmi2Warning)
        x->start = x->time = start;
    return s;
}

/* a life-cycle call, allowed only in state ``from``: slave.<method>(Py_BuildValue(fmt, ...)), then
 * state ``to`` on success (the error state on fmi2Error) */
static fmi2Status transition(Instance *x, State from, State to, const char *fn, const char *method,
                             const char *fmt, ...)
{
    if (x->state != from)
        return refuse(x, fn);
    va_list ap;
    va_start(ap, fmt);
    PyGILState_STATE g = PyGILState_Ensure();
    fmi2Status s = call(x, method, Py_VaBuildValue(fmt, ap));
    PyGILState_Release(g);
    va_end(ap);
    return settle(x, s, to);
}

static fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return transition(c, S_INSTANTIATED, S_INIT, "fmi2EnterInitializationMode", "enter_initialization_mode", "()");
}

static fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return transition(c, S_INIT, S_STEP, "fmi2ExitInitializationMode", "_exit_init", "()");
}

static fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    INSTANCE;
    (void)noSetPrior;
    fmi2Status s = transition(x, S_STEP, S_STEP, "fmi2DoStep", "_step", "(dd)", t, h);
    if (s <= fmi2Warning)
        x->time = t + h;
    return s;
}

static fmi2Status fmi2Terminate(fmi2Component c)
{
    return transition(c, S_STEP, S_TERMINATED, "fmi2Terminate", "terminate", "()");
}

static fmi2Status fmi2Reset(fmi2Component c)
{
    INSTANCE;
    PyGILState_STATE g = PyGILState_Ensure();
    unbind(x);
    fmi2Status s = bind(x);
    PyGILState_Release(g);
    x->start = x->time = 0.0;
    return settle(x, s, S_INSTANTIATED);
}

/* -- variables ------------------------------------------------------------------------------ */
/* every value reference is a variable of ``type`` (and, to set, settable now); else fmi2Error naming it */
static fmi2Status check(Instance *x, const fmi2ValueReference vr[], size_t n, int type, int set, const char *fn)
{
    if (n && !vr)
        return say(x, fmi2Error, "%s: %s: NULL value reference array", x->name, fn);
    if (set && !ALLOWED(S_INSTANTIATED, S_INIT, S_STEP))
        return refuse(x, fn);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= x->n || (x->table[vr[i]] & 3) != type)
            return say(x, fmi2Error, "%s: %s: value reference %u is not a %s variable", x->name, fn, vr[i],
                       TYPE_NAME[type]);
        if (!set)
            continue;
        int causality = x->table[vr[i]] >> 2;
        if (causality == C_OUTPUT || causality == C_LOCAL)
            return say(x, fmi2Error, "%s: %s: %s %s cannot be set", x->name, fn, CAUSALITY_NAME[causality],
                       x->names[vr[i]]);
        if (causality == C_PARAMETER && x->state == S_STEP)
            return say(x, fmi2Error, "%s: %s: parameter %s is fixed: it can be set only before "
                       "fmi2ExitInitializationMode", x->name, fn, x->names[vr[i]]);
    }
    return fmi2OK;
}

#define GETTER(name, ctype, type, expr)                                                                   \
    static fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, ctype v[])           \
    {                                                                                                     \
        INSTANCE;                                                                                         \
        fmi2Status s = check(x, vr, n, type, 0, #name);                                                    \
        if (s != fmi2OK)                                                                                  \
            return s;                                                                                     \
        for (size_t i = 0; i < n; i++) {                                                                  \
            double d = x->v[vr[i]];                                                                       \
            v[i] = expr;                                                                                  \
        }                                                                                                 \
        return fmi2OK;                                                                                    \
    }
GETTER(fmi2GetReal, fmi2Real, T_REAL, d)
GETTER(fmi2GetInteger, fmi2Integer, T_INTEGER, (fmi2Integer)d)
GETTER(fmi2GetBoolean, fmi2Boolean, T_BOOLEAN, d != 0.0)

/* Integer and Boolean values are stored as they come (a Boolean 7 stays 7): the model checks the range */
#define SETTER(name, ctype, type)                                                                         \
    static fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, const ctype v[])     \
    {                                                                                                     \
        INSTANCE;                                                                                         \
        fmi2Status s = check(x, vr, n, type, 1, #name);                                                    \
        if (s != fmi2OK)                                                                                  \
            return s;                                                                                     \
        for (size_t i = 0; i < n; i++)                                                                    \
            x->v[vr[i]] = (double)v[i];                                                                   \
        return fmi2OK;                                                                                    \
    }
SETTER(fmi2SetReal, fmi2Real, T_REAL)
SETTER(fmi2SetInteger, fmi2Integer, T_INTEGER)
SETTER(fmi2SetBoolean, fmi2Boolean, T_BOOLEAN)

static PyObject *vr_list(const fmi2ValueReference vr[], size_t n)
{
    PyObject *l = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; l && i < n; i++)
        PyList_SET_ITEM(l, (Py_ssize_t)i, PyLong_FromUnsignedLong(vr[i]));
    return l;
}

static fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{
    INSTANCE;
    fmi2Status s = check(x, vr, n, T_STRING, 0, "fmi2GetString");
    if (s != fmi2OK)
        return s;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *f = PyObject_GetAttrString(x->slave, "get_string"), *l = vr_list(vr, n);
    PyObject *r = f && l ? PyObject_CallOneArg(f, l) : NULL;
    Py_XDECREF(f);
    Py_XDECREF(l);
    Py_CLEAR(x->strings);
    x->strings = PyList_New((Py_ssize_t)n);
    if (!r || !x->strings || !PyList_Check(r) || (size_t)PyList_GET_SIZE(r) != n)
        s = PyErr_Occurred() ? python_error(x, "get_string") : say(x, fmi2Error, "%s: get_string failed", x->name);
    for (size_t i = 0; s == fmi2OK && i < n; i++) {
        PyObject *b = PyUnicode_AsUTF8String(PyList_GET_ITEM(r, (Py_ssize_t)i));
        if (!b)
            s = python_error(x, "get_string");
        else {
            PyList_SET_ITEM(x->strings, (Py_ssize_t)i, b); /* kept until the next call */
            v[i] = PyBytes_AS_STRING(b);
        }
    }
    Py_XDECREF(r);
    drain(x);
    PyGILState_Release(g);
    return s;
}

static fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{
    INSTANCE;
    fmi2Status s = check(x, vr, n, T_STRING, 1, "fmi2SetString");
    if (s != fmi2OK)
        return s;
    for (size_t i = 0; i < n; i++)
        if (!v[i])
            return say(x, fmi2Error, "%s: fmi2SetString: NULL string for %s", x->name, x->names[vr[i]]);
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *values = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; values && i < n; i++) {
        PyObject *u = PyUnicode_DecodeUTF8(v[i], (Py_ssize_t)strlen(v[i]), "replace");
        PyList_SET_ITEM(values, (Py_ssize_t)i, u ? u : Py_NewRef(Py_None));
    }
    s = call(x, "set_string", values ? Py_BuildValue("(NN)", vr_list(vr, n), values) : NULL);
    PyGILState_Release(g);
    return s;
}

/* -- FMU state ---------------------------------------------------------------------------------- */
static fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    INSTANCE;
    if (!state)
        return say(x, fmi2Error, "%s: fmi2GetFMUstate: NULL state pointer", x->name);
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *f = PyObject_GetAttrString(x->slave, "_get_fmu_state");
    PyObject *b = f ? PyObject_CallNoArgs(f) : NULL;
    Py_XDECREF(f);
    fmi2Status s = fmi2OK;
    if (!b)
        s = python_error(x, "_get_fmu_state");
    else if (!PyBytes_Check(b) || PyBytes_GET_SIZE(b) == 0)
        s = say(x, fmi2Error, "%s: fmi2GetFMUstate failed (see the previous message)", x->name);
    Snapshot *snap = *state ? (Snapshot *)*state : calloc(1, sizeof *snap);
    if (s == fmi2OK && !snap)
        s = say(x, fmi2Error, "%s: fmi2GetFMUstate: out of memory", x->name);
    if (s == fmi2OK) {
        Py_XSETREF(snap->slave, Py_NewRef(b));
        snap->state = x->state;
        snap->start = x->start;
        snap->time = x->time;
        *state = snap;
    } else if (!*state)
        free(snap);
    Py_XDECREF(b);
    drain(x);
    PyGILState_Release(g);
    return s;
}

static fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    INSTANCE;
    Snapshot *snap = state;
    if (!snap || !snap->slave)
        return say(x, fmi2Error, "%s: fmi2SetFMUstate: not a state of this FMU", x->name);
    PyGILState_STATE g = PyGILState_Ensure();
    fmi2Status s = call(x, "_set_fmu_state", PyTuple_Pack(1, snap->slave));
    PyGILState_Release(g);
    if (s <= fmi2Warning) {
        x->state = snap->state;
        x->start = snap->start;
        x->time = snap->time;
    }
    return s;
}

static fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    (void)c;
    if (!state || !*state)
        return fmi2OK;
    Snapshot *snap = *state;
    PyGILState_STATE g = PyGILState_Ensure();
    Py_CLEAR(snap->slave);
    PyGILState_Release(g);
    free(snap);
    *state = NULL;
    return fmi2OK;
}

/* serialised: "GAFS" | int32 state | double start | double time | the slave's bytes */
#define HEADER (4 + 4 + 8 + 8)
static fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    INSTANCE;
    Snapshot *snap = state;
    if (!snap || !snap->slave || !size)
        return say(x, fmi2Error, "%s: fmi2SerializedFMUstateSize: no state", x->name);
    *size = HEADER + (size_t)PyBytes_GET_SIZE(snap->slave);
    return fmi2OK;
}

static fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte b[], size_t size)
{
    INSTANCE;
    Snapshot *snap = state;
    size_t need;
    if (fmi2SerializedFMUstateSize(c, state, &need) != fmi2OK)
        return fmi2Error;
    if (!b || size < need)
        return say(x, fmi2Error, "%s: fmi2SerializeFMUstate: buffer of %zu bytes, need %zu", x->name, size, need);
    int32_t st = (int32_t)snap->state;
    memcpy(b, "GAFS", 4);
    memcpy(b + 4, &st, 4);
    memcpy(b + 8, &snap->start, 8);
    memcpy(b + 16, &snap->time, 8);
    memcpy(b + HEADER, PyBytes_AS_STRING(snap->slave), need - HEADER);
    return fmi2OK;
}

static fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *state)
{
    INSTANCE;
    int32_t st;
    if (!b || !state || size < HEADER || memcmp(b, "GAFS", 4))
        return say(x, fmi2Error, "%s: fmi2DeSerializeFMUstate: not a serialised state of this FMU", x->name);
    memcpy(&st, b + 4, 4);
    if (st < S_INSTANTIATED || st > S_ERROR)
        return say(x, fmi2Error, "%s: fmi2DeSerializeFMUstate: corrupt state", x->name);
    Snapshot *snap = calloc(1, sizeof *snap);
    if (!snap)
        return say(x, fmi2Error, "%s: fmi2DeSerializeFMUstate: out of memory", x->name);
    snap->state = (State)st;
    memcpy(&snap->start, b + 8, 8);
    memcpy(&snap->time, b + 16, 8);
    PyGILState_STATE g = PyGILState_Ensure();
    snap->slave = PyBytes_FromStringAndSize(b + HEADER, (Py_ssize_t)(size - HEADER));
    PyGILState_Release(g);
    if (!snap->slave) {
        free(snap);
        return say(x, fmi2Error, "%s: fmi2DeSerializeFMUstate: out of memory", x->name);
    }
    *state = snap;
    return fmi2OK;
}

/* -- what this FMU does not provide (its modelDescription says so) -------------------------------- */
#define UNSUPPORTED(fn, what, params)                                                                     \
    static fmi2Status fn params                                                                           \
    {                                                                                                     \
        return say((Instance *)c, fmi2Error, "%s: " #fn ": not supported (%s)", ((Instance *)c)->name, what); \
    }
UNSUPPORTED(fmi2GetDirectionalDerivative, "providesDirectionalDerivative is false",
            (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz,
             const fmi2Real du[], fmi2Real dz[]))
UNSUPPORTED(fmi2SetRealInputDerivatives, "canInterpolateInputs is false",
            (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], const fmi2Real v[]))
UNSUPPORTED(fmi2GetRealOutputDerivatives, "maxOutputDerivativeOrder is 0",
            (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], fmi2Real v[]))
UNSUPPORTED(fmi2CancelStep, "doStep never returns fmi2Pending", (fmi2Component c))
UNSUPPORTED(fmi2GetStatus, "doStep never returns fmi2Pending", (fmi2Component c, const fmi2StatusKind k, fmi2Status *v))
UNSUPPORTED(fmi2GetIntegerStatus, "no integer status", (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v))
UNSUPPORTED(fmi2GetStringStatus, "doStep never returns fmi2Pending",
            (fmi2Component c, const fmi2StatusKind k, fmi2String *v))

static fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    INSTANCE;
    if (k != fmi2LastSuccessfulTime || !v)
        return say(x, fmi2Discard, "%s: fmi2GetRealStatus: only fmi2LastSuccessfulTime is provided", x->name);
    *v = x->time;
    return fmi2OK;
}

static fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    INSTANCE;
    if (k != fmi2Terminated || !v)
        return say(x, fmi2Discard, "%s: fmi2GetBooleanStatus: only fmi2Terminated is provided", x->name);
    *v = 0; /* the slave never asks to end the simulation */
    return fmi2OK;
}

/* -- the table the loader takes ------------------------------------------------------------------ */
#define ENTRY(ret, name, params, args) .name = name,
static const BridgeFunctions functions_table = {
    .fmi2Instantiate = instantiate,
    .fmi2FreeInstance = free_instance,
    FMI2_INSTANCE_FUNCTIONS(ENTRY)
};

EXPORT const BridgeFunctions *gyroalign_bridge_functions(void) { return &functions_table; }
