/* flight.h — one 480 Hz tick of the flight software:
 *
 *   sensors -> attitude (Mahony) -> altitude KF -> lateral KF -> position
 *           -> commander -> position control -> attitude control -> allocation -> DEA drive
 *           -> safety floor -> outputs
 *
 *   hf_flight_params_default(&params, HF_STACK_HOVERFLY);
 *   hf_flight_init(&flight, &params);
 *   every tick: hf_flight_step(&flight, &input, &command, &output);
 *
 * Everything lives in the caller's hf_flight_t (no heap, no globals); every intermediate value is
 * a readable field for logs and plots. Two configurations, one code base: HF_STACK_PAPER is the
 * structure the paper describes (Mahony with a fixed prior bias, the two 2-state filters without
 * gating, instantaneous-rate flow derotation, ToF tilt correction d*R33, plain integration);
 * HF_STACK_HOVERFLY adds our improvements. Only parameters differ.
 */
#ifndef HOVERFLY_FLIGHT_H
#define HOVERFLY_FLIGHT_H

#include "hoverfly/allocate.h"
#include "hoverfly/altitude.h"
#include "hoverfly/attitude.h"
#include "hoverfly/attitude_control.h"
#include "hoverfly/calibration.h"
#include "hoverfly/commander.h"
#include "hoverfly/drive.h"
#include "hoverfly/lateral.h"
#include "hoverfly/mm_flow.h"
#include "hoverfly/mm_tof.h"
#include "hoverfly/position_control.h"
#include "hoverfly/sensors.h"

typedef enum { HF_STACK_PAPER = 0, HF_STACK_HOVERFLY = 1 } hf_stack_t;

/* A tick's deferrable work (hf_flight_t.tick_work) and the instructions beyond a usual tick's it
 * may take in all (hf_flight_t.tick_load: the flight's items and the recorder's coding of what
 * arrived; the recorder adds its own deferred work up to the budget). flight.c explains the
 * schedule. */
enum {
    HF_WORK_FLOW = 1u,      /* a flow frame's step(s) */
    HF_WORK_TOF = 2u,       /* a ToF sample */
    HF_WORK_COMMANDER = 4u, /* the commander's state machine (outer_ticks > 1) */
    HF_WORK_POSITION = 8u,  /* the position controller (outer_ticks > 1) */
    HF_WORK_REQUEST = 16u,  /* a latched command's request (outer_ticks > 1) */
};
#define HF_TICK_BUDGET 500u

typedef struct {
    float max_tilt_rad;        /* beyond this the drive is cut (a crash is cheaper than a flyaway) */
    float max_dt_s;            /* tick gaps are clamped to this */
    float thrust_min_airborne; /* fraction of weight the command must exceed to count as lift-off */
} hf_safety_params_t;

typedef struct {
    float stack;               /* hf_stack_t, informational */
    hf_attitude_params_t attitude;
    hf_tof_params_t tof;
    hf_altitude_params_t altitude;
    hf_flow_params_t flow;
    hf_lateral_params_t lateral;
    hf_commander_params_t commander;
    hf_position_control_params_t position;
    hf_attitude_control_params_t attitude_control;
    hf_allocate_params_t allocate;
    hf_drive_params_t drive;
    hf_safety_params_t safety;
    hf_calibration_t cal;
    float nav_source;          /* 0 onboard estimates, 1 external pose (hf_input_t ext_*): see flight.c */
    float outer_ticks;         /* ticks per run of the outer loop (commander + position control), 1-8:
                                  1 every tick; more: on ticks without other work (flight.c) */
} hf_flight_params_t;

typedef enum {
    HF_FAULT_NONE = 0,
    HF_FAULT_TILT = 1,
    HF_FAULT_NONFINITE = 2,
    HF_FAULT_ALLOCATION = 3,
} hf_fault_t;

typedef struct {
    float amplitude_v[HF_NUM_MODULES];
    float offset_v[HF_NUM_MODULES];
    float phase_rad;
    float lift_n[HF_NUM_MODULES];
    uint8_t mode;               /* hf_mode_t */
    uint8_t fault;              /* hf_fault_t, latched until the next take-off */
    bool drive_enabled;
} hf_output_t;

/* Field order: the tick reads hf_flight_t's own small fields as offsets from one base register, and
 * the M4's VLDR/VSTR reach only 1020 bytes from it, so the two large members (the parameters, 800
 * bytes, and the gyro history, 1000) come last: each access beyond the reach costs an extra address
 * instruction (layout only: the same bits; hosts read every field by name, introspect.h). */
typedef struct {
    hf_attitude_t att;
    hf_altitude_t alt;
    hf_tof_measurement_t tof_meas;
    hf_lateral_t lat;
    hf_flow_measurement_t flow_meas;
    hf_commander_t cmd;
    hf_position_control_t pos_ctl;
    hf_attitude_control_t att_ctl;
    hf_allocate_t alloc;
    hf_drive_t drive;
    hf_nav_t nav;
    hf_quat_t q_thrust;        /* attitude of the thrust frame (IMU attitude with the trim) */
    hf_quat_t q_trim;
    /* The parameters' trigonometry, computed once by hf_flight_init (a sin/cos is ~80
     * instructions on the M4; these were five per tick with a ToF sample and a flow frame). */
    hf_tof_trig_t tof_trig;
    hf_flow_trig_t flow_trig;
    float cos_max_tilt;        /* cos(safety.max_tilt_rad) */
    /* Roll and pitch of q_thrust are not computed on board (two atan2 and an asin per tick, and
     * only the yaw, nav.yaw_rad, is used): hosts derive them from q_thrust (hf_q_to_euler; the
     * binding records them as "euler_rad"). */
    float thrust_cmd_n;        /* last thrust actually allocated (process input of the filters) */
    float time_s;
    float dt_s;
    uint32_t last_t_us;
    uint32_t last_flow_t_us;
    uint32_t ticks;
    uint32_t nonfinite_inputs;
    uint8_t fault;
    bool has_last_t;
    bool has_last_flow;
    /* the flow frame being processed over two ticks (flight.c): 0 none, 1 its gyro integral is
     * due, 2 its measurement and lateral update are due */
    uint8_t flow_stage;
    uint8_t flow_wait;         /* busy ticks its steps have waited */
    uint8_t pending_flow_squal;
    int16_t pending_flow_dx, pending_flow_dy;
    uint32_t pending_flow_t_us;
    float pending_flow_window_s;
    hf_vec3_t pending_flow_w_int;
    /* a ToF sample waiting for a tick without a flow step (flight.c) */
    bool tof_pending;
    uint8_t tof_wait;          /* ticks it has waited */
    uint8_t pending_tof_reliability;
    uint32_t pending_tof_t_us;
    float pending_tof_distance_m;
    uint8_t tick_work;         /* this tick's deferrable work done (HF_WORK_*) */
    uint16_t tick_load;        /* its estimated instructions beyond a usual tick's, the recorder's
                                  coding of what arrived included (flight.c): the recorder fits its
                                  own deferred work into HF_TICK_BUDGET minus this */
    uint8_t outer_every;       /* params.outer_ticks as a count, 1-8 (hf_flight_init) */
    uint8_t outer_since;       /* ticks since the commander last ran (saturates at 255) */
    float outer_dt_s;          /* time since then: the commander's dt */
    bool pos_due;              /* the commander ran; the position controller has yet to */
    uint8_t pos_wait;          /* ticks it has waited */
    float pos_dt_s;            /* time since the position controller last ran: its dt */
    /* a fresh command whose request waits for a tick of its own (params.outer_ticks > 1): its
     * body as it arrived and its arrival time (flight.c) */
    bool req_pending;
    uint8_t req_wait;          /* ticks it has waited */
    uint32_t req_t_us;
    hf_command_t req_cmd;
    hf_command_t cmd_last;     /* the last fresh command's body (its changes cost the recorder more) */
    uint8_t chg_run;           /* ticks in a row with a changed command (up to 2): deferrals */
    uint32_t cmd_changed;      /* this tick's fresh command's changed fields against the one before
                                  (bit k: field k, as the recorder codes them; 0: the same body, the
                                  recorder trusts it and need not compare) */
    /* External pose (nav_source 1): the latest sample as received, its capture time, the x/y
     * origin taken at the take-off request, the finite-difference velocity (low-passed), and the
     * IMU attitude the sample implies (ext_quat * conj(q_trim)) propagated to now with the
     * bias-corrected gyro (q_thrust = ext_q_now * q_trim). Kept (and recorded)
     * whatever nav_source is; used only with nav_source 1 once a sample has arrived. */
    float ext_pos_m[3];
    hf_quat_t ext_quat;
    float ext_origin_m[2];
    float ext_vel_ms[3];
    hf_quat_t ext_q_now;
    uint32_t ext_t_us;
    bool has_ext;
    hf_gyro_history_t gyro_hist;
    hf_flight_params_t params;
} hf_flight_t;

void hf_flight_params_default(hf_flight_params_t *p, hf_stack_t stack);
/* Returns false (and leaves the robot disarmed with HF_FAULT_ALLOCATION) if the module layout is
 * degenerate; calibration values are used as given (validate them with hf_calibration_validate). */
bool hf_flight_init(hf_flight_t *f, const hf_flight_params_t *p);
void hf_flight_step(hf_flight_t *f, const hf_input_t *in, const hf_command_t *cmd,
                    hf_output_t *out);

#endif
