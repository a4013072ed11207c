/* The FMU's linux64 binary, binaries/linux64/<modelIdentifier>.so: finds a
 * Python and hands every FMI 2.0 call to the bridge compiled for that Python.
 *
 * Why two libraries: the bridge (fmi2_bridge.c) calls the Python C API, so it
 * cannot be loaded before a libpython is in the process's global symbol
 * scope. This file has no Python dependency. The FMU carries one bridge per
 * supported CPython version, <modelIdentifier>_bridge_cp<XY>.so, each serving
 * any FMU (the FMU's identifiers are passed to it at run time). On the first
 * fmi2Instantiate it
 *   1. looks for a running Python in the host (dlsym(RTLD_DEFAULT,
 *      "Py_IsInitialized"): fmpy, libcosimpy, any Python host) and takes the
 *      bridge of its version, which imports numpy from that interpreter's
 *      sys.path; else
 *   2. (a C host: fmusim, the FMU Compliance Checker, a C++ tool) tries, in
 *      order, the python executable named by $GYROALIGN_PYTHON, the one
 *      recorded at build time and python3 on PATH: it runs each once,
 *      isolated (-I), with GA_PROBE (gyroalign/packaging/bridge.py), which
 *      prints its version, shared libpython, home and installation import
 *      path (stdlib, lib-dynload, site-packages) and whether numpy imports
 *      from that path. The first of a version this FMU carries, with a shared
 *      libpython and numpy, is used: its libpython dlopened RTLD_GLOBAL, the
 *      interpreter started with that home and path by the bridge;
 *   3. dlopens the bridge beside this file and takes its function table.
 * "Beside this file" is the absolute, symlink-free path resolved when this
 * library is loaded (a constructor), so a host that dlopened a relative path
 * and then changed its working folder still loads the FMU's own bridge.
 * If no Python fits, fmi2Instantiate logs one message naming every candidate
 * and why it was refused, and what to install or set, and returns NULL.
 *
 * The table is resolved once; every FMI call then costs one indirect call.
 * Unloading this library unloads the bridge (unless the bridge keeps itself
 * loaded, see interpreter_cell in fmi2_bridge.c); a libpython this file
 * loaded stays loaded, because the interpreter the bridge started is never
 * finalised.
 *
 * Compiled by gyroalign/packaging/bridge.py with -include <generated config header>.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <pthread.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "fmi2_api.h"

#define EXPORT __attribute__((visibility("default")))

extern char **environ;
static pthread_once_t once = PTHREAD_ONCE_INIT;
static void *bridge_lib;
static const BridgeFunctions *bridge;
static char *load_error; /* why there is no bridge (malloc'd), NULL until a load failed */
static char stem[PATH_MAX]; /* this file's absolute path without ".so" */
static BridgeConfig config = {GA_MODEL_IDENTIFIER, GA_GUID, GA_PACKAGE, GA_SLAVE_MODULE, "", NULL};

/* append to a malloc'd text (NULL: start one); the text, or the old one if out of memory */
static char *append(char *text, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static char *append(char *text, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    char *more = NULL, *joined = NULL;
    int ok = vasprintf(&more, fmt, ap) >= 0;
    va_end(ap);
    if (ok && asprintf(&joined, "%s%s", text ? text : "", more) >= 0) {
        free(text);
        text = joined;
    }
    free(more);
    return text;
}

static void fail(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void fail(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    char *text = NULL;
    if (vasprintf(&text, fmt, ap) < 0)
        text = NULL;
    va_end(ap);
    free(load_error);
    load_error = text;
}

/* the bridge of Python ``version`` ("3.12") beside this file; "" if this FMU carries none */
static const char *bridge_of(const char *version, char *out, size_t size)
{
    unsigned major, minor;
    if (sscanf(version, "%u.%u", &major, &minor) != 2 ||
        snprintf(out, size, "%s_bridge_cp%u%u.so", stem, major, minor) >= (int)size || access(out, R_OK))
        out[0] = '\0';
    return out;
}

/* -- a Python found at run time (a C host) ----------------------------------------------------- */
/* GA_PROBE's lines: version, libpython, home, include folder, numpy ("ok" or why not), the import path */
typedef struct {
    char *output;        /* what it printed, split into lines in place */
    const char **fields; /* every line, NULL-terminated */
    const char *version, *library, *home, *numpy;
    const char **path; /* fields' tail from the sixth line on */
} Probe;

/* ``name`` as an executable file: itself if it has a '/', else the first on PATH; NULL if none */
static char *executable(const char *name)
{
    if (strchr(name, '/'))
        return access(name, X_OK) ? NULL : strdup(name);
    const char *path = getenv("PATH");
    for (const char *p = path ? path : ""; *p;) {
        size_t n = strcspn(p, ":");
        char *cand = NULL;
        if (n && asprintf(&cand, "%.*s/%s", (int)n, p, name) >= 0 && !access(cand, X_OK))
            return cand;
        free(cand);
        p += n + (p[n] == ':');
    }
    return NULL;
}

/* run ``exe`` -I -c GA_PROBE numpy and parse what it prints; 0 with the reason in *why (malloc'd) */
static int probe(const char *exe, Probe *out, char **why)
{
    int fd[2];
    if (pipe2(fd, O_CLOEXEC)) {
        *why = strdup("cannot make a pipe");
        return 0;
    }
    posix_spawn_file_actions_t acts;
    posix_spawn_file_actions_init(&acts);
    posix_spawn_file_actions_adddup2(&acts, fd[1], 1);
    posix_spawn_file_actions_addopen(&acts, 2, "/dev/null", O_WRONLY, 0);
    char *argv[] = {(char *)exe, "-I", "-c", (char *)GA_PROBE, "numpy", NULL};
    pid_t pid;
    int err = posix_spawn(&pid, exe, &acts, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&acts);
    close(fd[1]);
    size_t len = 0, cap = 0;
    char *buf = NULL;
    for (ssize_t got = 1; !err && got > 0;) {
        if (len + 4096 + 1 > cap) {
            char *more = realloc(buf, cap = 2 * cap + 8192);
            if (!more)
                break;
            buf = more;
        }
        got = read(fd[0], buf + len, cap - len - 1);
        len += got > 0 ? (size_t)got : 0;
    }
    close(fd[0]);
    int status = 0;
    if (!err)
        while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
        }
    if (err || !buf || !WIFEXITED(status) || WEXITSTATUS(status)) {
        free(buf);
        *why = err ? append(NULL, "cannot run it (%s)", strerror(err))
                   : append(NULL, "running it failed (wait status %d)", status);
        return 0;
    }
    buf[len] = '\0';
    size_t lines = 1;
    for (char *c = buf; *c; c++)
        lines += *c == '\n';
    const char **field = calloc(lines + 1, sizeof *field);
    if (!field) {
        free(buf);
        *why = strdup("out of memory");
        return 0;
    }
    size_t k = 0;
    for (char *line = buf, *end; line && *line; line = end ? end + 1 : NULL) {
        end = strchr(line, '\n');
        if (end)
            *end = '\0';
        field[k++] = line;
    }
    if (k < 5) {
        free(buf);
        free(field);
        *why = strdup("it printed no Python record");
        return 0;
    }
    *out = (Probe){.output = buf, .fields = field, .version = field[0], .library = field[1], .home = field[2],
                   .numpy = field[4], .path = field + 5};
    return 1;
}

static void forget(Probe *p)
{
    free(p->output);
    free(p->fields);
    *p = (Probe){0};
}

static Probe chosen; /* the Python found for a C host (choose_python) */

/* the reason ``p`` cannot serve this FMU in a process that has ``loaded`` ("" for none), or NULL */
static char *refusal(const Probe *p, const char *loaded)
{
    char bridge_file[PATH_MAX + 32], *why = NULL;
    if (loaded[0] && strcmp(p->version, loaded))
        why = append(NULL, "Python %s, but the process already has libpython %s loaded", p->version, loaded);
    else if (!bridge_of(p->version, bridge_file, sizeof bridge_file)[0])
        why = append(NULL, "Python %s, a version this FMU carries no bridge for", p->version);
    else if (!loaded[0] && !p->library[0])
        why = append(NULL, "Python %s without a shared libpython (a static build cannot be loaded)", p->version);
    else if (strcmp(p->numpy, "ok")) {
        why = append(NULL, "Python %s: numpy not found in", p->version);
        for (const char **d = p->path; *d; d++)
            why = append(why, "%s %s", d == p->path ? "" : ",", *d);
        why = append(why, " (%s)", p->numpy);
    }
    return why;
}

/* the first candidate Python that serves this FMU: its libpython loaded (unless ``loaded``, the
 * version of one already in the process), ``config`` set to its home and path; else load_error */
static const char *choose_python(const char *loaded, char *bridge_file, size_t size)
{
    const char *env = getenv("GYROALIGN_PYTHON");
    const struct {
        const char *name, *label;
    } cands[] = {{env && env[0] ? env : NULL, "$GYROALIGN_PYTHON"}, {GA_PYTHON_EXECUTABLE, "recorded at build"},
                 {"python3", "python3 on PATH"}};
    char *tried = NULL;
    for (size_t i = 0; i < sizeof cands / sizeof *cands; i++) {
        if (!cands[i].name || !cands[i].name[0])
            continue;
        char *exe = executable(cands[i].name), *why = NULL;
        Probe p;
        if (!exe)
            why = strdup("no such executable");
        else if (probe(exe, &p, &why)) {
            why = refusal(&p, loaded);
            if (!why && !loaded[0] && !dlopen(p.library, RTLD_NOW | RTLD_GLOBAL))
                why = append(NULL, "cannot load its libpython %s: %s", p.library, dlerror());
            if (!why) {
                bridge_of(p.version, bridge_file, size);
                chosen = p; /* its strings are the config's, kept while this library is loaded */
                config.python_home = chosen.home;
                config.python_path = chosen.path;
                free(tried);
                free(exe);
                return bridge_file;
            }
            forget(&p);
        }
        tried = append(tried, "%s%s (%s): %s", tried ? "; " : "", cands[i].name, cands[i].label,
                       why ? why : "out of memory");
        free(why);
        free(exe);
    }
    fail("no Python to run this FMU with (it needs CPython %s with a shared libpython and numpy); tried: %s. "
         "Install numpy into one of them (python -m pip install numpy), or set GYROALIGN_PYTHON to the python "
         "executable of a CPython %s that has numpy.",
         GA_BRIDGE_VERSIONS, tried ? tried : "nothing (no candidate set)", GA_BRIDGE_VERSIONS);
    free(tried);
    return NULL;
}

/* the bridge for this process's Python: the running interpreter's, else one found (choose_python) */
static const char *find_python(char *bridge_file, size_t size)
{
    const char *(*version)(void) = (const char *(*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
    int (*running)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (!version || !running)
        return choose_python("", bridge_file, size);
    const char *v = version();
    unsigned major = 0, minor = 0;
    char mm[32];
    sscanf(v, "%u.%u", &major, &minor);
    snprintf(mm, sizeof mm, "%u.%u", major, minor);
    if (!running())
        return choose_python(mm, bridge_file, size); /* a libpython without an interpreter: its home and path */
    if (!bridge_of(mm, bridge_file, size)[0]) {
        char *whole = strdup(v); /* the whole version string, on one line */
        for (char *c = whole; c && *c; c++)
            *c = *c == '\n' ? ' ' : *c;
        fail("the host runs Python %s: this FMU has no bridge for it (no readable %s_bridge_cp%u%u.so; it was built "
             "with bridges for CPython %s). Run it in one of those, or rebuild the FMU (gyroalign build) on a "
             "machine that has this Python with its headers and a shared libpython", whole ? whole : v, stem, major,
             minor, GA_BRIDGE_VERSIONS);
        free(whole);
        return NULL;
    }
    return bridge_file;
}

/* this file's absolute path without ".so", resolved when this library is loaded (while the working
 * folder is still the one a relative dlopen path was relative to); empty, with load_error set, on failure */
__attribute__((constructor)) static void locate(void)
{
    static int anchor; /* an address inside this file */
    Dl_info self;
    char real[PATH_MAX];
    if (!dladdr(&anchor, &self) || !self.dli_fname) {
        fail("cannot locate the FMU binary: dladdr failed");
        return;
    }
    if (!realpath(self.dli_fname, real)) {
        fail("cannot resolve the FMU binary's path %s", self.dli_fname);
        return;
    }
    const char *dot = strrchr(real, '.'), *slash = strrchr(real, '/');
    int n = dot && dot > slash ? (int)(dot - real) : (int)strlen(real);
    snprintf(stem, sizeof stem, "%.*s", n, real);
}

static void load(void)
{
    static char bridge_file[PATH_MAX + 32];
    if (!stem[0] || !find_python(bridge_file, sizeof bridge_file))
        return;
    bridge_lib = dlopen(bridge_file, RTLD_NOW | RTLD_LOCAL);
    if (!bridge_lib) {
        fail("cannot load the FMU's bridge: %s", dlerror());
        return;
    }
    const BridgeFunctions *(*entry)(const BridgeConfig *) =
        (const BridgeFunctions *(*)(const BridgeConfig *))dlsym(bridge_lib, BRIDGE_ENTRY);
    if (!entry) {
        fail("the FMU's bridge %s has no entry point %s", bridge_file, BRIDGE_ENTRY);
        return;
    }
    bridge = entry(&config);
}

__attribute__((destructor)) static void unload(void)
{
    bridge = NULL;
    if (bridge_lib)
        dlclose(bridge_lib);
    bridge_lib = NULL;
    free(load_error);
    load_error = NULL;
    config.python_home = "";
    config.python_path = NULL;
    forget(&chosen);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }

EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate FMI2_INSTANTIATE_PARAMS
{
    pthread_once(&once, load);
    if (!bridge) {
        fmi2_log_text(functions, instanceName, fmi2Error, "logStatusError",
                      load_error ? load_error : "the FMU's bridge could not be loaded (out of memory)");
        return NULL;
    }
    return bridge->fmi2Instantiate(instanceName, fmuType, guid, resources, functions, visible, loggingOn);
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    if (bridge && c)
        bridge->fmi2FreeInstance(c);
}

/* an instance exists only if instantiate succeeded, so the table is there; a NULL instance is an error */
#define FORWARD(ret, name, params, args)                                                                    \
    EXPORT ret name params { return bridge && c ? bridge->name args : fmi2Error; }
FMI2_INSTANCE_FUNCTIONS(FORWARD)
