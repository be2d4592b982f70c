/* C99 port of plant.robot.plant_step (double precision, same operation order), the speed-limit reference
 * for benchmarks/bench_loop.py. Reads the pcoef vector of plant.robot.pack and the plant.robot state
 * layout unchanged, so the Python side passes its own arrays. */
#ifndef DSPTWIN_BENCH_PLANT_STEP_H
#define DSPTWIN_BENCH_PLANT_STEP_H

#include <stdint.h>

/* plant.robot state indices */
#define PS_Q1 0
#define PS_Q2 1
#define PS_QD1 2
#define PS_QD2 3
#define PS_I1 4
#define PS_I2 5
#define PS_DEL1 6
#define PS_DEL2 7
#define PS_DELD1 8
#define PS_DELD2 9
#define PS_TH1 10
#define PS_TH2 11
#define PS_WM1 12
#define PS_WM2 13
#define PS_Q01 14
#define PS_Q02 15
#define PS_T 16
#define PS_ILIM1 17
#define PS_ILIM2 18
#define PS_IPK1 19
#define PS_IPK2 20
#define PS_NSTATE 21

/* pcoef layout (plant.arm ARM_*, then plant.robot P_*, M_*, F_*, BL_*, G_*, I_*) */
#define ARM_I1 0
#define ARM_I2 1
#define ARM_M2L1SQ 2
#define ARM_L1HX 3
#define ARM_L1HY 4
#define ARM_G_M1CX 5
#define ARM_G_M1CY 6
#define ARM_G_M2L1 7
#define ARM_G_HX 8
#define ARM_G_HY 9
#define NARM 10
#define P_DT (NARM + 0)
#define P_H (NARM + 1)
#define P_NSUB (NARM + 2)
#define P_MOT (NARM + 3)
#define M_AE 0
#define M_BE 1
#define M_CAVG 2
#define M_RINV 3
#define M_KBN 4
#define M_KMN 5
#define M_J 6
#define M_B 7
#define M_VS 8
#define M_N 9
#define M_CPR 10
#define F_G1 11
#define F_G2 12
#define F_G3 13
#define F_G4 14
#define F_G5 15
#define F_G6 16
#define BL_RIGID 17
#define BL_HALF 18
#define BL_K 19
#define BL_C 20
#define M_LAG 21
#define M_ELINK 22
#define G_KF 23
#define G_KR 24
#define G_VS2 25
#define G_KH 26
#define G_RL 27
#define I_VLIM 28
#define I_MAX 29
#define NMOT 30
#define NPCOEF (P_MOT + 2 * NMOT)

/* Advance the plant by one control period; counts_out[0..1] = x4 encoder counts (unbounded). */
/* Driver states (hardware/driver.py). */
#define DRIVE_COAST 0
#define DRIVE_ON 1
#define DRIVE_BRAKE 2

void plant_step(double *state, const double *pcoef, double duty1, int64_t dir1, double duty2, int64_t dir2,
                int32_t drive, int64_t *counts_out);

#endif
