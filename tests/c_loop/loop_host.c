/* A minimal FMI 2.0 co-simulation master in C: several FMUs in one process, coupled
 * Gauss-Seidel as the harness couples them (harness/engine/master.py), to prove that the
 * project's FMUs run side by side in a non-Python tool (tests/test_self_contained.py).
 *
 * Usage:  loop_host SPEC_FILE
 *
 * SPEC_FILE has one directive per line, fields separated by single spaces (no field may
 * contain a space; a string value runs to the end of its line):
 *   fmu UNZIP_DIR MODEL_IDENTIFIER GUID INSTANCE   instantiated in the order of these lines
 *   real|integer|boolean FMU VR VALUE              a start value (FMU: index of its fmu line),
 *   string FMU VR VALUE                            set after fmi2SetupExperiment
 *   output FMU VR                                  a Real output, read after every step
 *   connect SRC_FMU SRC_VR DST_FMU DST_VR          a Real output to a Real input
 *   run STEP N_STEPS                               last line
 * The coupling order is the order of the fmu lines. After fmi2ExitInitializationMode of
 * all, the connections are propagated once in coupling order (per FMU: its inputs set from
 * the outputs read so far, 0.0 for those not read yet, then its outputs read); then every
 * step k, per FMU in coupling order: inputs set, fmi2DoStep(k * STEP, STEP), outputs read.
 * Every source of a connection must be listed as an output.
 *
 * Prints on stdout one CSV row per communication point t_0 .. t_N: the time, then the
 * outputs in the order of their lines, with 17 significant digits (every double
 * round-trips). Exit status: 0 success; 2 usage or spec; 3 loading; 4 an FMI call did
 * not return fmi2OK or an FMU logged an error.
 *
 * The FMI 2.0 types come from the standard headers fmpy ships (fmpy/c-code).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#define MAX_FMUS 8
#define MAX_ITEMS 512
#define MAX_LINE 4096

typedef struct {
    void *library;
    fmi2Component c;
    char instance[256];
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInitializationMode;
    fmi2ExitInitializationModeTYPE *exitInitializationMode;
    fmi2SetRealTYPE *setReal;
    fmi2SetIntegerTYPE *setInteger;
    fmi2SetBooleanTYPE *setBoolean;
    fmi2SetStringTYPE *setString;
    fmi2GetRealTYPE *getReal;
    fmi2DoStepTYPE *doStep;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *freeInstance;
} Fmu;

static Fmu fmus[MAX_FMUS];
static int n_fmus = 0, errors_logged = 0;
static struct { int fmu; fmi2ValueReference vr; double value; } outputs[MAX_ITEMS];
static struct { int src, dst; fmi2ValueReference dst_vr; } connections[MAX_ITEMS];
static int n_outputs = 0, n_connections = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    if (status >= fmi2Error) errors_logged++;
    fprintf(stderr, "[%d] %s (%s): ", (int)status, instance ? instance : "?", category ? category : "");
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static void check(fmi2Status status, const char *call, int fmu, double time) {
    if (status != fmi2OK || errors_logged) {
        fprintf(stderr, "loop_host: %s of %s at t = %.17g: status %d, %d errors logged\n", call,
                fmus[fmu].instance, time, (int)status, errors_logged);
        exit(4);
    }
}

static void *resolve(Fmu *f, const char *name) {
    void *p = dlsym(f->library, name);
    if (!p) {
        fprintf(stderr, "loop_host: %s not exported by %s: %s\n", name, f->instance, dlerror());
        exit(3);
    }
    return p;
}

static int index_of(int fmu, fmi2ValueReference vr) {      /* the output slot of a source */
    for (int i = 0; i < n_outputs; i++)
        if (outputs[i].fmu == fmu && outputs[i].vr == vr) return i;
    return -1;
}

static void set_inputs(int fmu, double time) {
    fmi2ValueReference vrs[MAX_ITEMS];
    fmi2Real values[MAX_ITEMS];
    size_t n = 0;
    for (int i = 0; i < n_connections; i++)
        if (connections[i].dst == fmu) {
            vrs[n] = connections[i].dst_vr;
            values[n++] = outputs[connections[i].src].value;
        }
    if (n) check(fmus[fmu].setReal(fmus[fmu].c, vrs, n, values), "fmi2SetReal", fmu, time);
}

static void get_outputs(int fmu, double time) {
    for (int i = 0; i < n_outputs; i++)
        if (outputs[i].fmu == fmu)
            check(fmus[fmu].getReal(fmus[fmu].c, &outputs[i].vr, 1, &outputs[i].value), "fmi2GetReal", fmu, time);
}

static void print_row(double time) {
    printf("%.17g", time);
    for (int i = 0; i < n_outputs; i++) printf(",%.17g", outputs[i].value);
    putchar('\n');
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void load(char *unzip, char *model, char *guid, char *instance) {
    char path[MAX_LINE + 64], resources[MAX_LINE + 64];
    Fmu *f = &fmus[n_fmus];
    snprintf(f->instance, sizeof f->instance, "%s", instance);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", unzip, model);
    f->library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->library) {
        fprintf(stderr, "loop_host: cannot load %s: %s\n", path, dlerror());
        exit(3);
    }
    f->instantiate = resolve(f, "fmi2Instantiate");
    f->setupExperiment = resolve(f, "fmi2SetupExperiment");
    f->enterInitializationMode = resolve(f, "fmi2EnterInitializationMode");
    f->exitInitializationMode = resolve(f, "fmi2ExitInitializationMode");
    f->setReal = resolve(f, "fmi2SetReal");
    f->setInteger = resolve(f, "fmi2SetInteger");
    f->setBoolean = resolve(f, "fmi2SetBoolean");
    f->setString = resolve(f, "fmi2SetString");
    f->getReal = resolve(f, "fmi2GetReal");
    f->doStep = resolve(f, "fmi2DoStep");
    f->terminate = resolve(f, "fmi2Terminate");
    f->freeInstance = resolve(f, "fmi2FreeInstance");
    snprintf(resources, sizeof resources, "file://%s/resources", unzip);
    f->c = f->instantiate(instance, fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2False);
    if (!f->c) {
        fprintf(stderr, "loop_host: fmi2Instantiate of %s failed\n", instance);
        exit(4);
    }
    check(f->setupExperiment(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment", n_fmus, 0.0);
    n_fmus++;
}

static int fmu_index(const char *field) {
    int i = atoi(field);
    if (i < 0 || i >= n_fmus) {
        fprintf(stderr, "loop_host: no fmu %s\n", field);
        exit(2);
    }
    return i;
}

int main(int argc, char **argv) {
    char line[MAX_LINE], *field[6];
    double h = 0.0;
    long n_steps = -1;
    FILE *spec;
    if (argc != 2 || !(spec = fopen(argv[1], "r"))) {
        fprintf(stderr, "usage: loop_host SPEC_FILE\n");
        return 2;
    }
    while (fgets(line, sizeof line, spec)) {
        int n = 0;
        line[strcspn(line, "\n")] = '\0';
        for (char *p = line; n < 6 && p; n++) {          /* the 5th field of "string" runs to the end */
            field[n] = p;
            p = (n < 3 || strcmp(line, "string") != 0) ? strchr(p, ' ') : NULL;
            if (p) *p++ = '\0';
        }
        if (n == 5 && strcmp(field[0], "fmu") == 0 && n_fmus < MAX_FMUS) {
            load(field[1], field[2], field[3], field[4]);
        } else if (n == 4 && strcmp(field[0], "real") == 0) {
            int i = fmu_index(field[1]);
            fmi2ValueReference vr = strtoul(field[2], NULL, 10);
            fmi2Real value = strtod(field[3], NULL);
            check(fmus[i].setReal(fmus[i].c, &vr, 1, &value), "fmi2SetReal", i, 0.0);
        } else if (n == 4 && (strcmp(field[0], "integer") == 0 || strcmp(field[0], "boolean") == 0)) {
            int i = fmu_index(field[1]);
            fmi2ValueReference vr = strtoul(field[2], NULL, 10);
            fmi2Integer value = atoi(field[3]);
            check(field[0][0] == 'i' ? fmus[i].setInteger(fmus[i].c, &vr, 1, &value)
                                     : fmus[i].setBoolean(fmus[i].c, &vr, 1, &value), field[0], i, 0.0);
        } else if (n == 4 && strcmp(field[0], "string") == 0) {
            int i = fmu_index(field[1]);
            fmi2ValueReference vr = strtoul(field[2], NULL, 10);
            fmi2String value = field[3];
            check(fmus[i].setString(fmus[i].c, &vr, 1, &value), "fmi2SetString", i, 0.0);
        } else if (n == 3 && strcmp(field[0], "output") == 0 && n_outputs < MAX_ITEMS) {
            outputs[n_outputs].fmu = fmu_index(field[1]);
            outputs[n_outputs].vr = strtoul(field[2], NULL, 10);
            outputs[n_outputs++].value = 0.0;
        } else if (n == 5 && strcmp(field[0], "connect") == 0 && n_connections < MAX_ITEMS) {
            int src = index_of(fmu_index(field[1]), strtoul(field[2], NULL, 10));
            if (src < 0) {
                fprintf(stderr, "loop_host: connection source %s %s is not an output line before it\n",
                        field[1], field[2]);
                return 2;
            }
            connections[n_connections].src = src;
            connections[n_connections].dst = fmu_index(field[3]);
            connections[n_connections++].dst_vr = strtoul(field[4], NULL, 10);
        } else if (n == 3 && strcmp(field[0], "run") == 0) {
            h = strtod(field[1], NULL);
            n_steps = strtol(field[2], NULL, 10);
        } else if (n > 0 && field[0][0] != '\0') {
            fprintf(stderr, "loop_host: cannot read the line starting with '%s'\n", field[0]);
            return 2;
        }
    }
    fclose(spec);
    if (n_steps < 0 || h <= 0.0) {
        fprintf(stderr, "loop_host: no run line\n");
        return 2;
    }
    for (int i = 0; i < n_fmus; i++)
        check(fmus[i].enterInitializationMode(fmus[i].c), "fmi2EnterInitializationMode", i, 0.0);
    for (int i = 0; i < n_fmus; i++)
        check(fmus[i].exitInitializationMode(fmus[i].c), "fmi2ExitInitializationMode", i, 0.0);
    for (int i = 0; i < n_fmus; i++) {
        set_inputs(i, 0.0);
        get_outputs(i, 0.0);
    }
    print_row(0.0);
    for (long k = 0; k < n_steps; k++) {
        double t = k * h;                               /* from the step counter */
        for (int i = 0; i < n_fmus; i++) {
            set_inputs(i, t);
            check(fmus[i].doStep(fmus[i].c, t, h, fmi2True), "fmi2DoStep", i, t);
            get_outputs(i, t);
        }
        print_row((k + 1) * h);
    }
    for (int i = n_fmus - 1; i >= 0; i--) {
        check(fmus[i].terminate(fmus[i].c), "fmi2Terminate", i, n_steps * h);
        fmus[i].freeInstance(fmus[i].c);
    }
    return 0;
}
