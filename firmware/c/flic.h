/* FLIC: fuzzy logic (Mamdani, centroid) plus integral per joint, plus the computed-torque feed-forward
 * while the joint's flag FLIC_G_FF is 1; bit-identical to firmware/flic.py (see there for the law, the sets,
 * the table and the bounds). DCL-like: state in a struct (flat array, layout
 * FLIC_X_*), init/reset/run per arithmetic (_iq: interpolated surface table, _f32: float32 inference).
 * flic_run_* has the controller-step signature of the ISR (isr.h); the layout is flic_layout.h
 * (generated from firmware/flic.py's SPEC), this header adds the surface functions. */
#ifndef DSPTWIN_FLIC_H
#define DSPTWIN_FLIC_H

#include <stdint.h>

#include "flic_layout.h"

/* The fuzzy surface: x in [-1, 1] (Q24 for _iq), y in [-10, 10] rad/s (Q20 for _iq) -> volts (Q20). */
float flic_flc_f32(float x, float y);
int64_t flic_surface_iq(int64_t x, int64_t y);

#endif
