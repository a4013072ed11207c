/* FMI 2.0 co-simulation API, written from the standard (§2.1.2-2.1.5, §4.2):
 * the types, and every function as an X-macro X(return type, name, parameters,
 * arguments), so the loader (fmi2_loader.c) and the bridge (fmi2_bridge.c)
 * declare the same list once. No FMI header is needed. */
#ifndef GYROALIGN_FMI2_API_H
#define GYROALIGN_FMI2_API_H
#include <stddef.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define VR const fmi2ValueReference vr[], size_t n
/* the functions that take an instance (all but GetTypesPlatform, GetVersion and Instantiate) */
#define FMI2_INSTANCE_FUNCTIONS(X)                                                                                  \
    X(fmi2Status, fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t nc, const fmi2String cat[]),        \
      (c, on, nc, cat))                                                                                             \
    X(fmi2Status, fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,      \
                                        fmi2Boolean stopDefined, fmi2Real stop),                                    \
      (c, tolDefined, tol, start, stopDefined, stop))                                                               \
    X(fmi2Status, fmi2EnterInitializationMode, (fmi2Component c), (c))                                              \
    X(fmi2Status, fmi2ExitInitializationMode, (fmi2Component c), (c))                                               \
    X(fmi2Status, fmi2Terminate, (fmi2Component c), (c))                                                            \
    X(fmi2Status, fmi2Reset, (fmi2Component c), (c))                                                                \
    X(fmi2Status, fmi2GetReal, (fmi2Component c, VR, fmi2Real v[]), (c, vr, n, v))                                  \
    X(fmi2Status, fmi2GetInteger, (fmi2Component c, VR, fmi2Integer v[]), (c, vr, n, v))                            \
    X(fmi2Status, fmi2GetBoolean, (fmi2Component c, VR, fmi2Boolean v[]), (c, vr, n, v))                            \
    X(fmi2Status, fmi2GetString, (fmi2Component c, VR, fmi2String v[]), (c, vr, n, v))                              \
    X(fmi2Status, fmi2SetReal, (fmi2Component c, VR, const fmi2Real v[]), (c, vr, n, v))                            \
    X(fmi2Status, fmi2SetInteger, (fmi2Component c, VR, const fmi2Integer v[]), (c, vr, n, v))                      \
    X(fmi2Status, fmi2SetBoolean, (fmi2Component c, VR, const fmi2Boolean v[]), (c, vr, n, v))                      \
    X(fmi2Status, fmi2SetString, (fmi2Component c, VR, const fmi2String v[]), (c, vr, n, v))                        \
    X(fmi2Status, fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))                                      \
    X(fmi2Status, fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))                                       \
    X(fmi2Status, fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))                                     \
    X(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), (c, s, size))        \
    X(fmi2Status, fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size),              \
      (c, s, b, size))                                                                                              \
    X(fmi2Status, fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s),     \
      (c, b, size, s))                                                                                              \
    X(fmi2Status, fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,          \
                                                 const fmi2ValueReference z[], size_t nz, const fmi2Real du[],      \
                                                 fmi2Real dz[]),                                                    \
      (c, u, nu, z, nz, du, dz))                                                                                    \
    X(fmi2Status, fmi2SetRealInputDerivatives, (fmi2Component c, VR, const fmi2Integer order[],                     \
                                                const fmi2Real v[]),                                                \
      (c, vr, n, order, v))                                                                                         \
    X(fmi2Status, fmi2GetRealOutputDerivatives, (fmi2Component c, VR, const fmi2Integer order[], fmi2Real v[]),     \
      (c, vr, n, order, v))                                                                                         \
    X(fmi2Status, fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior),                    \
      (c, t, h, noSetPrior))                                                                                        \
    X(fmi2Status, fmi2CancelStep, (fmi2Component c), (c))                                                           \
    X(fmi2Status, fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v))               \
    X(fmi2Status, fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v))             \
    X(fmi2Status, fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v))       \
    X(fmi2Status, fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v))       \
    X(fmi2Status, fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v))

#define FMI2_INSTANTIATE_PARAMS                                                                                     \
    (fmi2String instanceName, fmi2Type fmuType, fmi2String guid, fmi2String resources,                              \
     const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn)

/* Log ``text`` through the host's logger as text: the logger takes a printf format, so every '%'
 * is doubled and no argument is passed. A C host (or fmpy's native proxy) prints the text exactly;
 * a bare Python logger that reads the format unformatted sees each '%' twice, never a crash. */
#include <stdlib.h>
#include <string.h>
static inline void fmi2_log_text(const fmi2CallbackFunctions *cb, fmi2String name, fmi2Status status,
                                 fmi2String category, const char *text)
{
    if (!cb || !cb->logger)
        return;
    size_t n = strlen(text), k = 0;
    char stack[4096], *buf = 2 * n + 1 <= sizeof stack ? stack : malloc(2 * n + 1);
    if (!buf)
        return;
    for (size_t i = 0; i < n; i++) {
        buf[k++] = text[i];
        if (text[i] == '%')
            buf[k++] = '%';
    }
    buf[k] = '\0';
    cb->logger(cb->componentEnvironment, name, status, category, buf);
    if (buf != stack)
        free(buf);
}

/* what the bridge hands the loader: its instantiate and free, and every instance function */
#define BRIDGE_MEMBER(ret, name, params, args) ret(*name) params;
typedef struct {
    fmi2Component(*fmi2Instantiate) FMI2_INSTANTIATE_PARAMS;
    void (*fmi2FreeInstance)(fmi2Component c);
    FMI2_INSTANCE_FUNCTIONS(BRIDGE_MEMBER)
} BridgeFunctions;
/* what the loader hands the bridge (its strings live as long as the loader, which hands them over on
 * every load): the FMU it serves, so that one bridge per Python serves every FMU, and the Python to start
 * in a host that runs none (home and import path: the installation's own folders) */
typedef struct {
    const char *model_identifier, *guid, *package, *slave_module;
    const char *python_home;        /* "" when the host already runs a Python */
    const char *const *python_path; /* NULL-terminated */
} BridgeConfig;
/* the bridge's entry: const BridgeFunctions *gyroalign_bridge_functions(const BridgeConfig *) */
#define BRIDGE_ENTRY "gyroalign_bridge_functions"

#endif
