#include <stdio.h>

#include "unit.h"

int unit_failures;
int unit_checks;

extern const char *vectors_path;
extern const unit_case nmt_cases[], hb_cases[], sdo_cases[], pdo_cases[], ds402_cases[], csp_cases[],
    bad_cases[], od_cases[], comm_cases[], vector_cases[];

int main(int argc, char **argv)
{
    const unit_case *suites[] = {od_cases, nmt_cases, hb_cases, sdo_cases, pdo_cases,
                                 ds402_cases, csp_cases, bad_cases, comm_cases, vector_cases};
    if (argc > 1) {
        vectors_path = argv[1];
    }
    int tests = 0;
    for (unsigned s = 0; s < sizeof suites / sizeof suites[0]; s++) {
        for (const unit_case *c = suites[s]; c->name != NULL; c++) {
            int before = unit_failures;
            c->fn();
            tests++;
            printf("%s %s\n", unit_failures == before ? "ok  " : "FAIL", c->name);
        }
    }
    printf("%d tests, %d checks, %d failures\n", tests, unit_checks, unit_failures);
    return unit_failures == 0 ? 0 : 1;
}
