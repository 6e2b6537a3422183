/* SPDX-License-Identifier: MIT */
/*
 * fmu_model.h -- the contract between flexrail's one hand-written FMI 2.0 layer
 * (fmi2_layer.c) and the model part that `flexrail export-fmu` generates for each FMU
 * (fmu_config.h and fmu_model.c), after the shape of the Modelica Reference-FMUs: a model
 * is a table of Real variables addressed by value reference plus a few callbacks, and the
 * layer, which no model edits, does the FMI bookkeeping (modes, logging, memory, the
 * Co-Simulation integrator and sampling).
 *
 * Every variable of an FMU is a Real; its value reference is its index in the instance's
 * array r[FMU_N_REALS]. The continuous states are r[FMU_STATE_VR ...] and their
 * derivatives r[FMU_DERIVATIVE_VR ...] (FMU_N_STATES of each). The model keeps its own
 * working data (checked parameters, output matrices, a discrete state) in struct
 * fmu_model, which fmu_config.h defines and the layer embeds in each instance: there is
 * no global or static mutable state, so any number of instances run side by side.
 *
 * Licence: MIT, like flexrail.
 */
#ifndef FMU_MODEL_H
#define FMU_MODEL_H

#include <stddef.h>

#include "fmu_config.h"

/* What a variable is; the layer refuses a set or get its kind does not allow. */
#define FMU_KIND_PARAMETER 1    /* causality parameter, variability fixed */
#define FMU_KIND_INPUT 2
#define FMU_KIND_OUTPUT 3
#define FMU_KIND_STATE 4        /* continuous state, start value settable before init */
#define FMU_KIND_DERIVATIVE 5

#define FMU_STATES_ALLOC (FMU_N_STATES > 0 ? FMU_N_STATES : 1)

extern const unsigned char fmu_kind[FMU_N_REALS];
extern const char *const fmu_name[FMU_N_REALS];
extern const double fmu_start[FMU_N_REALS];
extern const double fmu_nominal[FMU_STATES_ALLOC];    /* of the continuous states */

/* Checks the parameters in r and prepares m for them. 0 on success; otherwise a one-line
 * message naming the bad parameter, its value and the rule goes into msg (size bytes). */
int fmu_setup(fmu_model *m, const double *r, char *msg, size_t size);

/* xdot (FMU_N_STATES) at the states x and the inputs in r; needs fmu_setup first. */
void fmu_derivatives(const fmu_model *m, const double *r, const double *x, double *xdot);

/* The outputs into r, from the states and inputs in r (and the model's discrete state). */
void fmu_outputs(const fmu_model *m, double *r);

/* The model's discrete state to its initial value (at fmu_setup and fmi2Reset). */
void fmu_reset(fmu_model *m);

/* One sample of a sampled model (FMU_SAMPLE_TIME_DEFINED): the discrete state update with the
 * inputs in r. A continuous model defines it as a no-op. */
void fmu_sample(fmu_model *m, const double *r);

#endif /* FMU_MODEL_H */
