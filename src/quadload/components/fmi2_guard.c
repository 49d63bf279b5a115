/*
 * fmi2_guard: the FMI 2.0 co-simulation binary of every quadload pythonfmu FMU.
 *
 * It forwards each call to pythonfmu's export library, shipped next to it in
 * binaries/<platform>/ as INNER_LIBRARY, and mends two behaviours of
 * pythonfmu 0.7 that an FMI host cannot live with:
 *
 *  1. A Python exception (an invalid parameter, a singular control law) comes
 *     back as fmi2Fatal, which tells the host that *every* instance of the FMU
 *     is corrupted. It concerns one instance only: the guard returns
 *     fmi2Error (FMI 2.0, section 2.1.3).
 *  2. After such an exception pythonfmu has already released the instance's
 *     Python objects; calling it again (fmi2Terminate, or fmi2FreeInstance,
 *     which releases them a second time) corrupts the interpreter and crashes
 *     the host later. The guard marks the instance as failed and never calls
 *     it again: later calls return fmi2Error, fmi2Terminate returns fmi2OK,
 *     fmi2FreeInstance frees only the guard (the failed instance's few bytes
 *     are not reclaimed).
 *
 *  3. An embedded interpreter needs libpython's symbols in the global scope
 *     (its extension modules, math.so for one, link against them). A C host
 *     that loads the FMU with RTLD_LOCAL leaves them local: the guard loads
 *     PYTHON_LIBRARY with RTLD_GLOBAL before pythonfmu's library.
 *  4. pythonfmu logs the exception as "Fatal py exception encountered:
 *     [doStep] PyObject_CallMethod" plus the exception's repr on a second line;
 *     the guard logs it as one line "ValueError: l must be > 0 m" with status
 *     fmi2Error.
 *  5. pythonfmu releases its Python state twice at process exit (see
 *     release_python_state_at_exit): the guard releases it once, first.
 *
 * Nothing else changes: arguments, values and other log messages pass through.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef INNER_LIBRARY
#define INNER_LIBRARY "pythonfmu-export.so"
#endif
#ifndef PYTHON_LIBRARY
#define PYTHON_LIBRARY "libpython3.so"
#endif

#define FUNCTIONS(X)                                                          \
    X(fmi2GetTypesPlatform) X(fmi2GetVersion) X(fmi2SetDebugLogging)          \
    X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment)             \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode)              \
    X(fmi2Terminate) X(fmi2Reset) X(fmi2GetReal) X(fmi2GetInteger)            \
    X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) X(fmi2SetInteger)       \
    X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate)  \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize)                         \
    X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate)                       \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives)            \
    X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep)           \
    X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus)             \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

static struct {
#define DECLARE(name) name##TYPE *name;
    FUNCTIONS(DECLARE)
#undef DECLARE
} inner;

static void *inner_handle = NULL;
static char load_error[8192] = "";

typedef struct {
    fmi2Component component;        /* the pythonfmu instance */
    int failed;                     /* it raised: never call it again */
    const fmi2CallbackFunctions *callbacks;   /* the host's */
    fmi2CallbackFunctions own;                /* given to pythonfmu: our logger */
    char *name;
} Guard;

#define EXCEPTION_PREFIX "Fatal py exception encountered: "

/* "Type('text')" -> "Type: text" in place (the repr of a Python exception). */
static void plain_exception(char *text) {
    char *open = strchr(text, '(');
    size_t n = strlen(text);
    if (!open || n < 4 || text[n - 1] != ')') return;
    char quote = open[1];
    if ((quote != '\'' && quote != '"') || text[n - 2] != quote || open + 2 > text + n - 2) return;
    size_t name_len = (size_t)(open - text);
    size_t body_len = (size_t)((text + n - 2) - (open + 2));
    memmove(text + name_len + 2, open + 2, body_len);
    text[name_len] = ':';
    text[name_len + 1] = ' ';
    text[name_len + 2 + body_len] = '\0';
}

static void guard_logger(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                         fmi2String category, fmi2String message, ...) {
    Guard *g = (Guard *)env;
    char text[4096];
    va_list args;
    if (!g || !g->callbacks || !g->callbacks->logger) return;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    if (strncmp(text, EXCEPTION_PREFIX, strlen(EXCEPTION_PREFIX)) == 0) {
        char *line = strchr(text, '\n');
        if (line) {
            memmove(text, line + 1, strlen(line + 1) + 1);
            plain_exception(text);
        }
        if (status == fmi2Fatal) status = fmi2Error;
        category = "logStatusError";
    }
    g->callbacks->logger(g->callbacks->componentEnvironment, instanceName, status, category, "%s", text);
}

/* 5. pythonfmu's export library keeps its Python state in a static
 *    std::shared_ptr, destroyed by the C++ exit handlers, and resets the same
 *    shared_ptr again in an ELF destructor (finalizePythonInterpreter), which
 *    runs later: the state is released twice at process exit, which corrupts
 *    the heap now and then ("corrupted double-linked list", SIGABRT after the
 *    results were written). The guard releases it once, first: an exit
 *    handler registered after the library was loaded runs before its C++
 *    exit handlers, and calls finalizePythonInterpreter; the later calls then
 *    find an empty pointer. The guard pins itself (RTLD_NODELETE) so that the
 *    handler runs at exit only, never when a host unloads one FMU while
 *    others still use the interpreter. */
static void (*inner_finalize)(void) = NULL;

static void release_python_state(void) {
    if (inner_finalize) inner_finalize();
}

static void release_python_state_at_exit(const char *self) {
    void (*finalize)(void) = (void (*)(void))dlsym(inner_handle, "finalizePythonInterpreter");
    if (!finalize || inner_finalize) return;
    if (!dlopen(self, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE)) return;
    inner_finalize = finalize;
    atexit(release_python_state);
}

static int load_inner(void) {
    Dl_info info;
    char path[4096];
    const char *slash;
    if (inner_handle) return 1;
    if (!dlopen(PYTHON_LIBRARY, RTLD_NOW | RTLD_GLOBAL)) {
        snprintf(load_error, sizeof load_error, "fmi2_guard: cannot load %s (a Python of this "
                 "version with a shared libpython is needed): %s", PYTHON_LIBRARY, dlerror());
        return 0;
    }
    if (!dladdr((void *)&load_inner, &info) || !info.dli_fname) {
        snprintf(load_error, sizeof load_error, "fmi2_guard: cannot locate its own library");
        return 0;
    }
    slash = strrchr(info.dli_fname, '/');
    snprintf(path, sizeof path, "%.*s%s", slash ? (int)(slash - info.dli_fname + 1) : 0,
             info.dli_fname, INNER_LIBRARY);
    inner_handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!inner_handle) {
        snprintf(load_error, sizeof load_error, "fmi2_guard: cannot load %s: %s", path, dlerror());
        return 0;
    }
#define RESOLVE(name)                                                         \
    inner.name = (name##TYPE *)dlsym(inner_handle, #name);                    \
    if (!inner.name) {                                                        \
        snprintf(load_error, sizeof load_error, "fmi2_guard: %s lacks %s", path, #name); \
        dlclose(inner_handle);                                                \
        inner_handle = NULL;                                                  \
        return 0;                                                             \
    }
    FUNCTIONS(RESOLVE)
#undef RESOLVE
    release_python_state_at_exit(info.dli_fname);
    return 1;
}

static fmi2Status checked(Guard *g, fmi2Status status) {
    if (status == fmi2Fatal) {
        g->failed = 1;
        return fmi2Error;
    }
    return status;
}

static void refuse(Guard *g, const char *function) {
    if (g->callbacks && g->callbacks->logger)
        g->callbacks->logger(g->callbacks->componentEnvironment, g->name, fmi2Error, "logStatusError",
                             "%s refused: the instance failed in an earlier call", function);
}

#define GUARD(c) Guard *g = (Guard *)(c)
#define CALL(function, ...)                                                   \
    do {                                                                      \
        if (g->failed) { refuse(g, #function); return fmi2Error; }            \
        return checked(g, inner.function(g->component, __VA_ARGS__));          \
    } while (0)
#define CALL0(function)                                                       \
    do {                                                                      \
        if (g->failed) { refuse(g, #function); return fmi2Error; }            \
        return checked(g, inner.function(g->component));                      \
    } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Guard *g;
    fmi2Component component;
    if (!load_inner()) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Fatal,
                              "logStatusFatal", "%s", load_error);
        return NULL;
    }
    g = (Guard *)calloc(1, sizeof(Guard));
    if (!g) return NULL;
    g->callbacks = functions;
    g->name = strdup(instanceName ? instanceName : "");
    if (functions) {
        g->own = *functions;
        g->own.logger = guard_logger;
        g->own.componentEnvironment = (fmi2ComponentEnvironment)g;
    }
    component = inner.fmi2Instantiate(instanceName, fmuType, guid, resourceLocation,
                                      functions ? &g->own : NULL, visible, loggingOn);
    if (!component) {
        free(g->name);
        free(g);
        return NULL;
    }
    g->component = component;
    return (fmi2Component)g;
}

void fmi2FreeInstance(fmi2Component c) {
    GUARD(c);
    if (!g) return;
    if (!g->failed) inner.fmi2FreeInstance(g->component);
    free(g->name);
    free(g);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n,
                               const fmi2String categories[]) {
    GUARD(c);
    CALL(fmi2SetDebugLogging, loggingOn, n, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    GUARD(c);
    CALL(fmi2SetupExperiment, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { GUARD(c); CALL0(fmi2EnterInitializationMode); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { GUARD(c); CALL0(fmi2ExitInitializationMode); }

fmi2Status fmi2Terminate(fmi2Component c) {
    GUARD(c);
    if (g->failed) return fmi2OK;       /* nothing left to terminate */
    return checked(g, inner.fmi2Terminate(g->component));
}

fmi2Status fmi2Reset(fmi2Component c) { GUARD(c); CALL0(fmi2Reset); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    GUARD(c);
    CALL(fmi2GetReal, vr, nvr, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    GUARD(c);
    CALL(fmi2GetInteger, vr, nvr, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    GUARD(c);
    CALL(fmi2GetBoolean, vr, nvr, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    GUARD(c);
    CALL(fmi2GetString, vr, nvr, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    GUARD(c);
    CALL(fmi2SetReal, vr, nvr, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    GUARD(c);
    CALL(fmi2SetInteger, vr, nvr, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    GUARD(c);
    CALL(fmi2SetBoolean, vr, nvr, value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    GUARD(c);
    CALL(fmi2SetString, vr, nvr, value);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) { GUARD(c); CALL(fmi2GetFMUstate, state); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) { GUARD(c); CALL(fmi2SetFMUstate, state); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) { GUARD(c); CALL(fmi2FreeFMUstate, state); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    GUARD(c);
    CALL(fmi2SerializedFMUstateSize, state, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    GUARD(c);
    CALL(fmi2SerializeFMUstate, state, bytes, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    GUARD(c);
    CALL(fmi2DeSerializeFMUstate, bytes, size, state);
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,
                                        const fmi2ValueReference vKnown[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    GUARD(c);
    CALL(fmi2GetDirectionalDerivative, vUnknown, nUnknown, vKnown, nKnown, dvKnown, dvUnknown);
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    GUARD(c);
    CALL(fmi2SetRealInputDerivatives, vr, nvr, order, value);
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    GUARD(c);
    CALL(fmi2GetRealOutputDerivatives, vr, nvr, order, value);
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    GUARD(c);
    CALL(fmi2DoStep, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint);
}
fmi2Status fmi2CancelStep(fmi2Component c) { GUARD(c); CALL0(fmi2CancelStep); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    GUARD(c);
    CALL(fmi2GetStatus, s, value);
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    GUARD(c);
    CALL(fmi2GetRealStatus, s, value);
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    GUARD(c);
    CALL(fmi2GetIntegerStatus, s, value);
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    GUARD(c);
    CALL(fmi2GetBooleanStatus, s, value);
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    GUARD(c);
    CALL(fmi2GetStringStatus, s, value);
}
