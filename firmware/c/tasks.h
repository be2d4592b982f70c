/* On-chip tasks (float32): the C twins of firmware/tasks.py, bit-identical (same expressions, same order).
 * r = float[5 n] grouped by quantity, as the ISR's reference block: r[0:n] = q_d, r[n:2n] = qd_d,
 * r[2n:3n] = qdd_d (written by a reference function at tick k, t = k * 1 ms), r[3n:4n] = feed-forward
 * voltages [V], r[4n:5n] = joint load torques [N m] (written by a feed-forward function from r[0:3n]).
 * `p` is the task's data (Task.data); the board header names the pair the ISR calls (BOARD_TASK_*). */
#ifndef DSPTWIN_TASKS_H
#define DSPTWIN_TASKS_H

#include <stdint.h>

/* prm2dof-circle (n = 2): traj_reference and model_feedforward on the model data (model.h layout). */
void task_circle_reference(const float *p, int64_t k, int32_t n, float *r);
void task_circle_feedforward(const float *p, int32_t n, float *r);

/* dh3-helix (n = 3): helical loop of the D-H arm, data layout TASK_H_* (tasks.HELIX_KEYS). */
#define TASK_H_D1 0
#define TASK_H_A2 1
#define TASK_H_A3 2
#define TASK_H_XC 3
#define TASK_H_YC 4
#define TASK_H_Z0 5
#define TASK_H_R 6
#define TASK_H_W 7
#define TASK_H_VZ 8
#define TASK_H_T 9
#define TASK_H_N_DATA 10
/* q = (q1, q2, q3) of tip (x, y, z), elbow branch q3 >= 0 (tasks.helix_ik) */
void task_helix_ik(const float *p, float x, float y, float z, float *q);
void task_helix_reference(const float *p, int64_t k, int32_t n, float *r);

/* joint-quintic (any n): data (seconds, home[n], goal[n]). */
void task_quintic_reference(const float *p, int64_t k, int32_t n, float *r);

/* planar3r-contour (n = 3): a Cartesian line or circle of a planar 3R arm (firmware/contour.py); data
 * layout TASK_C_* (contour.CONTOUR_KEYS), then hold[3] (N m) at TASK_C_HOLD, then the table over the master
 * angle q2[N], q3[N], q2'[N], q3'[N] at TASK_C_TABLE (N = p[TASK_C_N_TABLE]). */
#define TASK_C_L1 0
#define TASK_C_L2 1
#define TASK_C_L3 2
#define TASK_C_PHI 3
#define TASK_C_SHAPE 4
#define TASK_C_X0 5
#define TASK_C_Y0 6
#define TASK_C_X1 7
#define TASK_C_Y1 8
#define TASK_C_XC 9
#define TASK_C_YC 10
#define TASK_C_RADIUS 11
#define TASK_C_THETA0 12
#define TASK_C_TURNS 13
#define TASK_C_SECONDS 14
#define TASK_C_GUIDE0 15
#define TASK_C_GUIDE_RATE 16
#define TASK_C_N_TABLE 17
#define TASK_C_QM0 18
#define TASK_C_DQM 19
#define TASK_C_HOLD 20
#define TASK_C_TABLE 23
void task_contour_reference(const float *p, int64_t k, int32_t n, float *r);
/* Hook "position_reference": out[0:2] = q_d of joints 2, 3 [rad], out[2:4] = q'_d [rad/rad] at master angle
 * qm (Hermite / linear in the table, end values held outside it). */
void task_contour_position_reference(const float *p, float qm, float *out);

/* No feed-forward model: r[3n:5n] = 0. */
void task_zero_feedforward(const float *p, int32_t n, float *r);

#endif
