/* A hostile FMI 2.0 host: one misuse of an FMU's C API per run (tests/test_host_inputs.py).
 *
 * Usage: probe UNZIP_DIR MODEL_IDENTIFIER GUID CASE [ARG]
 *
 * It dlopen()s UNZIP_DIR/binaries/linux64/MODEL_IDENTIFIER.so as host.c does and runs CASE:
 *   instantiate ARG=URI|null  fmi2Instantiate with that resource location (a file URI of
 *                         UNZIP_DIR/resources if ARG is "-")
 *   null-name | model-exchange | null-guid | wrong-guid   fmi2Instantiate's other arguments
 *   null-arguments        every call that takes a pointer, given NULL, on a live instance
 *   status                every status kind of the five fmi2Get*Status, before and after a step
 *   set-string ARG=VR=TEXT  fmi2SetString of TEXT (C escapes \xHH decoded), then initialization
 *   set-string-logging-on ARG=VR=TEXT  the same with loggingOn = fmi2True (pythonfmu's own path)
 *   get-real ARG=VR       fmi2GetReal of one value reference
 * Each call's result is printed on stdout as "CALL -> STATUS"; every message the FMU logs
 * is formatted as a printf format with no arguments (vsnprintf, as FMI 2.0 hosts do) and
 * printed as "log STATUS CATEGORY: TEXT". Exit status 0 when the case ran to its end
 * (a crash is a signal), 3 if the FMU cannot be loaded.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

static const char *STATUS[] = {"ok", "warning", "discard", "error", "fatal", "pending"};
static void *library;

static const char *name_of(fmi2Status s) { return (s >= 0 && s <= 5) ? STATUS[s] : "?"; }

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    char text[8192];
    va_list args;
    (void)env;
    (void)instance;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    printf("log %s %s: %s\n", name_of(status), category ? category : "", text);
    fflush(stdout);
}

static void *resolve(const char *name) {
    void *f = dlsym(library, name);
    if (!f) {
        printf("missing %s\n", name);
        exit(3);
    }
    return f;
}

#define F(name) ((name##TYPE *)resolve(#name))
#define SHOW(call) (printf("%s -> %s\n", #call, name_of(call)), fflush(stdout))

/* "\xHH" escapes of ``text`` decoded in place. */
static char *unescape(char *text) {
    char *in = text, *out = text;
    while (*in) {
        if (in[0] == '\\' && in[1] == 'x' && in[2] && in[3]) {
            char hex[3] = {in[2], in[3], 0};
            *out++ = (char)strtol(hex, NULL, 16);
            in += 4;
        } else {
            *out++ = *in++;
        }
    }
    *out = 0;
    return text;
}

int main(int argc, char **argv) {
    char path[4096], resources[4200];
    const char *unzip, *model, *guid, *what, *arg;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    fmi2Boolean logging = fmi2False;
    if (argc < 5) {
        fprintf(stderr, "usage: probe UNZIP_DIR MODEL_IDENTIFIER GUID CASE [ARG]\n");
        return 2;
    }
    unzip = argv[1], model = argv[2], guid = argv[3], what = argv[4], arg = argc > 5 ? argv[5] : "-";
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", unzip, model);
    if (!(library = dlopen(path, RTLD_NOW | RTLD_LOCAL))) {
        printf("cannot load %s: %s\n", path, dlerror());
        return 3;
    }
    snprintf(resources, sizeof resources, "file://%s/resources", unzip);
    fmi2InstantiateTYPE *instantiate = F(fmi2Instantiate);

    if (!strcmp(what, "instantiate")) {
        const char *uri = !strcmp(arg, "-") ? resources : !strcmp(arg, "null") ? NULL : arg;
        c = instantiate("probe", fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
        printf("instance %s\n", c ? "created" : "NULL");
        if (c) F(fmi2FreeInstance)(c);
        return 0;
    }
    if (!strcmp(what, "null-name") || !strcmp(what, "model-exchange") || !strcmp(what, "null-guid") ||
        !strcmp(what, "wrong-guid")) {
        c = instantiate(!strcmp(what, "null-name") ? NULL : "probe",
                        !strcmp(what, "model-exchange") ? fmi2ModelExchange : fmi2CoSimulation,
                        !strcmp(what, "null-guid") ? NULL : !strcmp(what, "wrong-guid") ? "{not-the-guid}" : guid,
                        resources, &callbacks, fmi2False, fmi2False);
        printf("instance %s\n", c ? "created" : "NULL");
        if (c) F(fmi2FreeInstance)(c);
        return 0;
    }
    if (!strcmp(what, "set-string-logging-on")) what = "set-string", logging = fmi2True;
    c = instantiate("probe", fmi2CoSimulation, guid, resources, &callbacks, fmi2False, logging);
    printf("instance %s\n", c ? "created" : "NULL");
    if (!c) return 0;
    fmi2ValueReference vr = 0;
    fmi2Real real = 0.0;
    fmi2Status status;
    size_t size;
    fmi2FMUstate state = NULL;
    if (!strcmp(what, "null-arguments")) {
        SHOW(F(fmi2GetReal)(c, NULL, 1, &real));
        SHOW(F(fmi2GetReal)(c, &vr, 1, NULL));
        SHOW(F(fmi2SetReal)(c, NULL, 1, &real));
        SHOW(F(fmi2GetInteger)(c, &vr, 1, NULL));
        SHOW(F(fmi2SetBoolean)(c, NULL, 1, NULL));
        SHOW(F(fmi2GetString)(c, &vr, 1, NULL));
        SHOW(F(fmi2SetString)(c, &vr, 1, NULL));
        SHOW(F(fmi2GetReal)(c, NULL, 0, NULL));
        SHOW(F(fmi2SetDebugLogging)(c, fmi2True, 2, NULL));
        const fmi2String categories[] = {"logStatusError", NULL};
        SHOW(F(fmi2SetDebugLogging)(c, fmi2True, 2, categories));
        SHOW(F(fmi2GetFMUstate)(c, NULL));
        SHOW(F(fmi2SetFMUstate)(c, NULL));
        SHOW(F(fmi2FreeFMUstate)(c, NULL));
        SHOW(F(fmi2FreeFMUstate)(c, &state));
        SHOW(F(fmi2SerializedFMUstateSize)(c, NULL, &size));
        SHOW(F(fmi2GetFMUstate)(c, &state));
        SHOW(F(fmi2SerializedFMUstateSize)(c, state, NULL));
        SHOW(F(fmi2SerializeFMUstate)(c, state, NULL, 10));
        SHOW(F(fmi2SerializeFMUstate)(c, NULL, (fmi2Byte *)resources, 10));
        SHOW(F(fmi2SerializeFMUstate)(c, state, (fmi2Byte *)resources, 1));
        SHOW(F(fmi2DeSerializeFMUstate)(c, NULL, 10, &state));
        SHOW(F(fmi2DeSerializeFMUstate)(c, (const fmi2Byte *)resources, 10, NULL));
        SHOW(F(fmi2FreeFMUstate)(c, &state));
        printf("state after free %s\n", state ? "kept" : "NULL");
        SHOW(F(fmi2GetStatus)(c, fmi2DoStepStatus, NULL));
        SHOW(F(fmi2GetRealStatus)(c, fmi2LastSuccessfulTime, NULL));
        SHOW(F(fmi2GetBooleanStatus)(c, fmi2Terminated, NULL));
        /* NULL components: no instance to log through */
        SHOW(F(fmi2DoStep)(NULL, 0.0, 1e-3, fmi2True));
        SHOW(F(fmi2GetReal)(NULL, &vr, 1, &real));
        SHOW(F(fmi2SetupExperiment)(NULL, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        SHOW(F(fmi2SetDebugLogging)(NULL, fmi2True, 0, NULL));
        SHOW(F(fmi2GetStatus)(NULL, fmi2DoStepStatus, &status));
        F(fmi2FreeInstance)(NULL);
        /* and the instance still works */
        SHOW(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        SHOW(F(fmi2EnterInitializationMode)(c));
        SHOW(F(fmi2ExitInitializationMode)(c));
        SHOW(F(fmi2DoStep)(c, 0.0, 1e-3, fmi2True));
    } else if (!strcmp(what, "status")) {
        fmi2Boolean flag;
        fmi2Integer integer;
        fmi2String text;
        for (int round = 0; round < 2; round++) {
            for (int kind = fmi2DoStepStatus; kind <= fmi2Terminated + 1; kind++) {
                printf("kind %d\n", kind);
                SHOW(F(fmi2GetStatus)(c, (fmi2StatusKind)kind, &status));
                SHOW(F(fmi2GetRealStatus)(c, (fmi2StatusKind)kind, &real));
                SHOW(F(fmi2GetIntegerStatus)(c, (fmi2StatusKind)kind, &integer));
                SHOW(F(fmi2GetBooleanStatus)(c, (fmi2StatusKind)kind, &flag));
                SHOW(F(fmi2GetStringStatus)(c, (fmi2StatusKind)kind, &text));
            }
            if (!round) {
                SHOW(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
                SHOW(F(fmi2EnterInitializationMode)(c));
                SHOW(F(fmi2ExitInitializationMode)(c));
                SHOW(F(fmi2DoStep)(c, 0.0, 1e-3, fmi2True));
            }
        }
        F(fmi2GetRealStatus)(c, fmi2LastSuccessfulTime, &real);
        F(fmi2GetBooleanStatus)(c, fmi2Terminated, &flag);
        printf("last successful time %.17g terminated %d\n", real, (int)flag);
    } else if (!strcmp(what, "set-string")) {
        char *copy = strdup(arg), *eq = strchr(copy, '=');
        fmi2String value;
        if (!eq) return 2;
        *eq = 0;
        vr = (fmi2ValueReference)strtoul(copy, NULL, 10);
        value = unescape(eq + 1);
        SHOW(F(fmi2SetString)(c, &vr, 1, &value));
        SHOW(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        SHOW(F(fmi2EnterInitializationMode)(c));
        SHOW(F(fmi2ExitInitializationMode)(c));
        SHOW(F(fmi2DoStep)(c, 0.0, 1e-3, fmi2True));
    } else if (!strcmp(what, "get-real")) {
        vr = (fmi2ValueReference)strtoul(arg, NULL, 10);
        SHOW(F(fmi2GetReal)(c, &vr, 1, &real));
    } else {
        printf("unknown case %s\n", what);
        return 2;
    }
    SHOW(F(fmi2Terminate)(c));
    F(fmi2FreeInstance)(c);
    printf("done\n");
    return 0;
}
