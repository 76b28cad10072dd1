/* A minimal FMI 2.0 co-simulation host in C, to prove that the project's pythonfmu FMUs
 * run in a non-Python tool (docs/interoperability.md, tests/test_c_host.py).
 *
 * It loads an extracted FMU's binaries/linux64/<MODEL>.so with dlopen, resolves the FMI
 * 2.0 functions by name, instantiates one co-simulation slave with a logger, sets Real
 * parameters, initializes, and steps N times with a fixed step h. Before every step it
 * sets the Real inputs from a deterministic triangle wave, after every step it prints the
 * chosen Real outputs as CSV on stdout, with 17 significant digits (every double
 * round-trips exactly).
 *
 * Usage:
 *   host [--python-info] UNZIP_DIR MODEL_IDENTIFIER GUID STEP N_STEPS INPUTS OUTPUTS [VR=VALUE ...]
 *
 *   INPUTS   comma-separated VR:OFFSET:AMPLITUDE of the Real inputs ("-" for none); before
 *            step k (k = 0 .. N-1) input j gets
 *                phase = ((k + 37 j) % 200) / 200.0
 *                tri   = phase < 0.5 ? 4 phase - 1 : 3 - 4 phase      (in [-1, 1])
 *                u     = OFFSET + AMPLITUDE * tri
 *            Only IEEE-exact operations (+ - * / on doubles), no libm, so any host
 *            computing the same expressions in the same order gets the same doubles.
 *            Compile with -ffp-contract=off so that a*b+c is not fused.
 *   OUTPUTS  comma-separated VRs of the Real outputs to print
 *   VR=VALUE Real parameters, set after fmi2Instantiate, before initialization
 *   --python-info  after the last step, print to stderr, prefixed "# python:", which
 *            interpreter the FMU embeds (sys.prefix, numpy and scipy files). It calls the
 *            Python C API by dlsym(RTLD_DEFAULT, ...), so it needs libpython loaded
 *            globally, as the FMU's loader does (fmu_src/native/pythonfmu_loader.c).
 *
 * Time is start + k * h from the integer step counter, never accumulated.
 * Exit status: 0 on success; 2 usage; 3 loading; 4 an FMI call did not return fmi2OK or
 * the FMU logged an error.
 *
 * The FMI 2.0 types come from the standard headers (fmi2FunctionTypes.h), which fmpy
 * ships in fmpy/c-code.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#define MAX_VARS 256

static int errors_logged = 0;
static const char *STATUS[] = {"ok", "warning", "discard", "error", "fatal", "pending"};

static const char *status_name(fmi2Status s) {
    return (s >= 0 && s <= 5) ? STATUS[s] : "?";
}

/* fmi2CallbackLogger: the message is a printf format with the variadic arguments. */
static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    if (status >= fmi2Error) errors_logged++;
    fprintf(stderr, "[%s] %s (%s): ", status_name(status), instance ? instance : "?",
            category ? category : "");
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static void *library = NULL;

static void *resolve(const char *name) {
    void *f = dlsym(library, name);
    if (!f) {
        fprintf(stderr, "host: %s not exported by the FMU: %s\n", name, dlerror());
        exit(3);
    }
    return f;
}

static void check(fmi2Status status, const char *call, double time) {
    if (status != fmi2OK || errors_logged) {
        fprintf(stderr, "host: %s at t = %.17g returned %s (%d error messages logged)\n",
                call, time, status_name(status), errors_logged);
        exit(4);
    }
}

/* Parse "a,b,c" into unsigned VRs; "-" is the empty list. */
static size_t parse_vrs(const char *text, fmi2ValueReference *vrs) {
    size_t n = 0;
    char *copy, *token, *save = NULL;
    if (strcmp(text, "-") == 0) return 0;
    copy = strdup(text);
    for (token = strtok_r(copy, ",", &save); token; token = strtok_r(NULL, ",", &save)) {
        if (n == MAX_VARS) { fprintf(stderr, "host: more than %d variables\n", MAX_VARS); exit(2); }
        vrs[n++] = (fmi2ValueReference)strtoul(token, NULL, 10);
    }
    free(copy);
    return n;
}

static size_t parse_inputs(const char *text, fmi2ValueReference *vrs, double *offset, double *amp) {
    size_t n = 0;
    char *copy, *token, *save = NULL;
    if (strcmp(text, "-") == 0) return 0;
    copy = strdup(text);
    for (token = strtok_r(copy, ",", &save); token; token = strtok_r(NULL, ",", &save)) {
        unsigned long vr;
        if (n == MAX_VARS) { fprintf(stderr, "host: more than %d inputs\n", MAX_VARS); exit(2); }
        if (sscanf(token, "%lu:%lf:%lf", &vr, &offset[n], &amp[n]) != 3) {
            fprintf(stderr, "host: input '%s' is not VR:OFFSET:AMPLITUDE\n", token);
            exit(2);
        }
        vrs[n++] = (fmi2ValueReference)vr;
    }
    free(copy);
    return n;
}

static double triangle(long k, long j) {
    double phase = (double)((k + 37 * j) % 200) / 200.0;
    return phase < 0.5 ? 4.0 * phase - 1.0 : 3.0 - 4.0 * phase;
}

/* Print which interpreter the FMU runs in, through the Python C API of the process. */
static void python_info(void) {
    int (*ensure)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    void (*release)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    int (*run)(const char *) = (int (*)(const char *))dlsym(RTLD_DEFAULT, "PyRun_SimpleString");
    if (!ensure || !release || !run) {
        fprintf(stderr, "# python: the Python C API is not loaded globally\n");
        return;
    }
    int gil = ensure();
    run("import sys, numpy, scipy\n"
        "sys.stderr.write('# python: prefix=%s\\n# python: base_prefix=%s\\n# python: numpy=%s\\n'\n"
        "                 '# python: scipy=%s\\n' % (sys.prefix, sys.base_prefix,\n"
        "                 numpy.__file__, scipy.__file__))\n"
        "sys.stderr.flush()\n");
    release(gil);
}

int main(int argc, char **argv) {
    int python_info_wanted = 0;
    char path[4096], resources[4200];
    fmi2ValueReference in_vrs[MAX_VARS], out_vrs[MAX_VARS], par_vrs[MAX_VARS];
    double offset[MAX_VARS], amp[MAX_VARS], u[MAX_VARS], y[MAX_VARS], par_values[MAX_VARS];
    size_t n_in, n_out, n_par = 0, i;
    long k, n_steps;
    double h, t0 = 0.0;

    if (argc > 1 && strcmp(argv[1], "--python-info") == 0) {
        python_info_wanted = 1;
        argv++;
        argc--;
    }
    if (argc < 8) {
        fprintf(stderr, "usage: host [--python-info] UNZIP_DIR MODEL_IDENTIFIER GUID STEP N_STEPS "
                        "INPUTS OUTPUTS [VR=VALUE ...]\n");
        return 2;
    }
    const char *unzip_dir = argv[1], *model = argv[2], *guid = argv[3];
    h = strtod(argv[4], NULL);
    n_steps = strtol(argv[5], NULL, 10);
    n_in = parse_inputs(argv[6], in_vrs, offset, amp);
    n_out = parse_vrs(argv[7], out_vrs);
    for (int a = 8; a < argc; a++) {
        unsigned long vr;
        if (n_par == MAX_VARS || sscanf(argv[a], "%lu=%lf", &vr, &par_values[n_par]) != 2) {
            fprintf(stderr, "host: parameter '%s' is not VR=VALUE\n", argv[a]);
            return 2;
        }
        par_vrs[n_par++] = (fmi2ValueReference)vr;
    }

    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", unzip_dir, model);
    library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!library) {
        fprintf(stderr, "host: cannot load %s: %s\n", path, dlerror());
        return 3;
    }
    fmi2GetVersionTYPE *getVersion = (fmi2GetVersionTYPE *)resolve("fmi2GetVersion");
    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)resolve("fmi2Instantiate");
    fmi2SetupExperimentTYPE *setupExperiment = (fmi2SetupExperimentTYPE *)resolve("fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enterInit =
        (fmi2EnterInitializationModeTYPE *)resolve("fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exitInit =
        (fmi2ExitInitializationModeTYPE *)resolve("fmi2ExitInitializationMode");
    fmi2SetRealTYPE *setReal = (fmi2SetRealTYPE *)resolve("fmi2SetReal");
    fmi2GetRealTYPE *getReal = (fmi2GetRealTYPE *)resolve("fmi2GetReal");
    fmi2DoStepTYPE *doStep = (fmi2DoStepTYPE *)resolve("fmi2DoStep");
    fmi2TerminateTYPE *terminate = (fmi2TerminateTYPE *)resolve("fmi2Terminate");
    fmi2FreeInstanceTYPE *freeInstance = (fmi2FreeInstanceTYPE *)resolve("fmi2FreeInstance");

    if (strcmp(getVersion(), "2.0") != 0) {
        fprintf(stderr, "host: fmi2GetVersion returned '%s', not 2.0\n", getVersion());
        return 3;
    }
    /* FMI 2.0 resource location: a file URI; unzip_dir must be absolute. */
    snprintf(resources, sizeof resources, "file://%s/resources", unzip_dir);
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("host", fmi2CoSimulation, guid, resources, &callbacks,
                                  fmi2False, fmi2True);
    if (!c) {
        fprintf(stderr, "host: fmi2Instantiate failed\n");
        return 4;
    }
    check(setupExperiment(c, fmi2False, 0.0, t0, fmi2True, t0 + (double)n_steps * h),
          "fmi2SetupExperiment", t0);
    if (n_par) check(setReal(c, par_vrs, n_par, par_values), "fmi2SetReal (parameters)", t0);
    check(enterInit(c), "fmi2EnterInitializationMode", t0);
    check(exitInit(c), "fmi2ExitInitializationMode", t0);

    printf("time");
    for (i = 0; i < n_out; i++) printf(",%u", (unsigned)out_vrs[i]);
    printf("\n");
    for (k = 0; k < n_steps; k++) {
        double t = t0 + (double)k * h;
        for (i = 0; i < n_in; i++) u[i] = offset[i] + amp[i] * triangle(k, (long)i);
        if (n_in) check(setReal(c, in_vrs, n_in, u), "fmi2SetReal (inputs)", t);
        check(doStep(c, t, h, fmi2True), "fmi2DoStep", t);
        check(getReal(c, out_vrs, n_out, y), "fmi2GetReal", t + h);
        printf("%.17g", t0 + (double)(k + 1) * h);
        for (i = 0; i < n_out; i++) printf(",%.17g", y[i]);
        printf("\n");
    }
    fflush(stdout);
    if (python_info_wanted) python_info();
    check(terminate(c), "fmi2Terminate", t0 + (double)n_steps * h);
    freeInstance(c);
    dlclose(library);
    return 0;
}
