/* A minimal FMI 2.0 co-simulation host for the tests: dlopen, fmi2Instantiate …
 * fmi2FreeInstance, nothing else (no Python, no FMI library). It reads a plan
 * (one directive per line) written by tests/test_c_host.py:
 *
 *   lib PATH | guid G | resources URI | steps N | dt H | clock uniform|diff|add
 *   cycles N | warm W | instances K | dlclose 0|1 | print 0|1
 *   param R|I|B|S VR VALUE        set before fmi2ExitInitializationMode (S: rest of the line)
 *   in R|I|B VR  /  out R|I|B VR   the input and output columns, in order
 *   row U1 U2 …                    inputs held over step k (one row per step)
 *
 * clock uniform: t_k = k·H, h = H; diff: h_k = (k+1)·H − k·H (fmusim's and
 * fmpy's simulate_fmu's clock); add: t += h, the last step to N·H (the FMU
 * Compliance Checker's clock). Prints "init STATUS", then with print 1 one line
 * "y k Y1 Y2 …" (%.17g) per step of the first instance of the first cycle, the
 * first doStep status other than OK ("step k STATUS"), and "rss_kb START END"
 * (resident memory after W warm-up cycles and after the last). Every log
 * message goes to stderr as "LOG status category: text". Exit code 0 unless
 * the host itself failed (a load error, a NULL instance where one was expected).
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Status; /* 0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal */
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} Callbacks;

typedef fmi2Component (*Instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
typedef fmi2Status (*Setup)(fmi2Component, int, double, double, int, double);
typedef fmi2Status (*Plain)(fmi2Component);
typedef void (*Free)(fmi2Component);
typedef fmi2Status (*SetReal)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
typedef fmi2Status (*SetInt)(fmi2Component, const fmi2ValueReference *, size_t, const int *);
typedef fmi2Status (*SetStr)(fmi2Component, const fmi2ValueReference *, size_t, const char *const *);
typedef fmi2Status (*GetReal)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef fmi2Status (*GetInt)(fmi2Component, const fmi2ValueReference *, size_t, int *);
typedef fmi2Status (*DoStep)(fmi2Component, double, double, int);

static void logger(void *env, const char *name, fmi2Status status, const char *category, const char *fmt, ...)
{
    (void)env;
    (void)name;
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "LOG %d %s: ", status, category ? category : "");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
}

typedef struct {
    char type;
    unsigned vr;
    char *value;
} Var;

static long rss_kb(void)
{
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (f) {
        if (fscanf(f, "%ld %ld", &pages, &resident) != 2)
            resident = 0;
        fclose(f);
    }
    return resident * 4;
}

#define MAXV 512
static char lib_path[4096], guid[256], resources[4096], clock_kind[16] = "uniform";
static int steps, cycles = 1, warm = 1, instances = 1, do_dlclose, print_y;
static double dt = 0.01;
static Var params[MAXV], ins[MAXV], outs[MAXV];
static int n_params, n_ins, n_outs, n_rows;
static double *rows;

static void read_plan(const char *path)
{
    FILE *f = fopen(path, "r");
    char line[1 << 16];
    if (!f) {
        perror(path);
        exit(2);
    }
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\n")] = '\0';
        char key[32], type = 0;
        unsigned vr = 0;
        int off = 0;
        if (sscanf(line, "%31s %n", key, &off) != 1)
            continue;
        char *rest = line + off;
        if (!strcmp(key, "lib"))
            snprintf(lib_path, sizeof lib_path, "%s", rest);
        else if (!strcmp(key, "guid"))
            snprintf(guid, sizeof guid, "%s", rest);
        else if (!strcmp(key, "resources"))
            snprintf(resources, sizeof resources, "%s", rest);
        else if (!strcmp(key, "clock"))
            snprintf(clock_kind, sizeof clock_kind, "%s", rest);
        else if (!strcmp(key, "steps")) {
            steps = atoi(rest);
            rows = calloc((size_t)steps * MAXV, sizeof *rows);
        } else if (!strcmp(key, "dt"))
            dt = strtod(rest, NULL);
        else if (!strcmp(key, "cycles"))
            cycles = atoi(rest);
        else if (!strcmp(key, "warm"))
            warm = atoi(rest);
        else if (!strcmp(key, "instances"))
            instances = atoi(rest);
        else if (!strcmp(key, "dlclose"))
            do_dlclose = atoi(rest);
        else if (!strcmp(key, "print"))
            print_y = atoi(rest);
        else if (!strcmp(key, "param") || !strcmp(key, "in") || !strcmp(key, "out")) {
            int k = 0;
            if (sscanf(rest, "%c %u %n", &type, &vr, &k) < 2)
                continue;
            Var v = {type, vr, strdup(rest + k)};
            if (key[0] == 'p')
                params[n_params++] = v;
            else if (key[0] == 'i')
                ins[n_ins++] = v;
            else
                outs[n_outs++] = v;
        } else if (!strcmp(key, "row") && n_rows < steps) {
            char *p = rest;
            for (int i = 0; i < n_ins; i++)
                rows[(size_t)n_rows * MAXV + i] = strtod(p, &p);
            n_rows++;
        }
    }
    fclose(f);
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s PLAN\n", argv[0]);
        return 2;
    }
    read_plan(argv[1]);
    Callbacks cb = {logger, calloc, free, NULL, NULL};
    void *lib = NULL;
    long rss_start = 0;
    for (int cycle = 0; cycle < cycles; cycle++) {
        if (!lib && !(lib = dlopen(lib_path, RTLD_NOW | RTLD_LOCAL))) {
            fprintf(stderr, "dlopen: %s\n", dlerror());
            return 2;
        }
#define SYM(type, name) type name = (type)dlsym(lib, #name)
        SYM(Instantiate, fmi2Instantiate);
        SYM(Setup, fmi2SetupExperiment);
        SYM(Plain, fmi2EnterInitializationMode);
        SYM(Plain, fmi2ExitInitializationMode);
        SYM(Plain, fmi2Terminate);
        SYM(Free, fmi2FreeInstance);
        SYM(SetReal, fmi2SetReal);
        SYM(SetInt, fmi2SetInteger);
        SYM(SetInt, fmi2SetBoolean);
        SYM(SetStr, fmi2SetString);
        SYM(GetReal, fmi2GetReal);
        SYM(GetInt, fmi2GetInteger);
        SYM(GetInt, fmi2GetBoolean);
        SYM(DoStep, fmi2DoStep);
        fmi2Component c[64];
        int k_inst = instances < 64 ? instances : 64;
        for (int i = 0; i < k_inst; i++) {
            char name[32];
            snprintf(name, sizeof name, "i%d", i);
            c[i] = fmi2Instantiate(name, 1, guid, resources, &cb, 0, 0);
            if (!c[i]) {
                printf("instantiate NULL\n");
                return 0;
            }
            fmi2SetupExperiment(c[i], 0, 0.0, 0.0, 0, 0.0);
            fmi2EnterInitializationMode(c[i]);
            for (int p = 0; p < n_params; p++) {
                Var *v = &params[p];
                if (v->type == 'S') {
                    const char *s = v->value;
                    fmi2SetString(c[i], &v->vr, 1, &s);
                } else if (v->type == 'R') {
                    double d = strtod(v->value, NULL);
                    fmi2SetReal(c[i], &v->vr, 1, &d);
                } else {
                    int n = atoi(v->value);
                    (v->type == 'I' ? fmi2SetInteger : fmi2SetBoolean)(c[i], &v->vr, 1, &n);
                }
            }
            fmi2Status s = fmi2ExitInitializationMode(c[i]);
            if (cycle == 0 && i == 0)
                printf("init %d\n", s);
            if (s > 1)
                continue;
            int reported = 0;
            double t_added = 0.0;
            for (int k = 0; k < steps; k++) {
                for (int j = 0; j < n_ins; j++) {
                    double u = rows[(size_t)k * MAXV + j];
                    int n = (int)u;
                    if (ins[j].type == 'R')
                        fmi2SetReal(c[i], &ins[j].vr, 1, &u);
                    else
                        (ins[j].type == 'I' ? fmi2SetInteger : fmi2SetBoolean)(c[i], &ins[j].vr, 1, &n);
                }
                double t = k * dt, h = strcmp(clock_kind, "diff") ? dt : (k + 1) * dt - k * dt;
                if (!strcmp(clock_kind, "add")) {
                    t = t_added;
                    h = k < steps - 1 ? dt : steps * dt - t_added;
                    t_added += h;
                }
                fmi2Status st = fmi2DoStep(c[i], t, h, 1);
                if (st != 0 && !reported && cycle == 0 && i == 0) {
                    printf("step %d %d\n", k, st);
                    reported = 1;
                }
                if (print_y && cycle == 0 && i == 0) {
                    printf("y %d", k + 1);
                    for (int j = 0; j < n_outs; j++) {
                        double y;
                        int n;
                        if (outs[j].type == 'R')
                            fmi2GetReal(c[i], &outs[j].vr, 1, &y);
                        else {
                            (outs[j].type == 'I' ? fmi2GetInteger : fmi2GetBoolean)(c[i], &outs[j].vr, 1, &n);
                            y = n;
                        }
                        printf(" %.17g", y);
                    }
                    printf("\n");
                }
            }
            fmi2Terminate(c[i]);
        }
        for (int i = 0; i < k_inst; i++)
            if (c[i])
                fmi2FreeInstance(c[i]);
        if (do_dlclose) {
            dlclose(lib);
            lib = NULL;
        }
        if (cycle == warm - 1)
            rss_start = rss_kb();
    }
    printf("rss_kb %ld %ld\n", rss_start, rss_kb());
    return 0;
}
