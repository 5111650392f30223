/* min.c — the footprint image: startup + the planner + what it links (soft-float routines, sqrtf),
 * one planner and one input in .bss, no stdio, no heap. main() runs one update so nothing is
 * discarded as unused. */
#include <stdlib.h>
#include <string.h>

#include "hoverfly/planner.h"

static hf_planner_t g_planner;
static hf_planner_input_t g_in;
volatile uint8_t g_sink;

void hf_m0_fault(void);
void hf_m0_fault(void) {
    for (;;) {
    }
}
void exit(int code) {
    (void)code;
    for (;;) {
    }
}

int main(void) {
    hf_planner_params_t p;
    hf_planner_params_default(&p);
    hf_flower_prior_t prior = {{1.0f, 0.0f, 0.09f}, 0.05f, 0.04f};
    hf_planner_init(&g_planner, &p, &prior);
    hf_planner_output_t o;
    hf_planner_update(&g_planner, &g_in, &o);
    g_sink = o.cmd.request;
    return 0;
}
