/* Q formats of the firmware signals; see firmware/qformats.py for ranges and resolutions. */
#ifndef DSPTWIN_QFORMATS_H
#define DSPTWIN_QFORMATS_H

#define Q_ANGLE 24
#define Q_ERR 24
#define Q_RATE 20
#define Q_ACC 20
#define Q_VOLT 20
#define Q_TORQUE 20
#define Q_GAIN 16
#define Q_COEF 24
#define V_LIMIT 24.0

#endif
