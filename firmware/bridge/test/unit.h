/* A minimal test harness for the host tests: CHECK counts and reports, the program's exit
 * status says whether every check held. */
#ifndef BRIDGE_UNIT_H
#define BRIDGE_UNIT_H

#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>

static unsigned unit_checks;
static unsigned unit_failures;

#define CHECK(cond)                                                                   \
    do {                                                                              \
        unit_checks++;                                                                \
        if (!(cond)) {                                                                \
            unit_failures++;                                                          \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);  \
        }                                                                             \
    } while (0)

#define CHECK_EQ(a, b)                                                                \
    do {                                                                              \
        unsigned long long unit_a_ = (unsigned long long)(a);                         \
        unsigned long long unit_b_ = (unsigned long long)(b);                         \
        unit_checks++;                                                                \
        if (unit_a_ != unit_b_) {                                                     \
            unit_failures++;                                                          \
            fprintf(stderr, "%s:%d: CHECK_EQ failed: %s == %s (%llu != %llu)\n",      \
                    __FILE__, __LINE__, #a, #b, unit_a_, unit_b_);                    \
        }                                                                             \
    } while (0)

/* Runs a test function, naming it if it failed. */
#define RUN(fn)                                                                       \
    do {                                                                              \
        unsigned unit_before_ = unit_failures;                                        \
        fn();                                                                         \
        if (unit_failures != unit_before_) {                                          \
            fprintf(stderr, "FAIL %s\n", #fn);                                        \
        }                                                                             \
    } while (0)

static int unit_report(const char *name)
{
    printf("%s: %u checks, %u failed\n", name, unit_checks, unit_failures);
    return unit_failures == 0u ? EXIT_SUCCESS : EXIT_FAILURE;
}

#endif
