/* A minimal FMI 2.0 / 3.0 Co-Simulation host for the platform tests (tests/test_win64.py).
 *
 * The same file is compiled natively (cc, against the FMUs' linux64 .so) and with MinGW-w64 (run
 * under Wine, against their win64 .dll), so the two binaries of an FMU are driven by identical calls.
 * It reads a script from stdin, one command a line; every double is its 16 hex digits of IEEE bits
 * (no decimal conversion, so no C library's printf or strtod can round it):
 *
 *   load NAME VERSION LIBRARY TOKEN   instantiate NAME (2: fmi2Instantiate, 3: fmi3InstantiateCoSimulation);
 *                                     instances are numbered 0, 1, ... in load order
 *   init I T0                         setup / enter / exit initialization mode at start time T0
 *   set I VR BITS                     set one Real (Float64)
 *   copy I VR J VR2                   get VR of instance I and set it as VR2 of instance J
 *   step I T H                        doStep from T by H
 *   get I VR...                       print the Reals, one line
 *   free I                            terminate and free
 *
 * A failing call prints one line on stderr and exits with status 1. */
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#ifdef _WIN32
#include <windows.h>
typedef HMODULE Library;
static Library open_library(const char *path) { return LoadLibraryA(path); }
static void *symbol(Library lib, const char *name) { return (void *)GetProcAddress(lib, name); }
static const char *load_error(void) { return "LoadLibrary failed"; }
#else
#include <dlfcn.h>
typedef void *Library;
static Library open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *symbol(Library lib, const char *name) { return dlsym(lib, name); }
static const char *load_error(void) { return dlerror(); }
#endif

#define MAX_INSTANCES 8
#define MAX_LINE 4096

typedef struct {
    int version;
    void *instance;
    fmi2SetupExperimentTYPE *setup2;
    fmi2EnterInitializationModeTYPE *enter2;
    fmi2ExitInitializationModeTYPE *exit2;
    fmi2SetRealTYPE *set2;
    fmi2GetRealTYPE *get2;
    fmi2DoStepTYPE *step2;
    fmi2TerminateTYPE *terminate2;
    fmi2FreeInstanceTYPE *free2;
    fmi3EnterInitializationModeTYPE *enter3;
    fmi3ExitInitializationModeTYPE *exit3;
    fmi3SetFloat64TYPE *set3;
    fmi3GetFloat64TYPE *get3;
    fmi3DoStepTYPE *step3;
    fmi3TerminateTYPE *terminate3;
    fmi3FreeInstanceTYPE *free3;
} Instance;

static Instance instances[MAX_INSTANCES];
static int n_instances = 0;
static int line_number = 0;

static void fail(const char *format, ...) {
    va_list args;
    fflush(stdout);
    va_start(args, format);
    fprintf(stderr, "fmu_host: line %d: ", line_number);
    vfprintf(stderr, format, args);
    fprintf(stderr, "\n");
    va_end(args);
    exit(1);
}

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                    fmi2String message, ...) {
    (void)env;
    fprintf(stderr, "[%s %d %s] %s\n", name ? name : "?", (int)status, category ? category : "", message ? message : "");
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, category ? category : "", message ? message : "");
}

static double parse_bits(const char *text) {
    uint64_t bits = 0;
    if (!text || strlen(text) != 16) fail("expected 16 hex digits, got %s", text ? text : "nothing");
    for (const char *c = text; *c; c++) {
        int digit;
        if (*c >= '0' && *c <= '9') digit = *c - '0';
        else if (*c >= 'a' && *c <= 'f') digit = *c - 'a' + 10;
        else fail("not a hex digit in %s", text);
        bits = (bits << 4) | (uint64_t)digit;
    }
    double value;
    memcpy(&value, &bits, sizeof value);
    return value;
}

static void print_bits(double value) {
    uint64_t bits;
    char text[17];
    memcpy(&bits, &value, sizeof bits);
    for (int i = 15; i >= 0; i--, bits >>= 4) text[i] = "0123456789abcdef"[bits & 15u];
    text[16] = '\0';
    fputs(text, stdout);
}

static void *need(Library lib, const char *name) {
    void *f = symbol(lib, name);
    if (!f) fail("the library has no function %s", name);
    return f;
}

static long parse_int(const char *text) {
    char *end;
    long value;
    if (!text) fail("missing number");
    value = strtol(text, &end, 10);
    if (*end) fail("not a number: %s", text);
    return value;
}

static Instance *instance(const char *text) {
    long i = parse_int(text);
    if (i < 0 || i >= n_instances) fail("no instance %s", text);
    return &instances[i];
}

static void load(const char *name, const char *version, const char *path, const char *token) {
    static fmi2CallbackFunctions callbacks = {logger2, calloc, free, NULL, NULL};
    Instance *in;
    Library lib;
    if (!token) fail("load NAME VERSION LIBRARY TOKEN");
    if (n_instances == MAX_INSTANCES) fail("too many instances");
    lib = open_library(path);
    if (!lib) fail("cannot load %s: %s", path, load_error());
    in = &instances[n_instances];
    in->version = (int)parse_int(version);
    if (in->version == 2) {
        fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)need(lib, "fmi2Instantiate");
        in->setup2 = (fmi2SetupExperimentTYPE *)need(lib, "fmi2SetupExperiment");
        in->enter2 = (fmi2EnterInitializationModeTYPE *)need(lib, "fmi2EnterInitializationMode");
        in->exit2 = (fmi2ExitInitializationModeTYPE *)need(lib, "fmi2ExitInitializationMode");
        in->set2 = (fmi2SetRealTYPE *)need(lib, "fmi2SetReal");
        in->get2 = (fmi2GetRealTYPE *)need(lib, "fmi2GetReal");
        in->step2 = (fmi2DoStepTYPE *)need(lib, "fmi2DoStep");
        in->terminate2 = (fmi2TerminateTYPE *)need(lib, "fmi2Terminate");
        in->free2 = (fmi2FreeInstanceTYPE *)need(lib, "fmi2FreeInstance");
        in->instance = instantiate(name, fmi2CoSimulation, token, "file:///", &callbacks, fmi2False, fmi2False);
    } else if (in->version == 3) {
        fmi3InstantiateCoSimulationTYPE *instantiate =
            (fmi3InstantiateCoSimulationTYPE *)need(lib, "fmi3InstantiateCoSimulation");
        in->enter3 = (fmi3EnterInitializationModeTYPE *)need(lib, "fmi3EnterInitializationMode");
        in->exit3 = (fmi3ExitInitializationModeTYPE *)need(lib, "fmi3ExitInitializationMode");
        in->set3 = (fmi3SetFloat64TYPE *)need(lib, "fmi3SetFloat64");
        in->get3 = (fmi3GetFloat64TYPE *)need(lib, "fmi3GetFloat64");
        in->step3 = (fmi3DoStepTYPE *)need(lib, "fmi3DoStep");
        in->terminate3 = (fmi3TerminateTYPE *)need(lib, "fmi3Terminate");
        in->free3 = (fmi3FreeInstanceTYPE *)need(lib, "fmi3FreeInstance");
        in->instance = instantiate(name, token, NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL,
                                   logger3, NULL);
    } else {
        fail("FMI version %s: 2 or 3", version);
    }
    if (!in->instance) fail("instantiating %s failed", name);
    n_instances++;
}

static void check(int status, const char *call) {
    if (status > 1) fail("%s returned status %d", call, status); /* OK 0 and Warning 1 pass */
}

static void init(Instance *in, double t0) {
    if (in->version == 2) {
        check(in->setup2(in->instance, fmi2False, 0.0, t0, fmi2False, 0.0), "fmi2SetupExperiment");
        check(in->enter2(in->instance), "fmi2EnterInitializationMode");
        check(in->exit2(in->instance), "fmi2ExitInitializationMode");
    } else {
        check(in->enter3(in->instance, fmi3False, 0.0, t0, fmi3False, 0.0), "fmi3EnterInitializationMode");
        check(in->exit3(in->instance), "fmi3ExitInitializationMode");
    }
}

static void set_real(Instance *in, unsigned vr, double value) {
    if (in->version == 2) {
        fmi2ValueReference ref = vr;
        check(in->set2(in->instance, &ref, 1, &value), "fmi2SetReal");
    } else {
        fmi3ValueReference ref = vr;
        check(in->set3(in->instance, &ref, 1, &value, 1), "fmi3SetFloat64");
    }
}

static double get_real(Instance *in, unsigned vr) {
    double value = 0.0;
    if (in->version == 2) {
        fmi2ValueReference ref = vr;
        check(in->get2(in->instance, &ref, 1, &value), "fmi2GetReal");
    } else {
        fmi3ValueReference ref = vr;
        check(in->get3(in->instance, &ref, 1, &value, 1), "fmi3GetFloat64");
    }
    return value;
}

static void do_step(Instance *in, double t, double h) {
    if (in->version == 2) {
        check(in->step2(in->instance, t, h, fmi2True), "fmi2DoStep");
    } else {
        fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
        fmi3Float64 last = t;
        check(in->step3(in->instance, t, h, fmi3True, &event, &terminate, &early, &last), "fmi3DoStep");
    }
}

static void free_instance(Instance *in) {
    if (in->version == 2) {
        check(in->terminate2(in->instance), "fmi2Terminate");
        in->free2(in->instance);
    } else {
        check(in->terminate3(in->instance), "fmi3Terminate");
        in->free3(in->instance);
    }
    in->instance = NULL;
}

static unsigned parse_vr(const char *text) {
    long vr = parse_int(text);
    if (vr < 0) fail("value reference %s", text);
    return (unsigned)vr;
}

static void run(char *line) {
    char *command = strtok(line, " \t\r\n");
    char *a = strtok(NULL, " \t\r\n");
    if (!command) return;
    if (strcmp(command, "load") == 0) {
        char *version = strtok(NULL, " \t\r\n");
        char *path = strtok(NULL, " \t\r\n");
        load(a, version, path, strtok(NULL, " \t\r\n"));
    } else if (strcmp(command, "init") == 0) {
        init(instance(a), parse_bits(strtok(NULL, " \t\r\n")));
    } else if (strcmp(command, "set") == 0) {
        Instance *in = instance(a);
        unsigned vr = parse_vr(strtok(NULL, " \t\r\n"));
        set_real(in, vr, parse_bits(strtok(NULL, " \t\r\n")));
    } else if (strcmp(command, "copy") == 0) {
        Instance *from = instance(a);
        unsigned vr = parse_vr(strtok(NULL, " \t\r\n"));
        Instance *to = instance(strtok(NULL, " \t\r\n"));
        set_real(to, parse_vr(strtok(NULL, " \t\r\n")), get_real(from, vr));
    } else if (strcmp(command, "step") == 0) {
        Instance *in = instance(a);
        double t = parse_bits(strtok(NULL, " \t\r\n"));
        do_step(in, t, parse_bits(strtok(NULL, " \t\r\n")));
    } else if (strcmp(command, "get") == 0) {
        Instance *in = instance(a);
        const char *separator = "";
        for (char *vr = strtok(NULL, " \t\r\n"); vr; vr = strtok(NULL, " \t\r\n")) {
            fputs(separator, stdout);
            print_bits(get_real(in, parse_vr(vr)));
            separator = " ";
        }
        fputs("\n", stdout);
    } else if (strcmp(command, "free") == 0) {
        free_instance(instance(a));
    } else {
        fail("unknown command %s", command);
    }
}

int main(void) {
    static char line[MAX_LINE];
    static char out[1 << 16];
    setvbuf(stdout, out, _IOFBF, sizeof out); /* one write at the end, not one per number (slow under Wine) */
    while (fgets(line, sizeof line, stdin)) {
        line_number++;
        if (!strchr(line, '\n') && !feof(stdin)) fail("line too long");
        run(line);
    }
    return 0;
}
