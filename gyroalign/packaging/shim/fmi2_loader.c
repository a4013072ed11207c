/* The FMU's linux64 binary, binaries/linux64/<modelIdentifier>.so: finds the
 * Python the FMU was built with and hands every FMI 2.0 call to the bridge.
 *
 * Why two libraries: the bridge (fmi2_bridge.c, <modelIdentifier>_bridge.so)
 * calls the Python C API, so it cannot be loaded before a libpython is in the
 * process's global symbol scope. This file has no Python dependency. On the
 * first fmi2Instantiate it
 *   1. looks for a running Python in the host (dlsym(RTLD_DEFAULT,
 *      "Py_IsInitialized"): fmpy, libcosimpy, any Python host) and checks that
 *      it is the Python version the bridge was compiled for; else
 *   2. dlopens the libpython recorded at build time (GA_PYTHON_LIBRARY) with
 *      RTLD_GLOBAL (a C host: fmusim, the FMU Compliance Checker, a C++ tool),
 *      whatever LD_PRELOAD, PATH or PYTHONHOME the host has;
 *   3. dlopens the bridge beside this file and takes its function table.
 * "Beside this file" is the absolute, symlink-free path resolved when this
 * library is loaded (a constructor), so a host that dlopened a relative path
 * and then changed its working folder still loads the FMU's own bridge.
 * If any of that fails, fmi2Instantiate logs one message naming what it looked
 * for and how to rebuild, and returns NULL.
 *
 * The table is resolved once; every FMI call then costs one indirect call.
 * Unloading this library unloads the bridge (no Python object refers to the
 * bridge's code); a libpython this file loaded stays loaded, because the
 * interpreter the bridge started is never finalised (see fmi2_bridge.c).
 *
 * Compiled by gyroalign/packaging/fmu_build.py with -include <generated config header>.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_api.h"

#define EXPORT __attribute__((visibility("default")))

static pthread_once_t once = PTHREAD_ONCE_INIT;
static void *bridge_lib;
static const BridgeFunctions *bridge;
static char load_error[8192];

static void fail(const char *what, const char *detail)
{
    snprintf(load_error, sizeof load_error,
             "%s: %s. This FMU runs the Python it was built with: Python %s, libpython %s, home %s, with numpy. "
             "Install that Python, or rebuild the FMU on this machine (gyroalign build, with a Python built "
             "with a shared libpython and numpy).",
             what, detail, GA_PYTHON_VERSION, GA_PYTHON_LIBRARY[0] ? GA_PYTHON_LIBRARY : "(none: static Python)",
             GA_PYTHON_HOME);
}

/* a running interpreter in the host, or the recorded libpython, in the global scope */
static int find_python(void)
{
    const char *(*version)(void) = (const char *(*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
    if (version) {
        const char *v = version();
        size_t n = strlen(GA_PYTHON_VERSION);
        if (strncmp(v, GA_PYTHON_VERSION, n) != 0 || (v[n] != '.' && v[n] != ' ')) {
            char detail[512];
            snprintf(detail, sizeof detail, "the host process already runs Python %.40s", v);
            fail("wrong Python in the host", detail);
            return 0;
        }
        return 1;
    }
    if (!GA_PYTHON_LIBRARY[0]) {
        fail("no Python in the host process", "the FMU was built with a Python that has no shared libpython");
        return 0;
    }
    if (!dlopen(GA_PYTHON_LIBRARY, RTLD_NOW | RTLD_GLOBAL)) {
        fail("cannot load the FMU's Python", dlerror());
        return 0;
    }
    return 1;
}

/* the bridge's absolute path, resolved when this library is loaded (while the working folder is
 * still the one a relative dlopen path was relative to); empty, with load_error set, on failure */
static char bridge_path[PATH_MAX + 16];

__attribute__((constructor)) static void locate(void)
{
    static int anchor; /* an address inside this file */
    Dl_info self;
    char real[PATH_MAX];
    if (!dladdr(&anchor, &self) || !self.dli_fname) {
        fail("cannot locate the FMU binary", "dladdr failed");
        return;
    }
    if (!realpath(self.dli_fname, real)) {
        fail("cannot resolve the FMU binary's path", self.dli_fname);
        return;
    }
    const char *dot = strrchr(real, '.'), *slash = strrchr(real, '/');
    int stem = dot && dot > slash ? (int)(dot - real) : (int)strlen(real);
    snprintf(bridge_path, sizeof bridge_path, "%.*s_bridge.so", stem, real);
}

static void load(void)
{
    if (!bridge_path[0] || !find_python())
        return;
    bridge_lib = dlopen(bridge_path, RTLD_NOW | RTLD_LOCAL);
    if (!bridge_lib) {
        fail("cannot load the FMU's bridge", dlerror());
        return;
    }
    const BridgeFunctions *(*entry)(void) = (const BridgeFunctions *(*)(void))dlsym(bridge_lib, BRIDGE_ENTRY);
    if (!entry) {
        fail("the FMU's bridge has no entry point", BRIDGE_ENTRY);
        return;
    }
    bridge = entry();
}

__attribute__((destructor)) static void unload(void)
{
    bridge = NULL;
    if (bridge_lib)
        dlclose(bridge_lib);
    bridge_lib = NULL;
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }

EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate FMI2_INSTANTIATE_PARAMS
{
    pthread_once(&once, load);
    if (!bridge) {
        fmi2_log_text(functions, instanceName, fmi2Error, "logStatusError", load_error);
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
