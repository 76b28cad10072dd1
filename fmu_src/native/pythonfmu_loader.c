/* The FMU binary the project ships on Linux: a guard and forwarder in front of pythonfmu's binary.
 *
 * build_fmu.install_loader compiles this file once per FMU (gcc, at build time) as
 * binaries/linux64/<MODEL>.so and renames pythonfmu 0.7.0's binary to
 * binaries/linux64/<MODEL>.pythonfmu.so next to it. This library depends on libc only:
 * any FMI 2.0 host can dlopen() it, with RTLD_LOCAL, without LD_PRELOAD, PYTHONHOME or
 * an activated environment (docs/interoperability.md, "Running from C/C++ hosts").
 *
 * On the first fmi2Instantiate (once per loaded copy, thread-safe) it
 *   1. makes the Python C API available globally: if the process has no Python
 *      (dlsym(RTLD_DEFAULT, "Py_IsInitialized") is NULL) it dlopen()s the build
 *      environment's libpython (LOADER_LIBPYTHON, else the soname LOADER_LIBPYTHON_SONAME)
 *      with RTLD_NOW | RTLD_GLOBAL: pythonfmu's binary has no DT_NEEDED on libpython, and
 *      the extension modules Python loads later (math, numpy) need its symbols global;
 *   2. if Python is not initialized yet, starts it itself, before pythonfmu would, in a
 *      thread of its own that also finalizes it at exit (Py_Initialize and Py_Finalize in
 *      one thread, as pythonfmu's PyState does): an isolated configuration
 *      (PyConfig_InitIsolatedConfig, like `python -I`: no PYTHONPATH, PYTHONHOME,
 *      PYTHONIOENCODING, user site or current directory of the host's) whose program is the
 *      build environment's python (LOADER_PYTHON), so that environment's pyvenv.cfg,
 *      standard library and site-packages are found. Every PyStatus is checked: an
 *      interpreter that cannot start is a logged reason and NULL, never an exit of the host.
 *      The thread then releases the GIL, so pythonfmu sees an initialized interpreter and
 *      neither starts nor finalizes one. The PyConfig functions are dlsym()ed from the
 *      loaded libpython (the header gives the struct only). The copy that started Python
 *      pins itself (RTLD_NODELETE): it finalizes the interpreter from its exit handler.
 *      A Python host's interpreter is used as it is;
 *   3. dlopen()s pythonfmu's binary (RTLD_NOW | RTLD_LOCAL) and resolves its functions;
 *   4. registers an exit handler (atexit: it runs at the exit, or when the host dlclose()s
 *      this library) that calls pythonfmu's finalizePythonInterpreter() and, if no instance
 *      is alive, takes the resources folders pythonfmu put into sys.path out again and
 *      dlclose()s pythonfmu's binary. pythonfmu keeps its interpreter state in a
 *      static std::shared_ptr<PyState>, whose destructor the C++ runtime registers
 *      (__cxa_atexit) when the binary is loaded in step 3; at the exit its ELF destructor
 *      onLibraryUnload() calls finalizePythonInterpreter() again after that destructor ran,
 *      assigning to a destroyed shared_ptr (a use-after-free that may abort the host at
 *      exit: "corrupted double-linked list"). Exit handlers run in reverse order of
 *      registration, so this one, registered after step 3, empties the shared_ptr while it
 *      is alive. Unloading pythonfmu's binary with this library matters to hosts that
 *      extract an FMU to a fresh folder for every run (fmpy.simulate_fmu): each folder's
 *      copy would otherwise stay mapped, about 300 kB per run, and each folder in sys.path.
 * If a step fails, fmi2Instantiate logs what was missing through the host's logger
 * (fmi2Fatal: dlerror's or Python's text, the paths baked in at build time) and returns NULL.
 *
 * fmi2Instantiate also checks what pythonfmu takes on trust, refusing with a logged message
 * and NULL: a NULL instance name, fmuType (co-simulation only), the GUID (LOADER_GUID, the
 * modelDescription's), the resource location, decoded as an RFC 8089 file URI (file:///p,
 * file://localhost/p, file:/p, percent escapes) naming a folder with a slavemodule.txt that
 * names an existing <module>.py; it then hands pythonfmu "file://" + the decoded path, which
 * pythonfmu's parser (strip "file://", every "%20" a space) reads right. The instance is a
 * small record wrapping pythonfmu's (every call unwraps it: one load). It holds the
 * callbacks pythonfmu gets, whose logger is this library's: pythonfmu passes message text as
 * the printf format, so every message (the slave's, pythonfmu's own, exception texts) goes
 * on to the host's logger with '%' doubled and the host's componentEnvironment. pythonfmu
 * logs nothing while loggingOn is off, a failed instantiation included, so it is
 * instantiated with logging on and then set to the host's choice: why an instantiation
 * failed always reaches the host.
 *
 * The other fmi2* functions answer NULL arguments (component, arrays with n > 0, state
 * pointers, size pointers, debug categories) with fmi2Error and a message, a non-UTF-8
 * fmi2SetString value too (pythonfmu would raise: fmi2Fatal), check the size of
 * fmi2SerializeFMUstate's buffer, answer the status kinds pythonfmu has not with
 * fmi2Discard (FMI 2.0 section 4.2.3), and forward the rest. A setter during which the slave
 * logged an error (it refused the value) returns fmi2Error: pythonfmu returns fmi2OK, and a
 * Python slave cannot give fmi2Error. The step path (fmi2GetReal, fmi2SetReal, fmi2DoStep)
 * costs two tests and a load over pythonfmu's (fmi2SetReal two loads and a test more).
 *
 * Build-time configuration, a header generated by build_fmu.install_loader
 * (LOADER_CONFIG, e.g. -DLOADER_CONFIG='"loader_config.h"') defining the C strings
 *   LOADER_MODEL            the FMU's modelIdentifier, for messages
 *   LOADER_GUID             the modelDescription's guid
 *   LOADER_REAL_BINARY      file name of pythonfmu's binary, next to this library
 *   LOADER_LIBPYTHON        absolute path of the build environment's libpython
 *   LOADER_LIBPYTHON_SONAME its soname, the fallback
 *   LOADER_PYTHON           the build environment's python executable (sys.executable)
 * The FMI 2.0 headers are fmpy's copy (fmpy/c-code); Python.h is the build environment's,
 * for the PyConfig and PyStatus structs (nothing of libpython is linked).
 */
#include <Python.h>     /* first, as Python.h requires; it defines _GNU_SOURCE */

#include <ctype.h>
#include <dlfcn.h>
#include <elf.h>
#include <link.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "fmi2Functions.h"

#ifndef LOADER_CONFIG
#error "compile with -DLOADER_CONFIG='\"loader_config.h\"' (build_fmu.install_loader)"
#endif
#include LOADER_CONFIG

/* Messages are cut to their buffers (PATH_MAX-sized paths), on purpose. */
#pragma GCC diagnostic ignored "-Wformat-truncation"

#define UNLIKELY(x) __builtin_expect(!!(x), 0)

/* The pythonfmu functions, resolved once. */
static struct {
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *GetRealOutputDerivatives;
    fmi2DoStepTYPE *DoStep;
    fmi2CancelStepTYPE *CancelStep;
    fmi2GetRealStatusTYPE *GetRealStatus;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    void (*finalizePythonInterpreter)(void);
} real;

/* One instance: pythonfmu's component and the callbacks pythonfmu was given. */
typedef struct {
    fmi2Component real;
    fmi2CallbackFunctions callbacks;   /* logger: forward_log; componentEnvironment: this record */
    fmi2CallbackLogger host_logger;
    fmi2ComponentEnvironment host_environment;
    unsigned errors;                   /* messages logged with fmi2Error or worse (fmi2Set*) */
    char name[];                       /* the instance name, for the loader's own messages */
} Instance;

static pthread_once_t load_once = PTHREAD_ONCE_INIT;
static int loaded = 0;                    /* step 1-4 succeeded */
static volatile int exited = 0;           /* the exit handler ran */
static int live = 0;                      /* instances not freed (atomic) */
static void *library = NULL;              /* pythonfmu's binary */
static char error[8192];                  /* why loading failed */
static char warning[2048];                /* logged once, at the first fmi2Instantiate */
static char real_path[PATH_MAX + 256];    /* pythonfmu's binary */
static char self_path[PATH_MAX];          /* this library */

static const char *CATEGORY[] = {"logStatusOK", "logStatusWarning", "logStatusDiscard",
                                 "logStatusError", "logStatusFatal", "logStatusPending"};

/* The directory of this library, while the process's working directory is the one the host
 * loaded it from (dladdr may give the path it was dlopen()ed with, relative or not). */
__attribute__((constructor)) static void find_real_binary(void) {
    Dl_info info;
    const char *slash;
    if (!dladdr((void *)&find_real_binary, &info) || !info.dli_fname) {
        snprintf(real_path, sizeof real_path, "%s", LOADER_REAL_BINARY);
        return;
    }
    if (!realpath(info.dli_fname, self_path)) snprintf(self_path, sizeof self_path, "%s", info.dli_fname);
    slash = strrchr(self_path, '/');
    if (slash)
        snprintf(real_path, sizeof real_path, "%.*s/%s", (int)(slash - self_path), self_path,
                 LOADER_REAL_BINARY);
    else
        snprintf(real_path, sizeof real_path, "%s", LOADER_REAL_BINARY);
}

/* ---- Messages ----------------------------------------------------------------------- */

/* The host's logger takes a printf format: ``text`` goes to it with every '%' doubled. */
static void log_escaped(fmi2CallbackLogger logger, fmi2ComponentEnvironment environment, fmi2String name,
                        fmi2Status status, fmi2String category, const char *text) {
    size_t percents = 0, n = 0;
    const char *p;
    char *escaped;
    if (!text) text = "";
    if (!name) name = LOADER_MODEL;
    if (!logger) {
        fprintf(stderr, "%s: %s\n", name, text);
        return;
    }
    for (p = text; *p; p++) percents += *p == '%';
    if (!percents) {
        logger(environment, name, status, category, text);
        return;
    }
    escaped = malloc(strlen(text) + percents + 1);
    if (!escaped) {
        logger(environment, name, status, category, "(a message with '%%' was lost: out of memory)");
        return;
    }
    for (p = text; *p; p++) {
        if (*p == '%') escaped[n++] = '%';
        escaped[n++] = *p;
    }
    escaped[n] = '\0';
    logger(environment, name, status, category, escaped);
    free(escaped);
}

/* The logger pythonfmu gets: ``environment`` is the instance; the message is plain text.
 * Errors are counted: a setter that logs one returns fmi2Error (`SETTER`). */
static void forward_log(fmi2ComponentEnvironment environment, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Instance *instance = environment;
    if (status >= fmi2Error) instance->errors++;
    log_escaped(instance->host_logger, instance->host_environment, name, status, category, message);
}

__attribute__((format(printf, 5, 0)))
static void vreport(fmi2CallbackLogger logger, fmi2ComponentEnvironment environment, fmi2String name,
                    fmi2Status status, const char *format, va_list args) {
    char text[2 * PATH_MAX + sizeof error];
    vsnprintf(text, sizeof text, format, args);
    log_escaped(logger, environment, name, status, CATEGORY[status], text);
}

/* A message of the loader's own, before there is an instance. */
__attribute__((format(printf, 4, 5)))
static void report_to(const fmi2CallbackFunctions *functions, fmi2String name, fmi2Status status,
                      const char *format, ...) {
    va_list args;
    va_start(args, format);
    vreport(functions ? functions->logger : NULL, functions ? functions->componentEnvironment : NULL, name,
            status, format, args);
    va_end(args);
}

/* A message of the loader's own about an instance; returns ``status``. */
__attribute__((format(printf, 3, 4)))
static fmi2Status report(const Instance *instance, fmi2Status status, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vreport(instance->host_logger, instance->host_environment, instance->name, status, format, args);
    va_end(args);
    return status;
}

/* ---- Loading ------------------------------------------------------------------------ */

#define APPEND(buffer, ...) \
    snprintf((buffer) + strlen(buffer), sizeof(buffer) - strlen(buffer), __VA_ARGS__)

/* The Python this library started (step 2), run by its own thread. */
static struct {
    void (*InitIsolatedConfig)(PyConfig *);
    PyStatus (*SetBytesString)(PyConfig *, wchar_t **, const char *);
    PyStatus (*InitializeFromConfig)(const PyConfig *);
    void (*Clear)(PyConfig *);
    int (*Exception)(PyStatus);
    PyThreadState *(*SaveThread)(void);
    void (*RestoreThread)(PyThreadState *);
    int (*FinalizeEx)(void);
    pthread_mutex_t lock;
    pthread_cond_t changed;
    enum { STARTING, RUNNING, FAILED, STOPPING } state;
    pthread_t thread;
    int owned;                          /* this copy started Python */
} python = {.lock = PTHREAD_MUTEX_INITIALIZER, .changed = PTHREAD_COND_INITIALIZER};

static void set_python_state(int state) {
    pthread_mutex_lock(&python.lock);
    python.state = state;
    pthread_cond_broadcast(&python.changed);
    pthread_mutex_unlock(&python.lock);
}

static int failed_status(PyStatus status, const char *what) {
    if (!python.Exception(status)) return 0;
    if (status.err_msg)
        snprintf(error, sizeof error, "the embedded Python cannot start (%s): %s%s%s", what, status.err_msg,
                 status.func ? " in " : "", status.func ? status.func : "");
    else
        snprintf(error, sizeof error, "the embedded Python cannot start (%s): it asked to exit with "
                 "status %d", what, status.exitcode);
    return 1;
}

static void *run_python(void *unused) {
    PyConfig config;
    PyThreadState *main_thread;
    int ok;
    (void)unused;
    python.InitIsolatedConfig(&config);
    ok = !failed_status(python.SetBytesString(&config, &config.program_name, LOADER_PYTHON), "program name")
         && !failed_status(python.SetBytesString(&config, &config.executable, LOADER_PYTHON), "executable")
         && !failed_status(python.InitializeFromConfig(&config), "initialization with program " LOADER_PYTHON);
    python.Clear(&config);
    if (!ok) {
        set_python_state(FAILED);
        return NULL;
    }
    main_thread = python.SaveThread();
    set_python_state(RUNNING);
    pthread_mutex_lock(&python.lock);
    while (python.state != STOPPING) pthread_cond_wait(&python.changed, &python.lock);
    pthread_mutex_unlock(&python.lock);
    python.RestoreThread(main_thread);
    python.FinalizeEx();
    return NULL;
}

/* Step 2: 0 on success, else ``error`` says why. */
static int start_python(void *libpython) {
    void *self;
#define PYTHON(field, symbol)                                                                  \
    if (!(*(void **)(&python.field) = dlsym(libpython, symbol))) {                             \
        snprintf(error, sizeof error, "the loaded libpython has no %s: %s (a Python 3.8 or "   \
                 "newer is needed)", symbol, dlerror());                                       \
        return -1;                                                                             \
    }
    PYTHON(InitIsolatedConfig, "PyConfig_InitIsolatedConfig")
    PYTHON(SetBytesString, "PyConfig_SetBytesString")
    PYTHON(InitializeFromConfig, "Py_InitializeFromConfig")
    PYTHON(Clear, "PyConfig_Clear")
    PYTHON(Exception, "PyStatus_Exception")
    PYTHON(SaveThread, "PyEval_SaveThread")
    PYTHON(RestoreThread, "PyEval_RestoreThread")
    PYTHON(FinalizeEx, "Py_FinalizeEx")
#undef PYTHON
    if (access(LOADER_PYTHON, X_OK) != 0)
        APPEND(warning, "the build environment's python %s is missing: the interpreter falls back to its "
               "library's own prefix, without that environment's packages. ", LOADER_PYTHON);
    if (pthread_create(&python.thread, NULL, run_python, NULL) != 0) {
        snprintf(error, sizeof error, "cannot start the embedded Python's thread");
        return -1;
    }
    pthread_mutex_lock(&python.lock);
    while (python.state == STARTING) pthread_cond_wait(&python.changed, &python.lock);
    pthread_mutex_unlock(&python.lock);
    if (python.state == FAILED) {
        pthread_join(python.thread, NULL);
        return -1;
    }
    python.owned = 1;
    /* The interpreter lives as long as the process: so must its finalizer, this copy. */
    self = dlopen(self_path, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    if (!self) APPEND(warning, "cannot pin %s: %s. ", self_path, dlerror());
    return 0;
}

static void stop_python(void) {
    set_python_state(STOPPING);
    pthread_join(python.thread, NULL);
}

/* The resources folders pythonfmu put at the front of sys.path (on every fmi2Instantiate;
 * it never takes one out): a host that extracts the FMU to a fresh folder for every run
 * (fmpy.simulate_fmu) would leave one entry per run, each a folder that is gone. */
static struct {
    pthread_mutex_t lock;
    size_t n;
    char folder[4][PATH_MAX];
} given = {.lock = PTHREAD_MUTEX_INITIALIZER};

static void remember_folder(const char *folder) {
    size_t i;
    pthread_mutex_lock(&given.lock);
    for (i = 0; i < given.n && strcmp(given.folder[i], folder) != 0; i++) continue;
    if (i == given.n && given.n < sizeof given.folder / sizeof given.folder[0])
        snprintf(given.folder[given.n++], PATH_MAX, "%s", folder);
    pthread_mutex_unlock(&given.lock);
}

/* Those folders out of sys.path again, when this library is unloaded with no instance
 * alive and Python still runs (not after a Python host finalized its interpreter). */
static void forget_folders(void) {
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    int (*ensure)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    void (*release)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    PyObject *(*sys_object)(const char *) = (PyObject * (*)(const char *))dlsym(RTLD_DEFAULT, "PySys_GetObject");
    const char *(*utf8)(PyObject *) = (const char *(*)(PyObject *))dlsym(RTLD_DEFAULT, "PyUnicode_AsUTF8");
    int (*delete)(PyObject *, Py_ssize_t) = (int (*)(PyObject *, Py_ssize_t))dlsym(RTLD_DEFAULT, "PySequence_DelItem");
    void (*clear)(void) = (void (*)(void))dlsym(RTLD_DEFAULT, "PyErr_Clear");
    PyObject *path;
    Py_ssize_t i;
    size_t k;
    int gil;
    if (!given.n || !is_initialized || !ensure || !release || !sys_object || !utf8 || !delete || !clear ||
        !is_initialized())
        return;
    gil = ensure();
    path = sys_object("path");                               /* borrowed */
    for (i = path && PyList_Check(path) ? PyList_GET_SIZE(path) : 0; i-- > 0;) {
        PyObject *item = PyList_GET_ITEM(path, i);
        const char *text = PyUnicode_Check(item) ? utf8(item) : NULL;
        for (k = 0; text && k < given.n; k++)
            if (!strcmp(text, given.folder[k])) {
                delete(path, i);
                break;
            }
    }
    clear();
    release(gil);
}

static void at_exit(void) {
    exited = 1;
    real.finalizePythonInterpreter();
    /* At a dlclose with instances alive (a host error) pythonfmu's objects stay. */
    if (__atomic_load_n(&live, __ATOMIC_SEQ_CST) == 0) forget_folders();
    if (!python.owned && __atomic_load_n(&live, __ATOMIC_SEQ_CST) == 0) dlclose(library);
    if (python.owned) stop_python();
}

/* Step 1: the Python C API, global; NULL and ``error`` if it cannot be had. */
static void *load_libpython(void) {
    char first[1024];
    void *libpython = dlopen(LOADER_LIBPYTHON, RTLD_NOW | RTLD_GLOBAL);
    if (libpython) return libpython;
    snprintf(first, sizeof first, "%s", dlerror());
    libpython = dlopen(LOADER_LIBPYTHON_SONAME, RTLD_NOW | RTLD_GLOBAL);
    if (!libpython) {
        snprintf(error, sizeof error,
                 "the process has no Python and the build environment's libpython cannot be "
                 "loaded: %s; by soname: %s. This FMU runs in a Python 3.11 with numpy and "
                 "scipy: load such a libpython globally before the FMU, or rebuild the FMU "
                 "with that Python (docs/interoperability.md)", first, dlerror());
        return NULL;
    }
    APPEND(warning, "%s cannot be loaded (%s); loaded %s from the library search path. ",
           LOADER_LIBPYTHON, first, LOADER_LIBPYTHON_SONAME);
    return libpython;
}

/* ---- pythonfmu's second execution of the slave's file ------------------------------ */

/* pythonfmu's findClass, on every fmi2Instantiate, imports the slave's module (cached after
 * the first time), then executes the module's file once more in the module's dict with
 * fresh locals, and looks among the classes of those locals for the deepest subclass of
 * Fmi2Slave, whose name it then reads from the module. Every class of those locals stays
 * alive for ever: findClass leaks the list it makes of each class's __mro__. So every
 * instantiation would create the slave's classes anew and keep them (35-45 kB per
 * instantiation for VehiclePlant and HinfController, whose classes carry many functions).
 * This library points pythonfmu's reference to PyEval_EvalCode (its only call is that
 * execution) at eval_slave_file, which puts into the locals the module's existing classes
 * that findClass can choose (a subclass of a class named Fmi2Slave: the same choice, from
 * the same classes) and executes nothing. findClass also releases one reference it does
 * not own (the module's dict, from PyModule_GetDict); the functions its execution created
 * held references to that dict and hid it: eval_slave_file takes that reference instead. */
static struct {
    int (*DictNext)(PyObject *, Py_ssize_t *, PyObject **, PyObject **);
    int (*DictSetItem)(PyObject *, PyObject *, PyObject *);
} api;

static int is_slave_class(PyObject *value) {
    PyObject *mro;
    Py_ssize_t i;
    if (!PyType_Check(value) || !(mro = ((PyTypeObject *)value)->tp_mro) || !PyTuple_Check(mro)) return 0;
    for (i = 1; i < PyTuple_GET_SIZE(mro); i++) {
        const char *name = ((PyTypeObject *)PyTuple_GET_ITEM(mro, i))->tp_name, *dot = strrchr(name, '.');
        if (!strcmp(dot ? dot + 1 : name, "Fmi2Slave")) return 1;
    }
    return 0;
}

static PyObject *eval_slave_file(PyObject *code, PyObject *globals, PyObject *locals) {
    PyObject *key, *value;
    Py_ssize_t position = 0;
    (void)code;
    while (api.DictNext(globals, &position, &key, &value))
        if (is_slave_class(value) && api.DictSetItem(locals, key, value) != 0) return NULL;
    Py_INCREF(globals);          /* the reference findClass releases */
    Py_INCREF(locals);           /* any new reference: findClass releases the result */
    return locals;
}

/* pythonfmu's relocation of PyEval_EvalCode pointed at eval_slave_file; 0, else -1. */
static int hook_slave_file(void *handle) {
    struct link_map *map;
    const ElfW(Dyn) *dyn;
    const ElfW(Sym) *symbols = NULL;
    const char *names = NULL;
    const ElfW(Rela) *tables[2] = {NULL, NULL};
    size_t sizes[2] = {0, 0}, t, i;
    int hooked = 0;
    if (!(*(void **)&api.DictNext = dlsym(RTLD_DEFAULT, "PyDict_Next")) ||
        !(*(void **)&api.DictSetItem = dlsym(RTLD_DEFAULT, "PyDict_SetItem")) ||
        dlinfo(handle, RTLD_DI_LINKMAP, &map) != 0)
        return -1;
#define ADDRESS(value) ((ElfW(Addr))(value) < map->l_addr ? map->l_addr + (ElfW(Addr))(value) : (ElfW(Addr))(value))
    for (dyn = map->l_ld; dyn->d_tag != DT_NULL; dyn++) {     /* glibc has relocated most of these */
        if (dyn->d_tag == DT_SYMTAB) symbols = (const ElfW(Sym) *)ADDRESS(dyn->d_un.d_ptr);
        if (dyn->d_tag == DT_STRTAB) names = (const char *)ADDRESS(dyn->d_un.d_ptr);
        if (dyn->d_tag == DT_JMPREL) tables[0] = (const ElfW(Rela) *)ADDRESS(dyn->d_un.d_ptr);
        if (dyn->d_tag == DT_PLTRELSZ) sizes[0] = dyn->d_un.d_val;
        if (dyn->d_tag == DT_RELA) tables[1] = (const ElfW(Rela) *)ADDRESS(dyn->d_un.d_ptr);
        if (dyn->d_tag == DT_RELASZ) sizes[1] = dyn->d_un.d_val;
    }
#undef ADDRESS
    if (!symbols || !names) return -1;
    for (t = 0; t < 2; t++)
        for (i = 0; tables[t] && i < sizes[t] / sizeof(ElfW(Rela)); i++) {
            const ElfW(Rela) *r = &tables[t][i];
            unsigned long type = ELF64_R_TYPE(r->r_info);
            void **slot = (void **)(map->l_addr + r->r_offset);
            long page = sysconf(_SC_PAGESIZE);
            void *start = (void *)((ElfW(Addr))slot & ~(ElfW(Addr))(page - 1));
            if ((type != R_X86_64_JUMP_SLOT && type != R_X86_64_GLOB_DAT) ||
                strcmp(names + symbols[ELF64_R_SYM(r->r_info)].st_name, "PyEval_EvalCode") != 0)
                continue;
            /* .got.plt is writable (lazy binding); a RELRO page (BIND_NOW) is made so. */
            if (mprotect(start, (size_t)page, PROT_READ | PROT_WRITE) != 0) return -1;
            *slot = (void *)eval_slave_file;
            hooked = 1;
        }
    return hooked ? 0 : -1;
}

static void load(void) {
    void *libpython = RTLD_DEFAULT;
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");

    if (!is_initialized) {                                   /* 1 */
        if (!(libpython = load_libpython())) return;
        is_initialized = (int (*)(void))dlsym(libpython, "Py_IsInitialized");
        if (!is_initialized) {
            snprintf(error, sizeof error, "%s has no Py_IsInitialized: %s", LOADER_LIBPYTHON, dlerror());
            return;
        }
    }
    if (!is_initialized() && start_python(libpython) != 0) return;   /* 2 */

    library = dlopen(real_path, RTLD_NOW | RTLD_LOCAL);     /* 3 */
    if (!library) {
        snprintf(error, sizeof error, "cannot load pythonfmu's binary %s: %s", real_path, dlerror());
        return;
    }
#define RESOLVE(field, symbol)                                                                 \
    do {                                                                                       \
        *(void **)(&real.field) = dlsym(library, symbol);                                      \
        if (!real.field) {                                                                     \
            snprintf(error, sizeof error, "%s does not export %s", real_path, symbol);         \
            return;                                                                            \
        }                                                                                      \
    } while (0)
    RESOLVE(SetDebugLogging, "fmi2SetDebugLogging");
    RESOLVE(Instantiate, "fmi2Instantiate");
    RESOLVE(FreeInstance, "fmi2FreeInstance");
    RESOLVE(SetupExperiment, "fmi2SetupExperiment");
    RESOLVE(EnterInitializationMode, "fmi2EnterInitializationMode");
    RESOLVE(ExitInitializationMode, "fmi2ExitInitializationMode");
    RESOLVE(Terminate, "fmi2Terminate");
    RESOLVE(Reset, "fmi2Reset");
    RESOLVE(GetReal, "fmi2GetReal");
    RESOLVE(GetInteger, "fmi2GetInteger");
    RESOLVE(GetBoolean, "fmi2GetBoolean");
    RESOLVE(GetString, "fmi2GetString");
    RESOLVE(SetReal, "fmi2SetReal");
    RESOLVE(SetInteger, "fmi2SetInteger");
    RESOLVE(SetBoolean, "fmi2SetBoolean");
    RESOLVE(SetString, "fmi2SetString");
    RESOLVE(GetFMUstate, "fmi2GetFMUstate");
    RESOLVE(SetFMUstate, "fmi2SetFMUstate");
    RESOLVE(FreeFMUstate, "fmi2FreeFMUstate");
    RESOLVE(SerializedFMUstateSize, "fmi2SerializedFMUstateSize");
    RESOLVE(SerializeFMUstate, "fmi2SerializeFMUstate");
    RESOLVE(DeSerializeFMUstate, "fmi2DeSerializeFMUstate");
    RESOLVE(GetDirectionalDerivative, "fmi2GetDirectionalDerivative");
    RESOLVE(SetRealInputDerivatives, "fmi2SetRealInputDerivatives");
    RESOLVE(GetRealOutputDerivatives, "fmi2GetRealOutputDerivatives");
    RESOLVE(DoStep, "fmi2DoStep");
    RESOLVE(CancelStep, "fmi2CancelStep");
    RESOLVE(GetRealStatus, "fmi2GetRealStatus");
    RESOLVE(GetBooleanStatus, "fmi2GetBooleanStatus");
    RESOLVE(finalizePythonInterpreter, "finalizePythonInterpreter");
#undef RESOLVE
    if (hook_slave_file(library) != 0)
        APPEND(warning, "cannot redirect pythonfmu's execution of the slave's file: each instantiation "
               "keeps a copy of the slave's classes (memory). ");

    if (atexit(at_exit) != 0) {                              /* 4: after pythonfmu's initialisers */
        snprintf(error, sizeof error, "atexit failed");
        return;
    }
    loaded = 1;
}

/* ---- Checks of fmi2Instantiate's arguments ------------------------------------------ */

/* Whether ``s`` is UTF-8 as Python decodes it strictly: no overlong forms, no surrogates. */
static int is_utf8(const char *s) {
    const unsigned char *p = (const unsigned char *)s;
    while (*p) {
        unsigned c = *p, n, k, code;
        if (c < 0x80) { p++; continue; }
        if (c >= 0xC2 && c <= 0xDF) n = 1, code = c & 0x1F;
        else if (c >= 0xE0 && c <= 0xEF) n = 2, code = c & 0x0F;
        else if (c >= 0xF0 && c <= 0xF4) n = 3, code = c & 0x07;
        else return 0;
        for (k = 1; k <= n; k++) {
            if ((p[k] & 0xC0) != 0x80) return 0;
            code = (code << 6) | (p[k] & 0x3F);
        }
        if ((n == 2 && (code < 0x800 || (code >= 0xD800 && code <= 0xDFFF))) ||
            (n == 3 && (code < 0x10000 || code > 0x10FFFF)))
            return 0;
        p += n + 1;
    }
    return 1;
}

static int hex(int c) {
    return isdigit(c) ? c - '0' : (c >= 'a' && c <= 'f') ? c - 'a' + 10 : (c >= 'A' && c <= 'F') ? c - 'A' + 10 : -1;
}

#define REFUSE(...) (snprintf(why, why_size, __VA_ARGS__), -1)

/* The folder an RFC 8089 file URI names, into ``path``; -1 and ``why`` if it names none. */
static int decode_file_uri(const char *uri, char *path, size_t size, char *why, size_t why_size) {
    const char *p;
    size_t n = 0;
    if (strncasecmp(uri, "file:", 5) != 0)
        return REFUSE("it is not a file URI (file:///path/to/resources)");
    p = uri + 5;
    if (p[0] == '/' && p[1] == '/') {               /* an authority: empty or localhost */
        const char *host = p + 2, *end = strchr(host, '/');
        size_t length = end ? (size_t)(end - host) : strlen(host);
        if (length && !(length == 9 && strncasecmp(host, "localhost", 9) == 0))
            return REFUSE("it names the host '%.*s': only a local folder can be read (file:///path or "
                          "file://localhost/path)", (int)(length > 200 ? 200 : length), host);
        if (!end) return REFUSE("it names no path");
        p = end;
    } else if (p[0] != '/') {
        return REFUSE("its path is not absolute (file:///path/to/resources)");
    }
    for (; *p; p++) {
        int c = (unsigned char)*p;
        if (c == '%') {
            int high = hex((unsigned char)p[1]), low = high < 0 ? -1 : hex((unsigned char)p[2]);
            if (low < 0) return REFUSE("'%%' at %ld is not followed by two hexadecimal digits", (long)(p - uri));
            c = high * 16 + low;
            if (!c) return REFUSE("it contains %%00");
            p += 2;
        }
        if (n + 1 >= size) return REFUSE("its path is longer than %zu bytes", size - 1);
        path[n++] = (char)c;
    }
    path[n] = '\0';
    if (!is_utf8(path)) return REFUSE("its decoded path is not UTF-8, which the FMU's Python needs");
    if (strstr(path, "%20"))     /* pythonfmu reads every "%20" as a space, even a decoded one */
        return REFUSE("its decoded path contains \"%%20\", which pythonfmu 0.7 would read as a space");
    return 0;
}

/* Whether ``folder`` is what pythonfmu reads: slavemodule.txt naming an existing <module>.py. */
static int check_resources(const char *folder, char *why, size_t why_size) {
    char file[PATH_MAX + 300], module[256];
    struct stat st;
    FILE *f;
    size_t n;
    if (stat(folder, &st) != 0 || !S_ISDIR(st.st_mode))
        return REFUSE("%s is not a folder", folder);
    snprintf(file, sizeof file, "%s/slavemodule.txt", folder);
    if (!(f = fopen(file, "r"))) return REFUSE("%s cannot be read: the FMU has no Python slave", file);
    if (!fgets(module, sizeof module, f)) module[0] = '\0';
    fclose(f);
    n = strcspn(module, "\n");          /* pythonfmu reads the first line, without its '\n' */
    module[n] = '\0';
    if (!n || !(isalpha((unsigned char)module[0]) || module[0] == '_') ||
        strspn(module, "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_") != n)
        return REFUSE("%s names the module '%.80s', not a Python identifier", file, module);
    snprintf(file, sizeof file, "%s/%s.py", folder, module);
    if (stat(file, &st) != 0 || !S_ISREG(st.st_mode))
        return REFUSE("%s (named by slavemodule.txt) is missing", file);
    return 0;
}

#undef REFUSE

/* ---- FMI 2.0 co-simulation ---------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

/* A check of fmi2Instantiate failed: log ``...`` and give NULL. */
#define REFUSE_INSTANCE(...) \
    do { report_to(functions, instanceName, fmi2Error, "fmi2Instantiate: " __VA_ARGS__); return NULL; } while (0)

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    static int warned = 0;
    char folder[PATH_MAX], location[PATH_MAX + 8], why[PATH_MAX + 400];
    Instance *instance;
    if (!instanceName)
        REFUSE_INSTANCE("instanceName is NULL; a non-empty name is required (messages name it '%s')",
                        LOADER_MODEL);
    if (fmuType != fmi2CoSimulation)
        REFUSE_INSTANCE("fmuType %d is not supported: this FMU is co-simulation only (fmi2CoSimulation = %d)",
                        (int)fmuType, (int)fmi2CoSimulation);
    if (!fmuGUID || strcmp(fmuGUID, LOADER_GUID) != 0)
        REFUSE_INSTANCE("GUID %s%.200s%s is not this FMU's: its modelDescription.xml has guid \"%s\"",
                        fmuGUID ? "\"" : "", fmuGUID ? fmuGUID : "NULL", fmuGUID ? "\"" : "", LOADER_GUID);
    if (!fmuResourceLocation)
        REFUSE_INSTANCE("fmuResourceLocation is NULL; the FMU needs its resources folder as a file URI");
    if (decode_file_uri(fmuResourceLocation, folder, sizeof folder, why, sizeof why) != 0 ||
        check_resources(folder, why, sizeof why) != 0)
        REFUSE_INSTANCE("fmuResourceLocation \"%.2000s\" is refused: %s", fmuResourceLocation, why);

    pthread_once(&load_once, load);
    if (!loaded) {
        report_to(functions, instanceName, fmi2Fatal, "%s: the FMU's Python runtime could not be loaded: %s",
                  LOADER_MODEL, error);
        return NULL;
    }
    if (warning[0] && !__atomic_exchange_n(&warned, 1, __ATOMIC_RELAXED))
        report_to(functions, instanceName, fmi2Warning, "%s", warning);

    instance = calloc(1, sizeof *instance + strlen(instanceName) + 1);
    if (!instance) REFUSE_INSTANCE("out of memory");
    strcpy(instance->name, instanceName);
    instance->host_logger = functions ? functions->logger : NULL;
    instance->host_environment = functions ? functions->componentEnvironment : NULL;
    if (functions) instance->callbacks = *functions;
    instance->callbacks.logger = forward_log;
    instance->callbacks.componentEnvironment = instance;
    snprintf(location, sizeof location, "file://%s", folder);
    remember_folder(folder);
    /* Logging on while pythonfmu instantiates: its only message is why it failed. */
    instance->real = real.Instantiate(instanceName, fmuType, fmuGUID, location, &instance->callbacks, visible,
                                      fmi2True);
    if (!instance->real) {
        free(instance);
        return NULL;
    }
    if (!loggingOn) real.SetDebugLogging(instance->real, fmi2False, 0, NULL);
    __atomic_add_fetch(&live, 1, __ATOMIC_SEQ_CST);
    return instance;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *instance = c;
    if (!instance) return;
    /* After the exit handler the interpreter may be finalized: a host that frees its
     * instances from its own, earlier registered, exit handlers leaks them instead. */
    if (exited) return;
    real.FreeInstance(instance->real);
    free(instance);
    __atomic_sub_fetch(&live, 1, __ATOMIC_SEQ_CST);
}

/* The instance ``c``, or fmi2Error from the calling function if it is NULL. */
#define INSTANCE(c)                                   \
    Instance *instance = (c);                         \
    if (UNLIKELY(!instance)) return fmi2Error

/* A NULL array with a non-zero count. */
#define ARRAYS(call, nvr, vr, value)                                                              \
    if (UNLIKELY((nvr) && (!(vr) || !(value))))                                                   \
        return report(instance, fmi2Error, call ": %s is NULL with nvr = %zu; both arrays must hold "    \
                      "nvr elements", !(vr) ? "vr" : "value", (size_t)(nvr))

#define NOT_NULL(call, pointer)                                                                   \
    if (UNLIKELY(!(pointer))) return report(instance, fmi2Error, call ": " #pointer " is NULL")

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    size_t i;
    INSTANCE(c);
    if (nCategories && !categories)
        return report(instance, fmi2Error, "fmi2SetDebugLogging: categories is NULL with nCategories = %zu",
                      nCategories);
    for (i = 0; i < nCategories; i++)
        if (!categories[i])
            return report(instance, fmi2Error, "fmi2SetDebugLogging: categories[%zu] is NULL", i);
    return real.SetDebugLogging(instance->real, loggingOn, nCategories, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    INSTANCE(c);
    return real.SetupExperiment(instance->real, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
}

#define FORWARD0(name)                                          \
    fmi2Status fmi2##name(fmi2Component c) {                    \
        INSTANCE(c);                                            \
        return real.name(instance->real);                       \
    }
FORWARD0(EnterInitializationMode)
FORWARD0(ExitInitializationMode)
FORWARD0(Terminate)
FORWARD0(Reset)
FORWARD0(CancelStep)

#define VALUES(name, type)                                                                        \
    fmi2Status fmi2##name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, type value[]) { \
        INSTANCE(c);                                                                              \
        ARRAYS("fmi2" #name, nvr, vr, value);                                                     \
        return real.name(instance->real, vr, nvr, value);                                         \
    }
VALUES(GetReal, fmi2Real)
VALUES(GetInteger, fmi2Integer)
VALUES(GetBoolean, fmi2Boolean)
VALUES(GetString, fmi2String)
/* pythonfmu 0.7 returns fmi2OK from a setter whatever the slave did, and the only non-OK
 * status a Python slave can give is fmi2Discard from fmi2DoStep: a setter that refused a
 * value (a parameter outside its min/max, a misuse) logs an error, and that is what makes it
 * return fmi2Error here (docs/fmus.md, "Bad input"). */
#define SETTER(name, type)                                                                        \
    fmi2Status fmi2##name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, type value[]) { \
        unsigned errors;                                                                          \
        fmi2Status status;                                                                        \
        INSTANCE(c);                                                                              \
        ARRAYS("fmi2" #name, nvr, vr, value);                                                     \
        errors = instance->errors;                                                                \
        status = real.name(instance->real, vr, nvr, value);                                       \
        return UNLIKELY(instance->errors != errors) && status < fmi2Error ? fmi2Error : status;   \
    }
SETTER(SetReal, const fmi2Real)
SETTER(SetInteger, const fmi2Integer)
SETTER(SetBoolean, const fmi2Boolean)

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    size_t i;
    unsigned errors;
    fmi2Status status;
    INSTANCE(c);
    ARRAYS("fmi2SetString", nvr, vr, value);
    for (i = 0; i < nvr; i++)                  /* a NULL string is the slave's to refuse */
        if (value[i] && !is_utf8(value[i]))
            return report(instance, fmi2Error, "fmi2SetString: the value of value reference %u is not UTF-8; "
                          "a String variable takes UTF-8 text", (unsigned)vr[i]);
    errors = instance->errors;
    status = real.SetString(instance->real, vr, nvr, value);
    return instance->errors != errors && status < fmi2Error ? fmi2Error : status;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    INSTANCE(c);
    NOT_NULL("fmi2GetFMUstate", FMUstate);
    return real.GetFMUstate(instance->real, FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    INSTANCE(c);
    NOT_NULL("fmi2SetFMUstate", FMUstate);
    return real.SetFMUstate(instance->real, FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    fmi2Status status;
    INSTANCE(c);
    NOT_NULL("fmi2FreeFMUstate", FMUstate);
    if (!*FMUstate) return fmi2OK;                     /* FMI 2.0: a NULL state is ignored */
    status = real.FreeFMUstate(instance->real, FMUstate);
    if (status == fmi2OK) *FMUstate = NULL;            /* as FMI 2.0 asks: no double free */
    return status;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    INSTANCE(c);
    NOT_NULL("fmi2SerializedFMUstateSize", FMUstate);
    NOT_NULL("fmi2SerializedFMUstateSize", size);
    return real.SerializedFMUstateSize(instance->real, FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    size_t needed = 0;
    fmi2Status status;
    INSTANCE(c);
    NOT_NULL("fmi2SerializeFMUstate", FMUstate);
    NOT_NULL("fmi2SerializeFMUstate", serializedState);
    /* pythonfmu copies `size` bytes whatever the state's length: past its end if larger. */
    status = real.SerializedFMUstateSize(instance->real, FMUstate, &needed);
    if (status != fmi2OK) return status;
    if (size < needed)
        return report(instance, fmi2Error, "fmi2SerializeFMUstate: size %zu is less than the state's %zu bytes "
                      "(fmi2SerializedFMUstateSize)", size, needed);
    return real.SerializeFMUstate(instance->real, FMUstate, serializedState, needed);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    INSTANCE(c);
    NOT_NULL("fmi2DeSerializeFMUstate", FMUstate);
    if (size && !serializedState)
        return report(instance, fmi2Error, "fmi2DeSerializeFMUstate: serializedState is NULL with size = %zu", size);
    return real.DeSerializeFMUstate(instance->real, serializedState, size, FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    INSTANCE(c);
    return real.GetDirectionalDerivative(instance->real, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown,
                                         dvUnknown);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    INSTANCE(c);
    return real.SetRealInputDerivatives(instance->real, vr, nvr, order, value);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    INSTANCE(c);
    return real.GetRealOutputDerivatives(instance->real, vr, nvr, order, value);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    INSTANCE(c);
    return real.DoStep(instance->real, currentCommunicationPoint, communicationStepSize,
                       noSetFMUStatePriorToCurrentPoint);
}

/* ---- Status (FMI 2.0 section 4.2.3) ------------------------------------------------- */

/* fmi2Discard for a status this FMU cannot give: "If a status is required which cannot be
 * retrieved by the slave it returns fmi2Discard". It never returns fmi2Pending, so neither
 * fmi2DoStepStatus nor fmi2PendingStatus has a value. */
static fmi2Status no_status(const Instance *instance, const char *call, fmi2StatusKind s) {
    return report(instance, fmi2Discard, "%s: status kind %d has no value in this FMU (it answers "
                  "fmi2GetRealStatus(fmi2LastSuccessfulTime) and fmi2GetBooleanStatus(fmi2Terminated); its "
                  "steps are never asynchronous)", call, (int)s);
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    INSTANCE(c);
    NOT_NULL("fmi2GetStatus", value);
    return no_status(instance, "fmi2GetStatus", s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    INSTANCE(c);
    NOT_NULL("fmi2GetRealStatus", value);
    if (s != fmi2LastSuccessfulTime) return no_status(instance, "fmi2GetRealStatus", s);
    return real.GetRealStatus(instance->real, s, value);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    INSTANCE(c);
    NOT_NULL("fmi2GetIntegerStatus", value);
    return no_status(instance, "fmi2GetIntegerStatus", s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    INSTANCE(c);
    NOT_NULL("fmi2GetBooleanStatus", value);
    if (s != fmi2Terminated) return no_status(instance, "fmi2GetBooleanStatus", s);
    return real.GetBooleanStatus(instance->real, s, value);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    INSTANCE(c);
    NOT_NULL("fmi2GetStringStatus", value);
    return no_status(instance, "fmi2GetStringStatus", s);
}
