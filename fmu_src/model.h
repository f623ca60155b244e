/* The 6-DOF underwater-vehicle plant, independent of FMI (fmi2.c wraps it).
 *
 *   M nu_dot + C(nu) nu + D(nu_rel) nu_rel + g(q) = sat(tau)     (CONTROL.md section 2)
 *   p_dot = R(q) v,   q_dot = T(q) omega
 *
 * Frames: NED world, FRD body, quaternion q = [eta, eps] scalar first, body -> NED.
 */
#ifndef UUV_MODEL_H
#define UUV_MODEL_H

#include "variables.h"

/* Everything that makes up the plant's state: get/set/serialize FMUstate copy it whole. */
typedef struct {
    double time;
    double r[N_REALS]; /* every Real variable, indexed by value reference */
    int error_code;
} ModelData;

/* Fill the calculated Reals (Euler angles, applied wrench, accelerations, state derivatives)
 * from the current states, inputs and parameters. */
void model_outputs(ModelData *m);

/* The first invalid parameter's value reference, or -1; *reason says what is wrong. */
int model_invalid_parameter(const ModelData *m, const char **reason);

/* Scale q (4 values) to unit norm; returns 0, or -1 if q is zero or not finite. */
int model_normalise_quaternion(double q[4]);

/* Sub-steps model_step would take for a communication step h. */
long model_substeps(const ModelData *m, double h);

/* Advance the states by h under a constant input: RK4 in model_substeps(h) equal sub-steps that
 * end exactly at h, quaternion renormalised after each. Returns 0, or -1 (states untouched) if the
 * result would not be finite. */
int model_step(ModelData *m, double h);

#endif
