/* On-chip trajectory of the 28 s circle task (float32); bit-identical to firmware/trajectory.py. */
#ifndef DSPTWIN_TRAJECTORY_H
#define DSPTWIN_TRAJECTORY_H

#include <stdint.h>

void traj_smoothstep5(float u, float *s, float *ds, float *dds);
void traj_circle_phase(float tau, float *phi, float *phid, float *phidd);
void traj_ik(const float *p, float x, float y, float *q1, float *q2);
void traj_ik_rates(const float *p, float q1, float q2, float vx, float vy, float ax, float ay, float *out);
/* out = (q1, q2, qd1, qd2, qdd1, qdd2) at tick k (t = k * 1 ms) */
void traj_reference(const float *p, int64_t k, float *out);

#endif
