/* A hostile FMI 2.0 host for tests/test_hostile_host.py: every case attacks the FMU's linux64 binary
 * the way a careless or malicious host would, and prints one line "NAME STATUS ..." per call it checks.
 * The binary must answer each with a status (fmi2Error for misuse), never crash, hang or corrupt memory
 * (the test runs this host and the FMU's binary built with AddressSanitizer and UBSan).
 *
 *   hostile_host LIB GUID RESOURCES CASE VR_GAIN VR_U0 VR_COUNT VR_MODE VR_RUNNING [ARG]
 *
 * LIB is passed to dlopen as given (relative or absolute). The variables are the toy FMU's
 * (tests/fmu_toy): Real parameter gain, Real input u[0], Integer output count, String parameter mode,
 * Boolean input running. Cases:
 *   reentrant     a logger that calls fmi2GetString on the instance for every message
 *   reentrant-errors  the same with a bad value reference: each re-entry fails and logs again
 *   free-in-logger  a logger that frees the instance at its first message
 *   logger-lock   two threads; the logger takes a host lock, which one thread holds around fmi2DoStep
 *   fork          fork while another thread steps (its logger sleeps 1 ms); the child steps an instance
 *   same-instance-threads  two threads call one instance at once
 *   null-arrays   NULL value and value-reference arrays with n = 1, every getter and setter
 *   double-free   fmi2FreeInstance twice, then calls on the freed and on made-up handles, and an FMU
 *                 state passed to fmi2FreeFMUstate by value instead of by address
 *   reset-fail    fmi2Reset while the file ARG exists (the toy's constructor then fails), calls after it
 *   finalize      the host embeds Python (libpython ARG), finalises it, then calls and frees
 *   reinit        the same, but the host starts Python again before the calls on the old instance
 *   python-after  the FMU starts Python; then the host runs Python code (Py_Initialize, which does
 *                 nothing then, and PyGILState_Ensure around PyRun_SimpleString) and steps again
 *   chdir         after dlopen of a relative LIB, chdir to ARG (holding a planted bridge), instantiate
 *   names         a Latin-1 instance name and a 100 kB one
 *   integer-range fmi2GetInteger of a stored value outside the 32-bit range (the toy's count, gain = 7)
 *   deserialize   fmi2DeSerializeFMUstate with sizes too large to hold, then a valid step
 *   fuzz          ARG = "SEED CALLS": random calls with random (valid, stale, NULL, made-up) arguments
 * Exit code 0 unless the host itself failed (a load error, or an instance it needed was refused).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

typedef void *Component;
typedef void *State;
typedef unsigned int VR;
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, int);
    void *componentEnvironment;
} Callbacks;

static struct {
    Component (*instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
    void (*free_instance)(Component);
    int (*setup)(Component, int, double, double, int, double);
    int (*enter_init)(Component), (*exit_init)(Component), (*terminate)(Component), (*reset)(Component);
    int (*get_real)(Component, const VR *, size_t, double *), (*set_real)(Component, const VR *, size_t, const double *);
    int (*get_integer)(Component, const VR *, size_t, int *), (*set_integer)(Component, const VR *, size_t, const int *);
    int (*get_boolean)(Component, const VR *, size_t, int *), (*set_boolean)(Component, const VR *, size_t, const int *);
    int (*get_string)(Component, const VR *, size_t, const char **);
    int (*set_string)(Component, const VR *, size_t, const char *const *);
    int (*get_state)(Component, State *), (*set_state)(Component, State), (*free_state)(Component, State *);
    int (*state_size)(Component, State, size_t *), (*serialize)(Component, State, char *, size_t);
    int (*deserialize)(Component, const char *, size_t, State *);
    int (*do_step)(Component, double, double, int);
    int (*get_real_status)(Component, int, double *);
} F;

static const char *lib_path, *guid, *resources;
static VR vr_gain, vr_u0, vr_count, vr_mode, vr_running;

/* -- loggers ---------------------------------------------------------------------------------------- */
static void print_message(int status, const char *category, const char *fmt, va_list ap)
{
    fprintf(stderr, "LOG %d %s: ", status, category ? category : "");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
}

static void plain_logger(void *env, const char *name, int status, const char *category, const char *fmt, ...)
{
    (void)env;
    (void)name;
    va_list ap;
    va_start(ap, fmt);
    print_message(status, category, fmt, ap);
    va_end(ap);
}

static Component logged; /* the instance the re-entrant loggers act on */
static VR reentry_vr;     /* the String the re-entrant logger gets (a bad one: every re-entry logs again) */
static int messages, reentries;

static void reentrant_logger(void *env, const char *name, int status, const char *category, const char *fmt, ...)
{
    (void)env;
    (void)name;
    va_list ap;
    va_start(ap, fmt);
    print_message(status, category, fmt, ap);
    va_end(ap);
    messages++;
    const char *mode = NULL;
    reentries++;
    int s = F.get_string(logged, &reentry_vr, 1, &mode);
    fprintf(stderr, "REENTRY %d %s\n", s, s == 0 && mode ? mode : "-");
}

static void freeing_logger(void *env, const char *name, int status, const char *category, const char *fmt, ...)
{
    (void)env;
    (void)name;
    va_list ap;
    va_start(ap, fmt);
    print_message(status, category, fmt, ap);
    va_end(ap);
    if (logged) {
        F.free_instance(logged);
        logged = NULL;
    }
}

static pthread_mutex_t host_lock = PTHREAD_MUTEX_INITIALIZER;
static void locking_logger(void *env, const char *name, int status, const char *category, const char *fmt, ...)
{
    (void)env;
    (void)name;
    (void)status;
    (void)category;
    (void)fmt;
    pthread_mutex_lock(&host_lock);
    messages++;
    usleep(100);
    pthread_mutex_unlock(&host_lock);
}

static void slow_logger(void *env, const char *name, int status, const char *category, const char *fmt, ...)
{
    (void)env;
    (void)name;
    (void)status;
    (void)category;
    (void)fmt;
    usleep(1000);
}

static Callbacks callbacks(void (*logger)(void *, const char *, int, const char *, const char *, ...))
{
    return (Callbacks){.logger = logger, .allocateMemory = calloc, .freeMemory = free};
}

/* -- helpers ---------------------------------------------------------------------------------------- */
static void *lib;
static void load(void)
{
    lib = dlopen(lib_path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "HOST cannot load %s: %s\n", lib_path, dlerror());
        exit(2);
    }
#define SYM(field, name) *(void **)&F.field = dlsym(lib, name)
    SYM(instantiate, "fmi2Instantiate");
    SYM(free_instance, "fmi2FreeInstance");
    SYM(setup, "fmi2SetupExperiment");
    SYM(enter_init, "fmi2EnterInitializationMode");
    SYM(exit_init, "fmi2ExitInitializationMode");
    SYM(terminate, "fmi2Terminate");
    SYM(reset, "fmi2Reset");
    SYM(get_real, "fmi2GetReal");
    SYM(set_real, "fmi2SetReal");
    SYM(get_integer, "fmi2GetInteger");
    SYM(set_integer, "fmi2SetInteger");
    SYM(get_boolean, "fmi2GetBoolean");
    SYM(set_boolean, "fmi2SetBoolean");
    SYM(get_string, "fmi2GetString");
    SYM(set_string, "fmi2SetString");
    SYM(get_state, "fmi2GetFMUstate");
    SYM(set_state, "fmi2SetFMUstate");
    SYM(free_state, "fmi2FreeFMUstate");
    SYM(state_size, "fmi2SerializedFMUstateSize");
    SYM(serialize, "fmi2SerializeFMUstate");
    SYM(deserialize, "fmi2DeSerializeFMUstate");
    SYM(do_step, "fmi2DoStep");
    SYM(get_real_status, "fmi2GetRealStatus");
}

static Component make(const char *name, const Callbacks *cb)
{
    Component c = F.instantiate(name, 1, guid, resources, cb, 0, 0);
    if (!c) {
        printf("instantiate NULL\n");
        fflush(stdout);
        exit(3);
    }
    return c;
}

/* instantiated -> step mode with gain ``gain`` */
static int initialise(Component c, double gain)
{
    int s = F.setup(c, 0, 0.0, 0.0, 0, 0.0);
    s |= F.enter_init(c);
    s |= F.set_real(c, &vr_gain, 1, &gain);
    s |= F.exit_init(c);
    return s;
}

static void show(const char *what, int status)
{
    printf("%s %d\n", what, status);
    fflush(stdout);
}

/* -- cases ------------------------------------------------------------------------------------------ */
static void case_reentrant(void)
{
    Callbacks cb = callbacks(reentrant_logger);
    reentry_vr = vr_mode;
    logged = make("reentrant", &cb);
    VR bad = 100000;
    double v;
    show("get-bad-vr", F.get_real(logged, &bad, 1, &v));
    F.setup(logged, 0, 0.0, 0.0, 0, 0.0);
    F.enter_init(logged);
    const char *mode = "bogus";
    show("set-mode", F.set_string(logged, &vr_mode, 1, &mode));
    show("exit-init", F.exit_init(logged)); /* the slave queues its message(s) */
    printf("messages %d reentries %d\n", messages, reentries);
    F.free_instance(logged);
}

/* the logger's own call fails and logs, whose logger call fails and logs ...: bounded, not a stack overflow */
static void case_reentrant_errors(void)
{
    Callbacks cb = callbacks(reentrant_logger);
    reentry_vr = 100000;
    logged = make("reentrant-errors", &cb);
    VR bad = 100000;
    double v;
    show("get-bad-vr", F.get_real(logged, &bad, 1, &v));
    printf("messages %d reentries %d\n", messages, reentries);
    F.free_instance(logged);
}

static void case_free_in_logger(void)
{
    Callbacks cb = callbacks(freeing_logger);
    Component c = logged = make("freed-by-its-logger", &cb);
    VR bad = 100000;
    double v;
    show("get-bad-vr", F.get_real(c, &bad, 1, &v)); /* the logger frees c */
    show("after-free-get", F.get_real(c, &vr_u0, 1, &v));
    show("after-free-step", F.do_step(c, 0.0, 0.01, 1));
    F.free_instance(c);
    show("freed-twice", 0);
}

static Component pair[2];
static volatile int stop_stepping;

static void *step_discarding(void *arg)
{
    /* a NaN input: every doStep discards with a message (the slave's, copied out under the GIL) */
    Component c = arg;
    double nan = __builtin_nan("");
    for (int i = 0; i < 300 && !stop_stepping; i++) {
        F.set_real(c, &vr_u0, 1, &nan);
        F.do_step(c, 0.0, 0.01, 1);
    }
    return NULL;
}

static void *step_under_host_lock(void *arg)
{
    Component c = arg;
    double u = 0.1;
    for (int i = 0; i < 300; i++) {
        pthread_mutex_lock(&host_lock);
        F.set_real(c, &vr_u0, 1, &u);
        int s = F.do_step(c, i * 0.01, 0.01, 1);
        pthread_mutex_unlock(&host_lock);
        if (s) {
            show("locked-step", s);
            break;
        }
    }
    return NULL;
}

static void case_logger_lock(void)
{
    Callbacks cb = callbacks(locking_logger);
    for (int i = 0; i < 2; i++) {
        pair[i] = make(i ? "locked" : "discarding", &cb);
        initialise(pair[i], 2.0);
    }
    pthread_t a, b;
    pthread_create(&a, NULL, step_discarding, pair[0]);
    pthread_create(&b, NULL, step_under_host_lock, pair[1]);
    pthread_join(a, NULL);
    pthread_join(b, NULL);
    printf("logger-lock done messages %d\n", messages);
    F.free_instance(pair[0]);
    F.free_instance(pair[1]);
}

static long busy_errors[2];
static void *hammer(void *arg)
{
    /* both threads get a String (a call into Python) and set a Real of the same instance: one call at a
     * time, a call while the other thread's runs refused */
    long who = (long)arg;
    double u = 0.1;
    const char *mode;
    for (int i = 0; i < 2000; i++) {
        int s = F.get_string(pair[0], &vr_mode, 1, &mode), t = F.set_real(pair[0], &vr_u0, 1, &u);
        busy_errors[who] += (s == 3) + (t == 3);
    }
    return NULL;
}

static void case_same_instance_threads(void)
{
    Callbacks cb = callbacks(plain_logger);
    pair[0] = make("shared", &cb);
    initialise(pair[0], 2.0);
    pthread_t a, b;
    pthread_create(&a, NULL, hammer, (void *)0L);
    pthread_create(&b, NULL, hammer, (void *)1L);
    pthread_join(a, NULL);
    pthread_join(b, NULL);
    printf("errors %ld %ld\n", busy_errors[0], busy_errors[1]);
    double y;
    show("get-after", F.get_real(pair[0], &vr_u0, 1, &y));
    F.free_instance(pair[0]);
}

static void case_fork(void)
{
    Callbacks cb = callbacks(slow_logger);
    for (int i = 0; i < 2; i++) {
        pair[i] = make(i ? "child's" : "stepping", &cb);
        initialise(pair[i], 2.0);
    }
    pthread_t t;
    pthread_create(&t, NULL, step_discarding, pair[0]);
    for (int k = 0; k < 5; k++) {
        usleep(3000);
        fflush(stdout);
        pid_t pid = fork();
        if (pid == 0) {
            double y;
            int s1 = F.do_step(pair[1], 0.0, 0.01, 1), s2 = F.get_real(pair[1], &vr_u0, 1, &y);
            char line[64];
            int n = snprintf(line, sizeof line, "child %d step %d get %d\n", k, s1, s2);
            if (write(1, line, (size_t)n) < 0)
                _exit(5);
            _exit(0);
        }
        int status = -1;
        waitpid(pid, &status, 0);
        printf("child %d exit %d\n", k, WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status));
    }
    stop_stepping = 1;
    pthread_join(t, NULL);
    show("parent-step", F.do_step(pair[1], 0.0, 0.01, 1));
    F.free_instance(pair[0]);
    F.free_instance(pair[1]);
}

static void case_null_arrays(void)
{
    Callbacks cb = callbacks(plain_logger);
    Component c = make("null-arrays", &cb);
    show("get-real-null-values", F.get_real(c, &vr_u0, 1, NULL));
    show("get-integer-null-values", F.get_integer(c, &vr_count, 1, NULL));
    show("get-boolean-null-values", F.get_boolean(c, &vr_running, 1, NULL));
    show("get-string-null-values", F.get_string(c, &vr_mode, 1, NULL));
    show("set-real-null-values", F.set_real(c, &vr_u0, 1, NULL));
    show("set-integer-null-values", F.set_integer(c, &vr_count, 1, NULL));
    show("set-boolean-null-values", F.set_boolean(c, &vr_running, 1, NULL));
    show("set-string-null-values", F.set_string(c, &vr_mode, 1, NULL));
    double v;
    show("get-real-null-vr", F.get_real(c, NULL, 1, &v));
    show("get-real-none", F.get_real(c, NULL, 0, NULL));
    show("get-state-null", F.get_state(c, NULL));
    show("state-size-null", F.state_size(c, NULL, NULL));
    show("deserialize-null", F.deserialize(c, NULL, 100, NULL));
    show("instantiate-null-callbacks", F.instantiate("x", 1, guid, resources, NULL, 0, 0) != NULL);
    F.free_instance(c);
}

static void case_double_free(void)
{
    Callbacks cb = callbacks(plain_logger);
    Component c = make("freed", &cb);
    State s = NULL;
    initialise(c, 2.0);
    F.get_state(c, &s);
    F.free_instance(c);
    F.free_instance(c);
    double v;
    show("freed-step", F.do_step(c, 0.0, 0.01, 1));
    show("freed-get", F.get_real(c, &vr_u0, 1, &v));
    show("freed-reset", F.reset(c));
    show("freed-free-state", F.free_state(c, &s));
    Component d = make("alive", &cb); /* may reuse the slot: the old handle must still be refused */
    show("stale-get", F.get_real(c, &vr_u0, 1, &v));
    show("stale-state-in-new", F.set_state(d, s));
    show("made-up-handle", F.get_real((Component)(uintptr_t)0x1234, &vr_u0, 1, &v));
    show("made-up-pointer", F.do_step((Component)&v, 0.0, 0.01, 1));
    show("null-handle", F.do_step(NULL, 0.0, 0.01, 1));
    State made_up = (State)&v;
    show("made-up-state", F.free_state(d, &made_up));
    State t = NULL;
    F.get_state(d, &t);
    show("free-state", F.free_state(d, &t));
    State again = t;
    show("free-state-null", F.free_state(d, &again)); /* t is NULL now: nothing to free */
    State u = NULL;
    F.get_state(d, &u);
    show("free-state-by-value", F.free_state(d, (State *)u)); /* the state, not its address (fmusim 0.0.39) */
    show("free-state-by-value-again", F.free_state(d, &u));   /* u still names it: freed already */
    show("alive-get", F.get_real(d, &vr_u0, 1, &v));
    F.free_instance(d);
    F.free_instance(NULL);
}

static void case_reset_fail(const char *flag)
{
    Callbacks cb = callbacks(plain_logger);
    Component c = make("reset-fails", &cb);
    initialise(c, 2.0);
    State s = NULL;
    show("get-state", F.get_state(c, &s));
    FILE *f = fopen(flag, "w");
    if (f)
        fclose(f);
    show("reset", F.reset(c));
    double v;
    int k;
    const char *m;
    show("after-get-state", F.get_state(c, &s));
    show("after-set-state", F.set_state(c, s));
    show("after-get-real", F.get_real(c, &vr_u0, 1, &v));
    show("after-get-integer", F.get_integer(c, &vr_count, 1, &k));
    show("after-get-string", F.get_string(c, &vr_mode, 1, &m));
    show("after-step", F.do_step(c, 0.0, 0.01, 1));
    size_t n;
    show("after-state-size", F.state_size(c, s, &n));
    show("after-free-state", F.free_state(c, &s));
    unlink(flag);
    show("reset-again", F.reset(c));
    show("initialise", initialise(c, 2.0));
    show("step", F.do_step(c, 0.0, 0.01, 1));
    F.free_instance(c);
}

/* the host's own Python: initialise, finalise and the calls on an instance it outlives (``again``: the
 * host starts a new interpreter first) */
static void outlive_python(const char *libpython, int again)
{
    void *py = dlopen(libpython, RTLD_NOW | RTLD_GLOBAL);
    if (!py) {
        fprintf(stderr, "HOST cannot load %s: %s\n", libpython, dlerror());
        exit(2);
    }
    void (*initialize)(void) = (void (*)(void))dlsym(py, "Py_Initialize");
    int (*finalize)(void) = (int (*)(void))dlsym(py, "Py_FinalizeEx");
    int (*run)(const char *) = (int (*)(const char *))dlsym(py, "PyRun_SimpleString");
    initialize();
    show("host-python", run("import sys; sys.stdout.write('HOST PYTHON %s\\n' % sys.version.split()[0]); "
                            "sys.stdout.flush()"));
    Callbacks cb = callbacks(plain_logger);
    Component c = make("outlives-python", &cb);
    show("initialise", initialise(c, 2.0));
    show("step", F.do_step(c, 0.0, 0.01, 1));
    State s = NULL;
    show("get-state", F.get_state(c, &s));
    show("finalize", finalize());
    if (again) {
        initialize();
        show("host-python-again", run("import sys; sys.stdout.write('HOST PYTHON AGAIN\\n'); sys.stdout.flush()"));
    }
    double v;
    const char *m;
    show("after-step", F.do_step(c, 0.01, 0.01, 1));
    show("after-get-real", F.get_real(c, &vr_u0, 1, &v));
    show("after-get-string", F.get_string(c, &vr_mode, 1, &m));
    show("after-reset", F.reset(c));
    show("after-free-state", F.free_state(c, &s));
    F.free_instance(c);
    show("after-free", 0);
    if (!again)
        show("after-instantiate", F.instantiate("late", 1, guid, resources, &cb, 0, 0) != NULL);
}

static void case_finalize(const char *libpython) { outlive_python(libpython, 0); }

static void case_reinit(const char *libpython) { outlive_python(libpython, 1); }

static void case_python_after(void)
{
    Callbacks cb = callbacks(plain_logger);
    Component c = make("starts-python", &cb);
    show("initialise", initialise(c, 2.0));
    show("step", F.do_step(c, 0.0, 0.01, 1));
    void (*initialize)(void) = (void (*)(void))dlsym(RTLD_DEFAULT, "Py_Initialize");
    int (*ensure)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    void (*release)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    int (*run)(const char *) = (int (*)(const char *))dlsym(RTLD_DEFAULT, "PyRun_SimpleString");
    if (!initialize || !ensure || !release || !run) {
        fprintf(stderr, "HOST: no libpython in the process after the FMU started\n");
        exit(2);
    }
    initialize();
    int g = ensure();
    show("host-python", run("import sys; sys.stdout.write('HOST PYTHON %s\\n' % sys.version.split()[0]); "
                            "sys.stdout.flush()"));
    release(g);
    show("step-after", F.do_step(c, 0.01, 0.01, 1));
    F.free_instance(c);
}

static void case_chdir(const char *where)
{
    if (chdir(where)) {
        perror("chdir");
        exit(2);
    }
    Callbacks cb = callbacks(plain_logger);
    Component c = make("moved", &cb);
    show("initialise", initialise(c, 2.0));
    show("step", F.do_step(c, 0.0, 0.01, 1));
    F.free_instance(c);
}

static void case_names(void)
{
    Callbacks cb = callbacks(plain_logger);
    Component c = make("Pr\xfc" "fstand", &cb);
    show("latin1-initialise", initialise(c, 2.0));
    VR bad = 100000;
    double v;
    show("latin1-bad-vr", F.get_real(c, &bad, 1, &v));
    F.free_instance(c);
    size_t n = 100000;
    char *long_name = malloc(n + 1);
    memset(long_name, 'N', n);
    long_name[n] = '\0';
    c = make(long_name, &cb);
    show("long-bad-vr", F.get_real(c, &bad, 1, &v));
    F.free_instance(c);
    free(long_name);
}

static void case_integer_range(void)
{
    Callbacks cb = callbacks(plain_logger);
    Component c = make("integer-range", &cb);
    show("initialise", initialise(c, 7.0));
    show("step", F.do_step(c, 0.0, 0.01, 1));
    int k = 0;
    show("get-integer", F.get_integer(c, &vr_count, 1, &k));
    F.free_instance(c);
}

static void case_deserialize(void)
{
    Callbacks cb = callbacks(plain_logger);
    Component c = make("deserialize", &cb);
    initialise(c, 2.0);
    State s = NULL;
    show("get-state", F.get_state(c, &s));
    size_t n = 0;
    F.state_size(c, s, &n);
    char *buf = malloc(n);
    show("serialize", F.serialize(c, s, buf, n));
    State t = NULL;
    show("deserialize-max", F.deserialize(c, buf, SIZE_MAX, &t));
    show("deserialize-huge", F.deserialize(c, buf, (size_t)1 << 46, &t)); /* no Python exception left set */
    show("step-after", F.do_step(c, 0.0, 0.01, 1));
    show("deserialize", F.deserialize(c, buf, n, &t));
    show("set-state", F.set_state(c, t)); /* back to t = 0 */
    show("step", F.do_step(c, 0.0, 0.01, 1));
    F.free_state(c, &t);
    F.free_state(c, &s);
    free(buf);
    F.free_instance(c);
}

/* -- fuzz: random calls on two instances, their states, stale and made-up handles ------------------- */
static uint64_t rng_state;
static unsigned rnd(unsigned n)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return (unsigned)(rng_state % n);
}

static void case_fuzz(const char *arg)
{
    unsigned long long seed = 1;
    long calls = 1000;
    sscanf(arg, "%llu %ld", &seed, &calls);
    rng_state = seed * 2654435761u + 88172645463325252ull;
    Callbacks cb = callbacks(plain_logger);
    Component live[2] = {NULL, NULL}, stale[4] = {NULL, (Component)(uintptr_t)0x100000001ull, NULL, NULL};
    State states[4] = {NULL, NULL, NULL, NULL};
    long counts[6] = {0};
    double times[2] = {0, 0};
    char buf[1 << 16];
    VR vrs[] = {vr_gain, vr_u0, vr_count, vr_mode, vr_running, 0, 1, 2, 100000, 0xffffffffu};
    for (long i = 0; i < calls; i++) {
        int who = (int)rnd(2);
        if (!live[who]) {
            live[who] = F.instantiate(rnd(4) ? "fuzz" : "fuzz-\xff\xfe", 1, rnd(20) ? guid : "{wrong}", resources, &cb,
                                      0, (int)rnd(2));
            times[who] = 0;
            continue;
        }
        Component c = rnd(10) ? live[who] : stale[rnd(4)];
        VR vr[3] = {vrs[rnd(10)], vrs[rnd(10)], vrs[rnd(10)]};
        size_t n = rnd(4);
        double r[3] = {rnd(3) ? 0.5 : __builtin_nan(""), -1e300, 7.0};
        int k[3] = {(int)rnd(3) - 1, 2147483647, -2147483647 - 1};
        const char *str[3] = {rnd(2) ? "add" : "hold", "\xff\xfe", "%s%n"};
        const char *got[3];
        State *st = &states[rnd(4)];
        size_t size = 0;
        int s = 0;
        switch (rnd(22)) {
        case 0: s = F.setup(c, (int)rnd(2), 1e-6, rnd(5) ? 0.0 : __builtin_nan(""), (int)rnd(2), 10.0); break;
        case 1: s = F.enter_init(c); break;
        case 2: s = F.exit_init(c); break;
        case 3:
        case 4: s = F.do_step(c, times[who], rnd(6) ? 0.01 : 0.015, 1); if (!s) times[who] += 0.01; break;
        case 5: s = F.terminate(c); break;
        case 6: s = F.reset(c); times[who] = 0; break;
        case 7: s = F.get_real(c, rnd(8) ? vr : NULL, n, rnd(8) ? r : NULL); break;
        case 8: s = F.set_real(c, vr, n, r); break;
        case 9: s = F.get_integer(c, vr, n, rnd(8) ? k : NULL); break;
        case 10: s = F.set_integer(c, vr, n, k); break;
        case 11: s = F.get_boolean(c, vr, n, k); break;
        case 12: s = F.set_boolean(c, vr, n, rnd(8) ? k : NULL); break;
        case 13: s = F.get_string(c, vr, n, got); break;
        case 14: s = F.set_string(c, vr, n, str); break;
        case 15: s = F.get_state(c, st); break;
        case 16: s = F.set_state(c, *st); break;
        case 17: s = F.free_state(c, st); break;
        case 18:
            s = F.state_size(c, *st, &size);
            if (!s && size <= sizeof buf && !(s = F.serialize(c, *st, buf, rnd(4) ? size : size / 2)) && rnd(2)) {
                if (rnd(3) == 0)
                    buf[rnd((unsigned)size)] ^= (char)(1 + rnd(255));
                s = F.deserialize(c, buf, rnd(6) ? size : size + 7, st);
            }
            break;
        case 19: s = F.get_real_status(c, (int)rnd(4), r); break;
        case 20:
            if (c == live[who]) {
                F.free_instance(c);
                stale[rnd(4)] = c;
                live[who] = NULL;
            }
            break;
        default: s = F.set_real(c, &vr_u0, 1, r); break;
        }
        counts[s >= 0 && s <= 5 ? s : 5]++;
    }
    for (int w = 0; w < 2; w++)
        if (live[w])
            F.free_instance(live[w]);
    printf("fuzz %ld calls: ok %ld warning %ld discard %ld error %ld fatal %ld other %ld\n", calls, counts[0],
           counts[1], counts[2], counts[3], counts[4], counts[5]);
}

int main(int argc, char **argv)
{
    if (argc < 10) {
        fprintf(stderr, "usage: %s LIB GUID RESOURCES CASE VR_GAIN VR_U0 VR_COUNT VR_MODE VR_RUNNING [ARG]\n",
                argv[0]);
        return 2;
    }
    lib_path = argv[1];
    guid = argv[2];
    resources = argv[3];
    const char *which = argv[4], *arg = argc > 10 ? argv[10] : "";
    vr_gain = (VR)strtoul(argv[5], NULL, 10);
    vr_u0 = (VR)strtoul(argv[6], NULL, 10);
    vr_count = (VR)strtoul(argv[7], NULL, 10);
    vr_mode = (VR)strtoul(argv[8], NULL, 10);
    vr_running = (VR)strtoul(argv[9], NULL, 10);
    alarm(240); /* a hang ends as SIGALRM, not as a stuck test */
    load();
    static const struct {
        const char *name;
        void (*run)(void);
    } plain[] = {{"reentrant", case_reentrant},   {"reentrant-errors", case_reentrant_errors},
                 {"free-in-logger", case_free_in_logger},
                 {"logger-lock", case_logger_lock}, {"fork", case_fork},
                 {"same-instance-threads", case_same_instance_threads},
                 {"null-arrays", case_null_arrays}, {"double-free", case_double_free},
                 {"names", case_names},             {"integer-range", case_integer_range},
                 {"deserialize", case_deserialize}, {"python-after", case_python_after}};
    static const struct {
        const char *name;
        void (*run)(const char *);
    } with_arg[] = {{"reset-fail", case_reset_fail}, {"finalize", case_finalize}, {"reinit", case_reinit},
                    {"chdir", case_chdir},
                    {"fuzz", case_fuzz}};
    for (size_t i = 0; i < sizeof plain / sizeof *plain; i++)
        if (!strcmp(which, plain[i].name)) {
            plain[i].run();
            printf("END\n");
            return 0;
        }
    for (size_t i = 0; i < sizeof with_arg / sizeof *with_arg; i++)
        if (!strcmp(which, with_arg[i].name)) {
            with_arg[i].run(arg);
            printf("END\n");
            return 0;
        }
    fprintf(stderr, "unknown case %s\n", which);
    return 2;
}
