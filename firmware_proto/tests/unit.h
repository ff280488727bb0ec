/* A few macros instead of a framework: failures print file:line and count. */
#ifndef UNIT_H
#define UNIT_H

#include <stdio.h>

extern int unit_failures;
extern int unit_checks;

#define CHECK(cond)                                                              \
    do {                                                                         \
        unit_checks++;                                                           \
        if (!(cond)) {                                                           \
            unit_failures++;                                                     \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
        }                                                                        \
    } while (0)

#define CHECK_EQ(a, b)                                                              \
    do {                                                                            \
        long long va_ = (long long)(a), vb_ = (long long)(b);                       \
        unit_checks++;                                                              \
        if (va_ != vb_) {                                                           \
            unit_failures++;                                                        \
            fprintf(stderr, "%s:%d: %s == %s failed: 0x%llX != 0x%llX\n", __FILE__, \
                    __LINE__, #a, #b, va_, vb_);                                    \
        }                                                                           \
    } while (0)

typedef void (*unit_fn)(void);
typedef struct unit_case {
    const char *name;
    unit_fn fn;
} unit_case;

#endif
