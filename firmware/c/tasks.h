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

/* setpoints (any n): data (seconds, n_rows, home[n], n_rows rows (t, pose[n]), model block); the pose of
 * the last row whose time has come (home before the first), rates and accelerations 0. */
#define TASK_SP_SECONDS 0
#define TASK_SP_ROWS 1
#define TASK_SP_HOME 2
void task_setpoint_reference(const float *p, int64_t k, int32_t n, float *r);

/* The chip's recursive Newton-Euler (firmware/rnea.py): tau = M(q) qdd + C(q, qd) qd + G(q) [N m] of the
 * model block m (n, gravity[3], per joint RNEA_N_LINK values RNEA_L_*), n <= RNEA_MAX_JOINTS. */
#define RNEA_MAX_JOINTS 6
#define RNEA_M_N 0
#define RNEA_M_GX 1
#define RNEA_M_GY 2
#define RNEA_M_GZ 3
#define RNEA_N_HEAD 4
#define RNEA_L_A 0
#define RNEA_L_D 1
#define RNEA_L_SA 2
#define RNEA_L_CA 3
#define RNEA_L_TH 4
#define RNEA_L_M 5
#define RNEA_L_CX 6
#define RNEA_L_CY 7
#define RNEA_L_CZ 8
#define RNEA_L_IXX 9
#define RNEA_L_IYY 10
#define RNEA_L_IZZ 11
#define RNEA_L_IXY 12
#define RNEA_L_IXZ 13
#define RNEA_L_IYZ 14
#define RNEA_N_LINK 15
void rnea_inverse_dynamics(const float *m, int32_t n, const float *q, const float *qd, const float *qdd,
                           float *tau);

/* The model-based feed-forward of a task with a model and drives (firmware/tasks.py with_model): r[4n:5n]
 * = rnea_inverse_dynamics on the desired motion r[0:3n], r[3n:4n] = each drive's command for it (the
 * armature voltage of eq. 7 through the gear's mesh loss, or the torque of a torque-driven joint). d is the
 * drive block: per joint RNEA_N_DRIVE values RNEA_D_* (firmware/rnea.py DRIVE_KEYS). The board header
 * binds it to the task's data: BOARD_TASK_FEEDFORWARD(p, n, r). */
#define RNEA_D_KIND 0
#define RNEA_D_RA 1
#define RNEA_D_LA 2
#define RNEA_D_KM 3
#define RNEA_D_KB 4
#define RNEA_D_JM 5
#define RNEA_D_BM 6
#define RNEA_D_N 7
#define RNEA_D_ETA 8
#define RNEA_N_DRIVE 9
#define RNEA_DRIVE_TORQUE 0
#define RNEA_DRIVE_MOTOR 1
void task_model_feedforward(const float *m, const float *d, int32_t n, float *r);

#endif
