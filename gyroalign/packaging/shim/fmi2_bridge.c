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
 *   One bridge is compiled per supported CPython version and serves every
 *   FMU: the loader passes the FMU's identifiers and the Python to start at
 *   run time (BridgeConfig).
 *   Interpreter: a running one (Python hosts) is used as it is. Otherwise one
 *   is started, isolated from the host's environment (PyConfig isolated: no
 *   PYTHONHOME/PYTHONPATH, no user site), with the home and import path the
 *   loader found (only the Python installation's own folders), no signal
 *   handlers; and it is never finalised: numpy cannot be re-initialised in one
 *   process, and finalising at exit is what crashed the stock binary. Once the
 *   interpreter is gone (a host's Py_FinalizeEx, the exit of a Python host),
 *   nothing touches Python: fmi2FreeInstance and fmi2FreeFMUstate free the C
 *   side, every other call is fmi2Error with a message; an instance made in an
 *   interpreter that was finalised stays refused after the host starts a new
 *   one (interpreter_cell). A host that embeds Python and starts it after the
 *   FMU did must take the GIL (PyGILState_Ensure) before running Python code:
 *   Py_Initialize then does nothing, and the thread holds no GIL. A fork is
 *   prepared as os.fork does (atfork handlers), so the child can use the FMU.
 *   Code: the slave and its package are imported from this FMU copy's
 *   resources folder by file location, under module names unique to the copy
 *   (<package>_<GUID hex>_<hash of the folder>), with nothing added to
 *   sys.path: two builds of one FMU, or two extracted copies of one build, each
 *   run their own files, and the host's sys.path is left as it was.
 *   Instances: the host gets a handle (slot and generation in a registry of
 *   live instances and FMU states), never a pointer: a freed, unknown or
 *   foreign handle is fmi2Error with a message on stderr (there is no logger
 *   to use), never a use after free; so is a call on an instance that another
 *   thread is calling. An instance freed by another thread during a call is
 *   destroyed when that call ends.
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
 *   Logging: the slave's messages (its log_queue) and the bridge's own are
 *   copied out (under the GIL, the queue emptied), and reach the host's logger
 *   at the end of the call, after the GIL is released and with no lock of ours
 *   held, as text, never as a format string (fmi2_log_text: '%' doubled, no
 *   arguments). A logger may call the FMU again (nesting is limited to
 *   MAX_DEPTH calls). Warnings and worse always; lower ones only with logging
 *   on. No Python exception is left set after a call.
 *   FMU state: the slave's, data only (fmu_adapter.py), which holds the FMI
 *   state and the clock: after the slave applied a checked state, the bridge
 *   takes its state machine state and clock from it (adopt_clock).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "fmi2_api.h"

#define EXPORT __attribute__((visibility("default")))
#define MAX_DEPTH 8 /* FMI calls nested through the host's logger */

static BridgeConfig cfg; /* the FMU this copy of the bridge serves, and the Python to start (the loader's) */

enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING };
enum { C_PARAMETER, C_INPUT, C_OUTPUT, C_LOCAL };
typedef enum { S_INSTANTIATED, S_INIT, S_STEP, S_TERMINATED, S_ERROR } State;
static const char *const STATE_NAME[] = {"instantiated", "initialization mode", "step complete", "terminated",
                                         "error"};
static const char *const TYPE_NAME[] = {"Real", "Integer", "Boolean", "String"};
static const char *const CAUSALITY_NAME[] = {"parameter", "input", "output", "local"};

typedef struct {
    void *handle; /* what the host holds */
    unsigned users;   /* calls running on it (registry lock) */
    pthread_t thread; /* the thread they run on */
    int freed;      /* freed by the host while a call ran: the last call destroys it */
    char *name;
    fmi2CallbackFunctions host;
    int logging_on, visible;
    State state;
    double start, time; /* start time; end of the last successful step */
    char *resources;    /* the resources folder (an absolute, resolved path) */
    char *unique;       /* the module name of this copy's package */
    int loaded;         /* counted as a user of the copy's modules (LOADER's load, until release) */
    PyObject *slave, *queue;
    Py_buffer values; /* the slave's _v */
    double *v;
    size_t n;
    unsigned char *table; /* per value reference: type | causality << 2 */
    char **names;
    PyObject *strings; /* the UTF-8 bytes handed out by the last fmi2GetString */
    volatile unsigned char *alive; /* 1 while the interpreter the slave lives in runs (interpreter_cell) */
} Instance;

typedef struct { /* an FMU state: the slave's (bytes of data, which hold the FMI state and the clock too) */
    void *handle;
    Instance *owner; /* freed with it */
    PyObject *slave;
} Snapshot;

/* -- messages: collected during a call, handed to the host's logger when it ends ----------- */
typedef struct Note {
    struct Note *next;
    fmi2Status status;
    char *category;
    char text[];
} Note;

typedef struct Call { /* one FMI call in progress on this thread */
    struct Call *outer;
    Instance *x;
    Note *head, **tail;
} Call;

static __thread Call *current; /* the innermost call of this thread */
static __thread int depth;     /* FMI calls in progress on this thread */

static const char *category_of(fmi2Status s)
{
    static const char *const c[] = {"logAll", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                    "logStatusFatal", "logAll"};
    return c[s <= fmi2Pending ? s : fmi2Pending];
}

/* queue a copy of ``text`` for the host's logger at the end of the current call */
static void note(Instance *x, fmi2Status status, const char *category, const char *text)
{
    Call *k = current;
    if (!k || !(status >= fmi2Warning || x->logging_on))
        return;
    size_t n = strlen(text);
    Note *m = malloc(sizeof *m + n + 1);
    if (!m)
        return;
    memcpy(m->text, text, n + 1);
    m->status = status;
    m->category = strdup(category ? category : category_of(status));
    m->next = NULL;
    *k->tail = m;
    k->tail = &m->next;
}

/* the bridge's own message, never cut; returns ``status`` */
static fmi2Status say(Instance *x, fmi2Status status, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static fmi2Status say(Instance *x, fmi2Status status, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    char *text = NULL;
    if (vasprintf(&text, fmt, ap) < 0)
        text = NULL;
    va_end(ap);
    note(x, status, NULL, text ? text : "(out of memory formatting a message)");
    free(text);
    return status;
}

/* the notes of ``k`` to ``host``'s logger, as instance ``name``, then freed (no lock, no GIL held) */
static void deliver(Note *m, const fmi2CallbackFunctions *host, const char *name)
{
    while (m) {
        Note *next = m->next;
        fmi2_log_text(host, name, m->status, m->category ? m->category : category_of(m->status), m->text);
        free(m->category);
        free(m);
        m = next;
    }
}

/* -- the registry of live instances and FMU states: the host holds handles, never pointers ---------- */
typedef struct {
    void *p;
    uint32_t gen;
    unsigned char kind; /* 0 free, 1 instance, 2 FMU state */
} Slot;
enum { K_FREE, K_INSTANCE, K_STATE };

static pthread_mutex_t registry_lock = PTHREAD_MUTEX_INITIALIZER;
static Slot *slots;
static size_t n_slots;

/* a new handle for ``p`` (registry lock held); NULL when out of memory */
static void *enrol(void *p, unsigned char kind)
{
    size_t i = 0;
    while (i < n_slots && slots[i].kind != K_FREE)
        i++;
    if (i == n_slots) {
        size_t n = n_slots ? 2 * n_slots : 16;
        Slot *grown = n < UINT32_MAX ? realloc(slots, n * sizeof *slots) : NULL;
        if (!grown)
            return NULL;
        memset(grown + n_slots, 0, (n - n_slots) * sizeof *slots);
        slots = grown;
        n_slots = n;
    }
    slots[i].p = p;
    slots[i].kind = kind;
    slots[i].gen = slots[i].gen + 1 ? slots[i].gen + 1 : 1;
    return (void *)(uintptr_t)(((uint64_t)slots[i].gen << 32) | (uint64_t)(i + 1));
}

/* the slot of a live ``handle`` of ``kind`` (registry lock held), or NULL */
static Slot *slot_of(const void *handle, unsigned char kind)
{
    uint64_t h = (uint64_t)(uintptr_t)handle;
    uint64_t i = (h & 0xffffffffu) - 1;
    if (!handle || i >= n_slots || slots[i].kind != kind || slots[i].gen != (uint32_t)(h >> 32))
        return NULL;
    return &slots[i];
}

/* unloading the library: the registry's memory goes with it, unless the host left something live */
__attribute__((destructor)) static void forget_registry(void)
{
    for (size_t i = 0; i < n_slots; i++)
        if (slots[i].kind != K_FREE)
            return;
    free(slots);
    slots = NULL;
    n_slots = 0;
}

static void stray(const char *fn, const void *handle, const char *what)
{
    fprintf(stderr, "FMU %s: %s: %p is not a live %s of this FMU (freed, never created, or another FMU's): "
            "fmi2Error\n", cfg.model_identifier, fn, handle, what);
}

/* -- the interpreter -------------------------------------------------------------- */
static pthread_once_t python_once = PTHREAD_ONCE_INIT;
static char python_failure[1024]; /* empty once an interpreter runs */

static void start_python(void)
{
    if (Py_IsInitialized())
        return;
#ifdef GA_PYTHON_MALLOC /* the sanitizer build (tests): Python's objects from malloc, so that ASan tracks them */
    PyPreConfig pre;
    PyPreConfig_InitIsolatedConfig(&pre);
    pre.allocator = PYMEM_ALLOCATOR_MALLOC;
    PyStatus pst = Py_PreInitialize(&pre);
    if (PyStatus_Exception(pst)) {
        snprintf(python_failure, sizeof python_failure, "pre-initialising Python failed: %s",
                 pst.err_msg ? pst.err_msg : "?");
        return;
    }
#endif
    PyConfig config;
    PyConfig_InitIsolatedConfig(&config);
    config.install_signal_handlers = 0;
    config.site_import = 0; /* the recorded sys.path already holds what site added at build time */
    config.module_search_paths_set = 1;
    if (!cfg.python_home || !cfg.python_home[0]) {
        snprintf(python_failure, sizeof python_failure, "no Python runs in the host and none was chosen to start");
        return;
    }
    PyStatus st = PyConfig_SetBytesString(&config, &config.home, cfg.python_home);
    for (const char *const *p = cfg.python_path; p && *p && !PyStatus_Exception(st); p++) {
        wchar_t *w = Py_DecodeLocale(*p, NULL);
        st = w ? PyWideStringList_Append(&config.module_search_paths, w) : PyStatus_NoMemory();
        PyMem_RawFree(w);
    }
    if (!PyStatus_Exception(st))
        st = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (PyStatus_Exception(st)) {
        snprintf(python_failure, sizeof python_failure, "starting Python (home %s) failed in %s: %s", cfg.python_home,
                 st.func ? st.func : "?", st.err_msg ? st.err_msg : "?");
        return;
    }
    PyEval_SaveThread(); /* release the GIL; every call takes it with PyGILState_Ensure */
}

/* fork (pthread_atfork), as os.fork does it: the forking thread takes the GIL if it does not hold it (so
 * no other thread is inside Python), Python's own before/after-fork work runs, and the registry lock is
 * held across (taken after the GIL: a thread holding the registry lock never waits for the GIL). The
 * child can then use the FMU. */
static const char *python_unusable(const Instance *x);
static PyGILState_STATE fork_gil;
static int fork_took_gil;

static void before_fork(void)
{
    fork_took_gil = Py_IsInitialized() && !python_unusable(NULL) && !PyGILState_Check();
    if (fork_took_gil) {
        fork_gil = PyGILState_Ensure();
        PyOS_BeforeFork();
    }
    pthread_mutex_lock(&registry_lock);
}

static void after_fork_parent(void)
{
    pthread_mutex_unlock(&registry_lock);
    if (fork_took_gil) {
        PyOS_AfterFork_Parent();
        PyGILState_Release(fork_gil);
    }
}

static void after_fork_child(void)
{
    pthread_mutex_unlock(&registry_lock);
    if (fork_took_gil) {
        PyOS_AfterFork_Child();
        PyGILState_Release(fork_gil);
    }
}

static pthread_once_t fork_once = PTHREAD_ONCE_INIT;
static void watch_fork(void) { pthread_atfork(before_fork, after_fork_parent, after_fork_child); }

/* The liveness cell of the running interpreter (GIL held): 1 until that interpreter's Py_FinalizeEx
 * ends, then 0 for ever, so that an instance made in it is refused even after a host re-initialises
 * Python (a new interpreter, a new cell). One cell per interpreter, kept in its dict for extensions
 * (a capsule without destructor) and shared by every FMU; the copy of the bridge that makes it registers
 * the Py_AtExit function that clears it and is kept loaded (RTLD_NODELETE), so that function is never
 * unloaded. NULL (no check) if it cannot be made. */
static volatile unsigned char *current_cell; /* the cell the Py_AtExit function of this copy clears */
static void interpreter_gone(void)
{
    if (current_cell)
        *current_cell = 0;
}

static volatile unsigned char *interpreter_cell(void)
{
    static const char key[] = "gyroalign_fmu_interpreter_alive";
    PyObject *store = PyInterpreterState_GetDict(PyInterpreterState_Get());
    PyObject *capsule = store ? PyDict_GetItemString(store, key) : NULL;
    if (capsule)
        return PyCapsule_GetPointer(capsule, PyCapsule_GetName(capsule));
    Dl_info self;
    unsigned char *cell = malloc(1);
    if (!store || !cell || !dladdr((void *)interpreter_gone, &self) || !self.dli_fname ||
        !dlopen(self.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE) || Py_AtExit(interpreter_gone)) {
        free(cell);
        return NULL;
    }
    *cell = 1;
    current_cell = cell;
    /* the capsule's name is copied out of this (never unloaded) copy's static key: any copy can read it */
    capsule = PyCapsule_New(cell, key, NULL);
    if (!capsule || PyDict_SetItemString(store, key, capsule) < 0)
        PyErr_Clear();
    Py_XDECREF(capsule);
    return cell; /* leaked on purpose: instances of a finalised interpreter keep reading it */
}

/* why Python cannot be entered now (for instance ``x``, or any if NULL), or NULL */
static const char *python_unusable(const Instance *x)
{
    if (x && x->alive && !*x->alive)
        return "the Python interpreter this instance was made in has been finalised (Py_FinalizeEx), even if the "
               "host started a new one: the instance can only be freed";
    if (!Py_IsInitialized())
        return "the host has finalised Python (Py_FinalizeEx): the instance can only be freed";
#if PY_VERSION_HEX >= 0x030D0000
    if (Py_IsFinalizing())
#else
    if (_Py_IsFinalizing())
#endif
        return "Python is finalising (the host is exiting): the instance can only be freed";
    return NULL;
}

/* take the GIL; release it with python_leave */
static PyGILState_STATE python_enter(void) { return PyGILState_Ensure(); }

/* a Python exception as an fmi2Error message naming ``what``, the exception cleared; GIL held */
static fmi2Status python_error(Instance *x, const char *what)
{
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyObject *s = value ? PyObject_Str(value) : NULL;
    PyObject *b = s ? PyUnicode_AsEncodedString(s, "utf-8", "backslashreplace") : NULL;
    const char *tn = type ? ((PyTypeObject *)type)->tp_name : "error";
    PyErr_Clear();
    say(x, fmi2Error, "%s: %s: %s: %s", x->name, what, tn, b ? PyBytes_AS_STRING(b) : "(no message)");
    Py_XDECREF(b);
    Py_XDECREF(s);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    return fmi2Error;
}

/* release the GIL, leaving no exception set (one left over becomes a message) */
static void python_leave(Instance *x, PyGILState_STATE g)
{
    if (PyErr_Occurred())
        python_error(x, "(an exception left set)");
    PyGILState_Release(g);
}

/* -- calls: entered with a handle, left with the messages delivered -------------------------------- */
/* the instance behind ``c`` for function ``fn``, counted as in use, with the call ``k`` begun; NULL
 * (message on stderr) for a handle that is not a live instance, or one another thread is calling
 * (FMI 2.0 allows one call at a time per instance; calls from its logger, on the same thread, nest) */
static Instance *enter(Call *k, fmi2Component c, const char *fn)
{
    pthread_mutex_lock(&registry_lock);
    Slot *slot = slot_of(c, K_INSTANCE);
    Instance *x = slot ? slot->p : NULL;
    int busy = x && x->users && !pthread_equal(x->thread, pthread_self());
    if (x && !busy) {
        x->thread = pthread_self();
        x->users++;
    }
    pthread_mutex_unlock(&registry_lock);
    if (busy) {
        fprintf(stderr, "FMU %s: %s: instance %p is in a call on another thread (one call at a time per "
                "instance): fmi2Error\n", cfg.model_identifier, fn, c);
        return NULL;
    }
    if (!x) {
        stray(fn, c, "instance");
        return NULL;
    }
    *k = (Call){.outer = current, .x = x, .tail = &k->head};
    current = k;
    depth++;
    return x;
}

static void destroy(Instance *x);

/* end call ``k``: the instance no longer in use (destroyed if the host freed it meanwhile), then its
 * messages to the host's logger, with no lock and no GIL of ours held */
static void leave(Call *k)
{
    Instance *x = k->x;
    current = k->outer;
    fmi2CallbackFunctions host = x->host;
    char *name = k->head ? strdup(x->name) : NULL;
    pthread_mutex_lock(&registry_lock);
    int last = --x->users == 0 && x->freed;
    pthread_mutex_unlock(&registry_lock);
    if (last)
        destroy(x);
    deliver(k->head, &host, name ? name : "?"); /* still counted in depth: calls from the logger nest */
    free(name);
    depth--;
}

/* the status of a call that may not run now (nested too deep: on stderr, since a message to the logger
 * would nest once more; Python gone: a message) */
static fmi2Status refused_entry(Instance *x, const char *fn)
{
    if (depth > MAX_DEPTH) {
        fprintf(stderr, "FMU %s: %s: more than %d FMI calls nested through the logger: fmi2Error\n",
                cfg.model_identifier, fn, MAX_DEPTH);
        return fmi2Error;
    }
    const char *why = python_unusable(x);
    return why ? say(x, fmi2Error, "%s: %s: %s", x->name, fn, why) : fmi2OK;
}

/* -- the slave -------------------------------------------------------------------- */
/* load: the slave class of the FMU copy in ``resources``: its package and the slave script executed
 * from their files under the unique name (registered in sys.modules, which relative imports need; a
 * failed import leaves none of them there); nothing is added to sys.path. A host without pythonfmu
 * gets the copy's own (resources/pythonfmu) lent as ``pythonfmu`` while the package is imported, and
 * removed from sys.modules after (the package keeps what it imported from it). Each successful load counts
 * a user of the copy until its release; the modules of a copy without users whose folder is gone (fmpy
 * deletes each extracted copy) are dropped at the next load, so repeated runs keep no dead copies. */
static const char LOADER[] =
    "import importlib.util, os, sys\n"
    "_users = {}  # unique name -> [resources folder, users]\n"
    "def _drop(unique):\n"
    "    for m in [m for m in sys.modules if m == unique or m.startswith(unique + '.')]:\n"
    "        del sys.modules[m]\n"
    "def _exec(name, path, search):\n"
    "    spec = importlib.util.spec_from_file_location(name, path, submodule_search_locations=search)\n"
    "    mod = importlib.util.module_from_spec(spec)\n"
    "    sys.modules[name] = mod\n"
    "    spec.loader.exec_module(mod)\n"
    "    return mod\n"
    "def load(resources, package, unique, slave, cls):\n"
    "    for u, (folder, n) in list(_users.items()):\n"
    "        if n <= 0 and u != unique and not os.path.isdir(folder):\n"
    "            del _users[u]\n"
    "            _drop(u)\n"
    "    mod = sys.modules.get(unique + '._slave')\n"
    "    if mod is None:\n"
    "        lend = 'pythonfmu' not in sys.modules and importlib.util.find_spec('pythonfmu') is None\n"
    "        try:\n"
    "            if lend:\n"
    "                fmu = os.path.join(resources, 'pythonfmu')\n"
    "                _exec('pythonfmu', os.path.join(fmu, '__init__.py'), [fmu])\n"
    "            root = os.path.join(resources, package)\n"
    "            _exec(unique, os.path.join(root, '__init__.py'), [root])\n"
    "            mod = _exec(unique + '._slave', os.path.join(resources, slave + '.py'), None)\n"
    "        except BaseException:\n"
    "            _drop(unique)\n"
    "            raise\n"
    "        finally:\n"
    "            if lend:\n"
    "                _drop('pythonfmu')\n"
    "    found = getattr(mod, cls)\n"
    "    _users.setdefault(unique, [resources, 0])[1] += 1\n"
    "    return found\n"
    "def release(unique):\n"
    "    if unique in _users:\n"
    "        _users[unique][1] -= 1\n";

/* LOADER's function ``name`` (borrowed; GIL held); LOADER runs once per interpreter, its namespace kept
 * in the interpreter's dict for extensions under a key naming its text, so that unloading and
 * reloading the FMU's library (fmpy does on every instance) makes no new one */
static PyObject *loader_function(const char *name)
{
    static char key[64];
    if (!key[0]) {
        uint64_t h = 1469598103934665603ull;
        for (const unsigned char *p = (const unsigned char *)LOADER; *p; p++)
            h = (h ^ *p) * 1099511628211ull;
        snprintf(key, sizeof key, "gyroalign_fmu_loader_%016llx", (unsigned long long)h);
    }
    PyObject *store = PyInterpreterState_GetDict(PyInterpreterState_Get());
    PyObject *g = store ? PyDict_GetItemString(store, key) : NULL;
    if (!g && store) {
        PyObject *fresh = PyDict_New();
        PyObject *r = fresh ? PyRun_String(LOADER, Py_file_input, fresh, fresh) : NULL;
        if (r && PyDict_SetItemString(store, key, fresh) == 0)
            g = fresh;
        Py_XDECREF(r);
        Py_XDECREF(fresh); /* the store holds it */
    }
    PyObject *f = g ? PyDict_GetItemString(g, name) : NULL;
    if (g && !f && !PyErr_Occurred())
        PyErr_Format(PyExc_RuntimeError, "the FMU's module loader has no %s", name);
    return f;
}

static void unbind(Instance *x)
{
    if (x->loaded) { /* one user of the copy's modules less */
        PyObject *release = loader_function("release");
        PyObject *r = release ? PyObject_CallFunction(release, "(s)", x->unique) : NULL;
        if (!r)
            python_error(x, "releasing the FMU's modules");
        Py_XDECREF(r);
        x->loaded = 0;
    }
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

/* the slave's queued messages (pythonfmu LogMsg: status, category, msg) copied out as notes, the
 * queue emptied first; GIL held */
static void drain(Instance *x)
{
    if (!x->queue || PyList_GET_SIZE(x->queue) == 0)
        return;
    PyObject *items = PyList_GetSlice(x->queue, 0, PyList_GET_SIZE(x->queue));
    if (!items || PyList_SetSlice(x->queue, 0, PyList_GET_SIZE(x->queue), NULL) < 0) {
        Py_XDECREF(items);
        python_error(x, "the slave's log queue");
        return;
    }
    for (Py_ssize_t i = 0; i < PyList_GET_SIZE(items); i++) {
        PyObject *m = PyList_GET_ITEM(items, i);
        PyObject *st = PyObject_GetAttrString(m, "status"), *cat = PyObject_GetAttrString(m, "category"),
                 *msg = PyObject_GetAttrString(m, "msg");
        long s = st ? PyLong_AsLong(st) : fmi2Error;
        PyObject *c = cat && PyUnicode_Check(cat) ? PyUnicode_AsEncodedString(cat, "utf-8", "backslashreplace") : NULL;
        PyObject *t = msg && PyUnicode_Check(msg) ? PyUnicode_AsEncodedString(msg, "utf-8", "backslashreplace") : NULL;
        PyErr_Clear();
        if (s < fmi2OK || s > fmi2Pending)
            s = fmi2Error;
        note(x, (fmi2Status)s, c ? PyBytes_AS_STRING(c) : NULL, t ? PyBytes_AS_STRING(t) : "(unreadable message)");
        Py_XDECREF(c);
        Py_XDECREF(t);
        Py_XDECREF(st);
        Py_XDECREF(cat);
        Py_XDECREF(msg);
    }
    Py_DECREF(items);
}

/* construct the slave and take its values buffer, table, names and log queue; GIL held */
static fmi2Status bind(Instance *x)
{
    if (!x->alive)
        x->alive = interpreter_cell();
    PyObject *load = loader_function("load");
    if (!load)
        return python_error(x, "the FMU's module loader");
    PyObject *cls = PyObject_CallFunction(load, "(Nssss)", PyUnicode_DecodeFSDefault(x->resources), cfg.package,
                                          x->unique, cfg.slave_module, cfg.model_identifier);
    if (!cls)
        return python_error(x, "importing the slave from the resources folder");
    x->loaded = 1;
    PyObject *args = PyTuple_New(0);
    PyObject *kw = Py_BuildValue("{s:N,s:N,s:O}", "instance_name",
                                 PyUnicode_DecodeUTF8(x->name, (Py_ssize_t)strlen(x->name), "backslashreplace"),
                                 "resources", PyUnicode_DecodeFSDefault(x->resources), "visible",
                                 x->visible ? Py_True : Py_False);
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
        if (x->queue && !PyList_Check(x->queue))
            Py_CLEAR(x->queue);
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
    if (s > fmi2Warning)
        unbind(x);
    return s;
}

/* fmi2OK if the instance has its slave (it does unless its fmi2Reset failed) */
static fmi2Status has_slave(Instance *x, const char *fn)
{
    return x->slave ? fmi2OK
                    : say(x, fmi2Error, "%s: %s: the instance has no model (its fmi2Reset failed): only fmi2Reset "
                          "and fmi2FreeInstance can be called", x->name, fn);
}

/* call slave.<method>(args...) and return its fmi2Status (an int result; None = OK); GIL held */
static fmi2Status call(Instance *x, const char *method, PyObject *args)
{
    if (!args)
        return python_error(x, method);
    if (!x->slave) {
        Py_DECREF(args);
        return has_slave(x, method);
    }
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
        if (PyErr_Occurred())
            s = python_error(x, method);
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

/* the implementations run inside a call begun by their wrapper (CALLS below): the instance is its */
#define INSTANCE                                                                                                   \
    Instance *x = current->x;                                                                                     \
    (void)c

/* -- life cycle ------------------------------------------------------------------------- */
/* the folder a resource location names (file:///a/b, file:/a/b, file://localhost/a/b or an absolute
 * path; %XX decoded) as an absolute, resolved path of an existing folder; NULL with a message */
static char *resource_path(Instance *x, const char *uri)
{
    const char *p = uri;
    if (!strncmp(p, "file://localhost/", 17))
        p += 16;
    else if (!strncmp(p, "file:///", 8))
        p += 7;
    else if (!strncmp(p, "file:/", 6) && p[6] != '/')
        p += 5;
    if (*p != '/') {
        say(x, fmi2Error, "%s: fmuResourceLocation '%s' is not a file: URI or an absolute path (the FMU's Python "
            "code is in its resources/ folder)", x->name, uri);
        return NULL;
    }
    char *decoded = malloc(strlen(p) + 1), *o = decoded, *real = NULL;
    if (!decoded)
        return NULL;
    for (; *p; p++) {
        unsigned hi, lo;
        if (p[0] == '%' && sscanf(p + 1, "%1x%1x", &hi, &lo) == 2) {
            *o++ = (char)(hi * 16 + lo);
            p += 2;
        } else
            *o++ = *p;
    }
    *o = '\0';
    struct stat st;
    char *slave = NULL;
    if (!(real = realpath(decoded, NULL)) || stat(real, &st) || !S_ISDIR(st.st_mode))
        say(x, fmi2Error, "%s: fmuResourceLocation '%s': no such folder %s", x->name, uri, decoded);
    else if (asprintf(&slave, "%s/%s.py", real, cfg.slave_module) < 0 || stat(slave, &st))
        say(x, fmi2Error, "%s: fmuResourceLocation '%s': the folder %s has no %s.py (not this FMU's resources)",
            x->name, uri, real, cfg.slave_module);
    else {
        free(slave);
        free(decoded);
        return real;
    }
    free(slave);
    free(real);
    free(decoded);
    return NULL;
}

/* the module name of the FMU copy in ``resources``: <package>_<GUID's hex digits>_<FNV-1a of the folder> */
static char *unique_name(const char *resources)
{
    char hex[64] = "";
    size_t k = 0;
    for (const char *g = cfg.guid; *g && k + 1 < sizeof hex; g++)
        if ((*g >= '0' && *g <= '9') || (*g >= 'a' && *g <= 'f') || (*g >= 'A' && *g <= 'F'))
            hex[k++] = *g;
    hex[k] = '\0';
    uint64_t h = 1469598103934665603ull;
    for (const unsigned char *p = (const unsigned char *)resources; *p; p++)
        h = (h ^ *p) * 1099511628211ull;
    char *out = NULL;
    return asprintf(&out, "%s_%s_%016llx", cfg.package, hex, (unsigned long long)h) < 0 ? NULL : out;
}

/* free ``x`` and the FMU states it owns (their Python objects only while Python can be entered) */
static void destroy(Instance *x)
{
    Snapshot **mine = NULL;
    size_t n = 0;
    pthread_mutex_lock(&registry_lock);
    for (size_t i = 0; i < n_slots; i++)
        if (slots[i].kind == K_STATE && ((Snapshot *)slots[i].p)->owner == x) {
            Snapshot **more = realloc(mine, (n + 1) * sizeof *mine);
            if (!more)
                break; /* kept registered: leaked, never dangling */
            mine = more;
            mine[n++] = slots[i].p;
            slots[i] = (Slot){.gen = slots[i].gen};
        }
    pthread_mutex_unlock(&registry_lock);
    if ((x->slave || x->v || x->loaded || n) && !python_unusable(x)) {
        PyGILState_STATE g = PyGILState_Ensure();
        unbind(x);
        for (size_t i = 0; i < n; i++)
            Py_CLEAR(mine[i]->slave);
        PyGILState_Release(g);
    }
    for (size_t i = 0; i < n; i++)
        free(mine[i]);
    free(mine);
    free(x->name);
    free(x->resources);
    free(x->unique);
    free(x);
}

/* check instantiate's arguments, import the slave and construct it; the instance's handle, or NULL */
static void *create(Instance *x, fmi2Type fmuType, fmi2String guid, fmi2String resources)
{
    if (fmuType != fmi2CoSimulation) {
        say(x, fmi2Error, "%s: this FMU supports co-simulation only (fmuType %d)", x->name, (int)fmuType);
        return NULL;
    }
    if (!guid || strcmp(guid, cfg.guid)) {
        say(x, fmi2Error, "%s: GUID %s does not match the FMU's %s (modelDescription.xml from another build?)",
            x->name, guid ? guid : "(null)", cfg.guid);
        return NULL;
    }
    if (!resources) {
        say(x, fmi2Error, "%s: no fmuResourceLocation given (the FMU's Python code is in resources/)", x->name);
        return NULL;
    }
    if (!(x->resources = resource_path(x, resources)))
        return NULL;
    if (!(x->unique = unique_name(x->resources))) {
        say(x, fmi2Error, "%s: out of memory", x->name);
        return NULL;
    }
    pthread_once(&python_once, start_python);
    if (python_failure[0]) {
        say(x, fmi2Error, "%s: %s", x->name, python_failure);
        return NULL;
    }
    if (refused_entry(x, "fmi2Instantiate") != fmi2OK)
        return NULL;
    PyGILState_STATE g = python_enter();
    fmi2Status s = bind(x);
    python_leave(x, g);
    if (s > fmi2Warning)
        return NULL;
    x->state = S_INSTANTIATED;
    pthread_mutex_lock(&registry_lock);
    x->handle = enrol(x, K_INSTANCE);
    pthread_mutex_unlock(&registry_lock);
    if (!x->handle)
        say(x, fmi2Error, "%s: out of memory", x->name);
    return x->handle;
}

static fmi2Component instantiate FMI2_INSTANTIATE_PARAMS
{
    if (!functions) {
        fprintf(stderr, "FMU %s: fmi2Instantiate: NULL callback functions: fmi2Error\n", cfg.model_identifier);
        return NULL;
    }
    pthread_once(&fork_once, watch_fork);
    Instance *x = calloc(1, sizeof *x);
    if (!x || !(x->name = strdup(instanceName ? instanceName : "?"))) {
        fmi2_log_text(functions, instanceName, fmi2Error, "logStatusError", "out of memory");
        free(x);
        return NULL;
    }
    x->host = *functions;
    x->logging_on = loggingOn;
    x->visible = visible;
    Call k = {.outer = current, .x = x, .tail = &k.head};
    current = &k;
    depth++;
    void *handle = create(x, fmuType, guid, resources);
    current = k.outer;
    char *name = strdup(x->name);
    if (!handle)
        destroy(x);
    deliver(k.head, functions, name ? name : "?"); /* the logger may free the instance: x is not used after */
    free(name);
    depth--;
    return handle;
}

static void free_instance(fmi2Component c)
{
    pthread_mutex_lock(&registry_lock);
    Slot *slot = slot_of(c, K_INSTANCE);
    Instance *x = slot ? slot->p : NULL;
    if (x) {
        *slot = (Slot){.gen = slot->gen};
        x->freed = 1;
    }
    int now = x && x->users == 0;
    pthread_mutex_unlock(&registry_lock);
    if (!x)
        stray("fmi2FreeInstance", c, "instance");
    else if (now)
        destroy(x);
}

static fmi2Status impl_fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t nc, const fmi2String cat[])
{
    INSTANCE;
    (void)nc;
    (void)cat;
    x->logging_on = on;
    return fmi2OK;
}

static fmi2Status impl_fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                                           fmi2Boolean stopDefined, fmi2Real stop)
{
    INSTANCE;
    if (!ALLOWED(S_INSTANTIATED))
        return refuse(x, "fmi2SetupExperiment");
    if (!isfinite(start) || (stopDefined && !(stop >= start)))
        return say(x, fmi2Error, "%s: fmi2SetupExperiment: start time %.17g, stop time %.17g: need a finite start "
                   "and stop >= start", x->name, start, stopDefined ? stop : NAN);
    PyGILState_STATE g = python_enter();
    fmi2Status s = call(x, "setup_experiment", Py_BuildValue("(dNN)", start,
                                                              stopDefined ? PyFloat_FromDouble(stop) : Py_NewRef(Py_None),
                                                              tolDefined ? PyFloat_FromDouble(tol) : Py_NewRef(Py_None)));
    python_leave(x, g);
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
    PyGILState_STATE g = python_enter();
    fmi2Status s = call(x, method, Py_VaBuildValue(fmt, ap));
    python_leave(x, g);
    va_end(ap);
    return settle(x, s, to);
}

static fmi2Status impl_fmi2EnterInitializationMode(fmi2Component c)
{
    INSTANCE;
    return transition(x, S_INSTANTIATED, S_INIT, "fmi2EnterInitializationMode", "enter_initialization_mode", "()");
}

static fmi2Status impl_fmi2ExitInitializationMode(fmi2Component c)
{
    INSTANCE;
    return transition(x, S_INIT, S_STEP, "fmi2ExitInitializationMode", "_exit_init", "()");
}

static fmi2Status impl_fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    INSTANCE;
    (void)noSetPrior;
    fmi2Status s = transition(x, S_STEP, S_STEP, "fmi2DoStep", "_step", "(dd)", t, h);
    if (s <= fmi2Warning)
        x->time = t + h;
    return s;
}

static fmi2Status impl_fmi2Terminate(fmi2Component c)
{
    INSTANCE;
    return transition(x, S_STEP, S_TERMINATED, "fmi2Terminate", "terminate", "()");
}

static fmi2Status impl_fmi2Reset(fmi2Component c)
{
    INSTANCE;
    PyGILState_STATE g = python_enter();
    unbind(x);
    fmi2Status s = bind(x);
    python_leave(x, g);
    x->start = x->time = 0.0;
    return settle(x, s, S_INSTANTIATED);
}

/* -- variables ------------------------------------------------------------------------------ */
/* every value reference is a variable of ``type`` (and, to set, settable now); else fmi2Error naming it */
static fmi2Status check(Instance *x, const fmi2ValueReference vr[], size_t n, const void *v, int type, int set,
                        const char *fn)
{
    if (n && (!vr || !v))
        return say(x, fmi2Error, "%s: %s: NULL %s array with %zu values", x->name, fn, vr ? "value" : "value reference",
                   n);
    if (set && !ALLOWED(S_INSTANTIATED, S_INIT, S_STEP))
        return refuse(x, fn);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= x->n || (x->table[vr[i]] & 3) != type)
            return say(x, fmi2Error, "%s: %s: value reference %u is not a %s variable%s", x->name, fn, vr[i],
                       TYPE_NAME[type], x->slave ? "" : " (the instance has no model: its fmi2Reset failed)");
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

/* the stored value of a variable as the getter's type; fmi2Error naming it if it does not fit */
static fmi2Status as_real(Instance *x, double d, unsigned vr, fmi2Real *out)
{
    (void)x;
    (void)vr;
    *out = d;
    return fmi2OK;
}

static fmi2Status as_integer(Instance *x, double d, unsigned vr, fmi2Integer *out)
{
    if (!(d >= INT_MIN && d <= INT_MAX))
        return say(x, fmi2Error, "%s: fmi2GetInteger: %s holds %.17g, outside the range of a 32-bit Integer",
                   x->name, x->names[vr], d);
    *out = (fmi2Integer)d;
    return fmi2OK;
}

static fmi2Status as_boolean(Instance *x, double d, unsigned vr, fmi2Boolean *out)
{
    (void)x;
    (void)vr;
    *out = d != 0.0;
    return fmi2OK;
}

#define GETTER(name, ctype, type, convert)                                                                \
    static fmi2Status impl_##name(fmi2Component c, const fmi2ValueReference vr[], size_t n, ctype v[])    \
    {                                                                                                     \
        INSTANCE;                                                                                         \
        fmi2Status s = check(x, vr, n, v, type, 0, #name);                                                \
        for (size_t i = 0; s == fmi2OK && i < n; i++)                                                     \
            s = convert(x, x->v[vr[i]], vr[i], &v[i]);                                                    \
        return s;                                                                                         \
    }
GETTER(fmi2GetReal, fmi2Real, T_REAL, as_real)
GETTER(fmi2GetInteger, fmi2Integer, T_INTEGER, as_integer)
GETTER(fmi2GetBoolean, fmi2Boolean, T_BOOLEAN, as_boolean)

/* Integer and Boolean values are stored as they come (a Boolean 7 stays 7): the model checks the range */
#define SETTER(name, ctype, type)                                                                         \
    static fmi2Status impl_##name(fmi2Component c, const fmi2ValueReference vr[], size_t n, const ctype v[]) \
    {                                                                                                     \
        INSTANCE;                                                                                         \
        fmi2Status s = check(x, vr, n, v, type, 1, #name);                                                \
        if (s != fmi2OK)                                                                                  \
            return s;                                                                                     \
        for (size_t i = 0; i < n; i++)                                                                    \
            x->v[vr[i]] = (double)v[i];                                                                   \
        return fmi2OK;                                                                                    \
    }
SETTER(fmi2SetReal, fmi2Real, T_REAL)
SETTER(fmi2SetInteger, fmi2Integer, T_INTEGER)
SETTER(fmi2SetBoolean, fmi2Boolean, T_BOOLEAN)

/* a list of the value references (new reference), NULL with an exception set */
static PyObject *vr_list(const fmi2ValueReference vr[], size_t n)
{
    PyObject *l = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; l && i < n; i++) {
        PyObject *k = PyLong_FromUnsignedLong(vr[i]);
        if (!k)
            Py_CLEAR(l);
        else
            PyList_SET_ITEM(l, (Py_ssize_t)i, k);
    }
    return l;
}

static fmi2Status impl_fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{
    INSTANCE;
    fmi2Status s = check(x, vr, n, v, T_STRING, 0, "fmi2GetString");
    if (s != fmi2OK || (s = has_slave(x, "fmi2GetString")) != fmi2OK)
        return s;
    PyGILState_STATE g = python_enter();
    PyObject *f = PyObject_GetAttrString(x->slave, "get_string"), *l = f ? vr_list(vr, n) : NULL;
    PyObject *r = f && l ? PyObject_CallOneArg(f, l) : NULL;
    Py_XDECREF(f);
    Py_XDECREF(l);
    Py_CLEAR(x->strings);
    x->strings = r ? PyList_New((Py_ssize_t)n) : NULL;
    if (!r || !x->strings || !PyList_Check(r) || (size_t)PyList_GET_SIZE(r) != n)
        s = PyErr_Occurred() ? python_error(x, "get_string") : say(x, fmi2Error, "%s: get_string failed", x->name);
    for (size_t i = 0; s == fmi2OK && i < n; i++) {
        PyObject *item = PyList_GET_ITEM(r, (Py_ssize_t)i);
        /* the bytes that were set come back as they were: surrogateescape undoes set_string's decoding */
        PyObject *b = PyUnicode_Check(item) ? PyUnicode_AsEncodedString(item, "utf-8", "surrogateescape") : NULL;
        if (!b)
            s = PyErr_Occurred() ? python_error(x, "get_string")
                                 : say(x, fmi2Error, "%s: get_string: value %zu is not a str", x->name, i);
        else {
            PyList_SET_ITEM(x->strings, (Py_ssize_t)i, b); /* kept until the next call */
            v[i] = PyBytes_AS_STRING(b);
        }
    }
    Py_XDECREF(r);
    drain(x);
    python_leave(x, g);
    return s;
}

static fmi2Status impl_fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{
    INSTANCE;
    fmi2Status s = check(x, vr, n, v, T_STRING, 1, "fmi2SetString");
    if (s != fmi2OK || (s = has_slave(x, "fmi2SetString")) != fmi2OK)
        return s;
    for (size_t i = 0; i < n; i++)
        if (!v[i])
            return say(x, fmi2Error, "%s: fmi2SetString: NULL string for %s", x->name, x->names[vr[i]]);
    PyGILState_STATE g = python_enter();
    PyObject *values = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; values && i < n; i++) {
        /* bytes pass through: UTF-8 as text, any other byte as a lone surrogate (Python's surrogateescape,
           which its file functions turn back into the same bytes: a non-UTF-8 file name works) */
        PyObject *u = PyUnicode_DecodeUTF8(v[i], (Py_ssize_t)strlen(v[i]), "surrogateescape");
        if (!u)
            Py_CLEAR(values);
        else
            PyList_SET_ITEM(values, (Py_ssize_t)i, u);
    }
    PyObject *l = values ? vr_list(vr, n) : NULL;
    s = call(x, "set_string", l ? Py_BuildValue("(NN)", l, values) : NULL);
    if (!l)
        Py_XDECREF(values);
    python_leave(x, g);
    return s;
}

/* -- FMU state ---------------------------------------------------------------------------------- */
/* the live FMU state behind ``handle``, or NULL with a message naming ``fn`` */
static Snapshot *snapshot_of(Instance *x, fmi2FMUstate handle, const char *fn)
{
    pthread_mutex_lock(&registry_lock);
    Slot *slot = slot_of(handle, K_STATE);
    Snapshot *snap = slot ? slot->p : NULL;
    pthread_mutex_unlock(&registry_lock);
    if (!snap)
        say(x, fmi2Error, "%s: %s: %p is not a live FMU state of this FMU (freed, or never made by "
            "fmi2GetFMUstate or fmi2DeSerializeFMUstate)", x->name, fn, handle);
    return snap;
}

/* register a new FMU state of ``x`` holding ``slave`` (a new reference, released on failure); its handle */
static fmi2FMUstate new_snapshot(Instance *x, PyObject *slave, const char *fn)
{
    Snapshot *snap = calloc(1, sizeof *snap);
    if (snap) {
        *snap = (Snapshot){.owner = x, .slave = slave};
        pthread_mutex_lock(&registry_lock);
        snap->handle = enrol(snap, K_STATE);
        pthread_mutex_unlock(&registry_lock);
    }
    if (snap && snap->handle)
        return snap->handle;
    free(snap);
    Py_DECREF(slave);
    say(x, fmi2Error, "%s: %s: out of memory", x->name, fn);
    return NULL;
}

static fmi2Status impl_fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    INSTANCE;
    if (!state)
        return say(x, fmi2Error, "%s: fmi2GetFMUstate: NULL state pointer", x->name);
    Snapshot *old = NULL;
    if (*state && !(old = snapshot_of(x, *state, "fmi2GetFMUstate")))
        return fmi2Error;
    fmi2Status s = has_slave(x, "fmi2GetFMUstate");
    if (s != fmi2OK)
        return s;
    PyGILState_STATE g = python_enter();
    PyObject *f = PyObject_GetAttrString(x->slave, "_get_fmu_state");
    PyObject *b = f ? PyObject_CallNoArgs(f) : NULL;
    Py_XDECREF(f);
    if (!b)
        s = python_error(x, "_get_fmu_state");
    else if (!PyBytes_Check(b) || PyBytes_GET_SIZE(b) == 0) {
        s = say(x, fmi2Error, "%s: fmi2GetFMUstate failed (see the previous message)", x->name);
        Py_CLEAR(b);
    }
    if (s == fmi2OK && old)
        Py_XSETREF(old->slave, b);
    else if (s == fmi2OK) {
        fmi2FMUstate h = new_snapshot(x, b, "fmi2GetFMUstate");
        if (h)
            *state = h;
        else
            s = fmi2Error;
    }
    drain(x);
    python_leave(x, g);
    return s;
}

/* the FMI state and clock the slave holds after it applied a checked state (its _phase, _t0, _t: the
 * bridge's state codes) as the bridge's; GIL held */
static fmi2Status adopt_clock(Instance *x)
{
    PyObject *phase = PyObject_GetAttrString(x->slave, "_phase"), *t0 = PyObject_GetAttrString(x->slave, "_t0"),
             *t = PyObject_GetAttrString(x->slave, "_t");
    long k = phase ? PyLong_AsLong(phase) : -1;
    double start = t0 ? PyFloat_AsDouble(t0) : NAN, time = t ? PyFloat_AsDouble(t) : NAN;
    fmi2Status s = fmi2OK;
    if (PyErr_Occurred())
        s = python_error(x, "the slave's _phase, _t0, _t");
    else if (k < S_INSTANTIATED || k > S_ERROR)
        s = say(x, fmi2Error, "%s: fmi2SetFMUstate: the slave's FMI state %ld is not one of the bridge's", x->name, k);
    else {
        x->state = (State)k;
        x->start = start;
        x->time = time;
    }
    Py_XDECREF(phase);
    Py_XDECREF(t0);
    Py_XDECREF(t);
    return s;
}

static fmi2Status impl_fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    INSTANCE;
    Snapshot *snap = snapshot_of(x, state, "fmi2SetFMUstate");
    fmi2Status s = snap ? has_slave(x, "fmi2SetFMUstate") : fmi2Error;
    if (s != fmi2OK)
        return s;
    PyGILState_STATE g = python_enter();
    s = call(x, "_set_fmu_state", PyTuple_Pack(1, snap->slave));
    if (s <= fmi2Warning)
        s = adopt_clock(x);
    python_leave(x, g);
    return s;
}

/* freeing needs no Python: once it is gone the state's Python object is left as it is */
static fmi2Status impl_fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    INSTANCE;
    /* a host that passes the state itself instead of its address (fmusim 0.0.39's --final-fmu-state-file
     * does): a handle is never a valid address, so it is recognised before anything is read through it */
    pthread_mutex_lock(&registry_lock);
    int value_given = slot_of(state, K_STATE) != NULL;
    pthread_mutex_unlock(&registry_lock);
    fmi2FMUstate given = state;
    if (value_given)
        state = &given;
    else if (!state || !*state)
        return fmi2OK;
    pthread_mutex_lock(&registry_lock);
    Slot *slot = slot_of(*state, K_STATE);
    Snapshot *snap = slot ? slot->p : NULL;
    if (snap)
        *slot = (Slot){.gen = slot->gen};
    pthread_mutex_unlock(&registry_lock);
    if (!snap)
        return say(x, fmi2Error, "%s: fmi2FreeFMUstate: %p is not a live FMU state of this FMU (freed twice?)",
                   x->name, *state);
    if (!python_unusable(snap->owner)) {
        PyGILState_STATE g = python_enter();
        Py_CLEAR(snap->slave);
        PyGILState_Release(g);
    }
    free(snap);
    *state = NULL;
    if (value_given) /* done as meant: a warning message, fmi2OK (a host that stops on a warning still ends well) */
        say(x, fmi2Warning, "%s: fmi2FreeFMUstate was given an FMU state instead of its address (fmi2FMUstate *): "
            "freed it", x->name);
    return fmi2OK;
}

/* serialised: "GAFS" | the slave's bytes (which hold the FMI state and the clock, checked when set) */
#define HEADER 4
static fmi2Status impl_fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    INSTANCE;
    Snapshot *snap = snapshot_of(x, state, "fmi2SerializedFMUstateSize");
    if (!snap)
        return fmi2Error;
    if (!size)
        return say(x, fmi2Error, "%s: fmi2SerializedFMUstateSize: NULL size pointer", x->name);
    *size = HEADER + (size_t)PyBytes_GET_SIZE(snap->slave);
    return fmi2OK;
}

static fmi2Status impl_fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte b[], size_t size)
{
    INSTANCE;
    size_t need;
    if (impl_fmi2SerializedFMUstateSize(c, state, &need) != fmi2OK)
        return fmi2Error;
    Snapshot *snap = snapshot_of(x, state, "fmi2SerializeFMUstate");
    if (!b || size < need)
        return say(x, fmi2Error, "%s: fmi2SerializeFMUstate: buffer of %zu bytes, need %zu", x->name, size, need);
    memcpy(b, "GAFS", 4);
    memcpy(b + HEADER, PyBytes_AS_STRING(snap->slave), need - HEADER);
    return fmi2OK;
}

static fmi2Status impl_fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size,
                                               fmi2FMUstate *state)
{
    INSTANCE;
    if (!b || !state || size < HEADER || memcmp(b, "GAFS", 4))
        return say(x, fmi2Error, "%s: fmi2DeSerializeFMUstate: not a serialised state of this FMU", x->name);
    if (size - HEADER > (size_t)PY_SSIZE_T_MAX)
        return say(x, fmi2Error, "%s: fmi2DeSerializeFMUstate: size %zu is larger than any state", x->name, size);
    PyGILState_STATE g = python_enter();
    PyObject *slave = PyBytes_FromStringAndSize(b + HEADER, (Py_ssize_t)(size - HEADER));
    fmi2Status s = fmi2OK;
    if (!slave)
        s = python_error(x, "fmi2DeSerializeFMUstate");
    else {
        fmi2FMUstate h = new_snapshot(x, slave, "fmi2DeSerializeFMUstate");
        if (h)
            *state = h;
        else
            s = fmi2Error;
    }
    python_leave(x, g);
    return s;
}

/* -- what this FMU does not provide (its modelDescription says so) -------------------------------- */
#define UNSUPPORTED(fn, what, params)                                                                     \
    static fmi2Status impl_##fn params                                                                    \
    {                                                                                                     \
        INSTANCE;                                                                                         \
        return say(x, fmi2Error, "%s: " #fn ": not supported (%s)", x->name, what);                       \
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

static fmi2Status impl_fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    INSTANCE;
    if (k != fmi2LastSuccessfulTime || !v)
        return say(x, fmi2Discard, "%s: fmi2GetRealStatus: only fmi2LastSuccessfulTime is provided", x->name);
    *v = x->time;
    return fmi2OK;
}

static fmi2Status impl_fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    INSTANCE;
    if (k != fmi2Terminated || !v)
        return say(x, fmi2Discard, "%s: fmi2GetBooleanStatus: only fmi2Terminated is provided", x->name);
    *v = 0; /* the slave never asks to end the simulation */
    return fmi2OK;
}

/* -- every instance function: a live handle, Python usable (freeing a state needs neither Python nor a
 * free depth), then the implementation inside a call, its messages delivered when it ends ---------- */
#define CALLS(ret, name, params, args)                                                                    \
    static fmi2Status name params                                                                         \
    {                                                                                                     \
        Call call_;                                                                                       \
        if (!enter(&call_, c, #name))                                                                     \
            return fmi2Error;                                                                             \
        fmi2Status status_ = strcmp(#name, "fmi2FreeFMUstate") ? refused_entry(call_.x, #name) : fmi2OK;  \
        if (status_ == fmi2OK)                                                                            \
            status_ = impl_##name args;                                                                   \
        leave(&call_);                                                                                    \
        return status_;                                                                                   \
    }
FMI2_INSTANCE_FUNCTIONS(CALLS)

/* -- the table the loader takes ------------------------------------------------------------------ */
#define ENTRY(ret, name, params, args) .name = name,
static const BridgeFunctions functions_table = {
    .fmi2Instantiate = instantiate,
    .fmi2FreeInstance = free_instance,
    FMI2_INSTANCE_FUNCTIONS(ENTRY)
};

EXPORT const BridgeFunctions *gyroalign_bridge_functions(const BridgeConfig *config)
{
    cfg = *config;
    return &functions_table;
}
