/* commander.h — what the robot should do: the arming state machine, setpoints, trajectories and
 * operator increments, above the controllers.
 *
 *   DISARMED --takeoff--> TAKEOFF --reached--> FLYING --land--> LANDING --touchdown--> LANDED
 *      ^                     |                    |                |                    |
 *      +------ disarm (any state), fault (tilt, non-finite) --------+------ takeoff ------+
 *
 * On the ground (DISARMED, LANDED, and TAKEOFF before lift-off) the estimators are held at the
 * ground (flight.c): the ToF reads the landing-gear height and flow is meaningless. At take-off the
 * lateral position origin is reset to (0, 0) and yaw to the current estimate; the height setpoint
 * rises along a minimum-jerk profile; lateral feedback and every integrator engage only once the
 * estimated height is lateral_engage_m above the ground height, so nothing winds up on the ground.
 * Lift-off itself needs evidence: the commanded thrust near the weight AND the ToF reading
 * liftoff_m above the ground height (flight.c). A robot that never leaves the ground (stuck,
 * tethered down, a dead module) aborts the take-off after takeoff_s + takeoff_abort_s and lands.
 *
 * In FLYING the setpoint comes from one of: hold (fixed point), goto (minimum-jerk move), a
 * time-parametrised trajectory (two-setpoint switching with minimum-jerk transitions, a figure
 * eight in the vertical x-z plane, a horizontal circle with yaw), or operator increments
 * (joystick-like rates on x, y, z, yaw integrated into the setpoint, as the paper's operator
 * flew). Trajectories start from rest: their phase rate ramps up smoothly over ramp_s.
 *
 * Link watchdog: when no fresh command has arrived for link_hold_s the setpoint freezes (hold),
 * after link_land_s the robot lands. Zero disables each.
 * Landing detector: height within land_detect_m of the ground height, |zdot| below
 * land_detect_speed for land_detect_s, with the height setpoint already at the ground.
 */
#ifndef HOVERFLY_COMMANDER_H
#define HOVERFLY_COMMANDER_H

#include <stdbool.h>
#include <stdint.h>

typedef enum {
    HF_MODE_DISARMED = 0,
    HF_MODE_TAKEOFF = 1,
    HF_MODE_FLYING = 2,
    HF_MODE_LANDING = 3,
    HF_MODE_LANDED = 4,
} hf_mode_t;

typedef enum {
    HF_REQ_NONE = 0,
    HF_REQ_TAKEOFF = 1,    /* target_m[2] = take-off height (0: params' default) */
    HF_REQ_LAND = 2,
    HF_REQ_DISARM = 3,     /* cut the drive now, from any state */
    HF_REQ_HOLD = 4,       /* freeze the setpoint where it is */
    HF_REQ_GOTO = 5,       /* minimum-jerk move to target_m / target_yaw_rad */
    HF_REQ_TRAJECTORY = 6, /* start traj_* from the current setpoint */
    HF_REQ_OPERATOR = 7,   /* operator increments from rate[] (kept until another request) */
} hf_request_t;

typedef enum {
    HF_TRAJ_SETPOINTS = 0, /* A (traj_a_m) <-> B (traj_b_m): dwell, min-jerk transition, repeat */
    HF_TRAJ_FIGURE8 = 1,   /* centre A; width b.x along x, height b.z along z; one loop/period */
    HF_TRAJ_CIRCLE = 2,    /* starts at A; diameters b.x, b.y; centre at A - (b.x/2, 0); yaw turns
                              yaw_per_rev times per loop */
} hf_traj_kind_t;

typedef struct {
    bool fresh;              /* a packet arrived this tick (also a heartbeat for the watchdog) */
    uint8_t request;         /* hf_request_t */
    float target_m[3];
    float target_yaw_rad;
    uint8_t traj_kind;       /* hf_traj_kind_t */
    float traj_a_m[3];
    float traj_b_m[3];
    float traj_period_s;     /* setpoints: one A->B->A cycle; figure8/circle: one loop */
    float traj_transition_s; /* setpoints: duration of each min-jerk move */
    float traj_yaw_per_rev;  /* circle: yaw turns per loop */
    float rate[4];           /* operator: vx, vy, vz (m/s, world frame), yaw rate (rad/s) */
} hf_command_t;

typedef struct {
    float pos_m[3];
    float vel_ms[3];
    float acc_ms2[3];
    float yaw_rad;
    float yaw_rate_rads;
} hf_setpoint_t;

typedef struct {
    float takeoff_height_m;
    float takeoff_s;          /* duration of the min-jerk climb */
    float lateral_engage_m;   /* height above ground where lateral feedback + integrators engage */
    float liftoff_m;          /* ToF rise above the ground height that confirms lift-off */
    float takeoff_abort_s;    /* no lift-off this long after the climb should have ended: abort */
    float takeoff_tolerance_m;
    float land_speed_ms;
    float land_detect_m;
    float land_detect_speed_ms;
    float land_detect_s;
    float goto_speed_ms;      /* average speed of a goto move */
    float ramp_s;             /* trajectory phase-rate ramp */
    float max_rate_ms;        /* operator rate clamp */
    float max_yaw_rate_rads;
    float link_hold_s;
    float link_land_s;
    float min_height_m;       /* setpoint floor while flying (above ground height) */
    float max_height_m;
} hf_commander_params_t;

typedef struct {
    hf_commander_params_t p;
    uint8_t mode;             /* hf_mode_t (one byte on every ABI: logs and tables stay portable) */
    uint8_t activity;         /* hf_request_t that set the current flying behaviour */
    hf_setpoint_t sp;
    hf_command_t traj;        /* the request that defined the active trajectory / goto */
    float t_activity_s;       /* time since the current activity started (from the tick clock) */
    float traj_phase;         /* figure8/circle phase (rad) */
    float start_m[3], start_yaw_rad; /* where the activity started */
    /* a goto's duration and yaw change, from its start and target: set when it starts (they are
     * constant while it runs; goto_setpoint used to recompute them every tick) */
    float goto_dur_s, goto_dyaw_rad;
    float ground_z_m;         /* height reading at rest on the ground */
    float since_fresh_s;      /* time since the last fresh command (from the tick clock) */
    uint32_t now_us;          /* the tick clock; timers are differences of it, never float sums */
    uint32_t activity_start_us;
    uint32_t last_fresh_us;
    bool has_time;
    float land_timer_s;
    float operator_rate[4];
    /* deferred (set by hf_flight_init with the budgeted schedule: requests handled a few ticks
     * after they arrive, the outer loop every few ticks): the operator's rates are integrated over
     * the times they were in effect, from each request's arrival (op_t_us: where the integral
     * stands; op_pending: what it holds that the setpoint has not taken yet) */
    bool deferred;
    uint32_t op_t_us;
    float op_pending[4];
    bool lateral_engaged;
    bool link_hold;
    bool airborne;            /* left the ground during take-off */
    uint32_t takeoff_aborts;
} hf_commander_t;

typedef struct {
    float pos_m[3];
    float vel_ms[3];
    float yaw_rad;
} hf_nav_t; /* the estimate the commander needs */

void hf_commander_params_default(hf_commander_params_t *p);
void hf_commander_init(hf_commander_t *s, const hf_commander_params_t *p);
/* Process a command (if any), advance the state machine and the setpoint to tick time now_us
 * (dt_s since the previous tick, for integrations). Timers are (int32)(now - start) differences,
 * so they do not drift in float32 however long the flight. */
void hf_commander_update(hf_commander_t *s, const hf_command_t *cmd, const hf_nav_t *nav,
                         float dt_s, uint32_t now_us);
/* The two halves of hf_commander_update, for a caller that runs the state machine at a lower
 * rate than it takes commands (flight.c, params.outer_ticks): _receive handles a fresh command on
 * the tick it arrives (a disarm or a landing request acts at once; nothing when cmd is NULL or
 * not fresh); _advance moves the state machine and the setpoint to now_us, dt_s after its
 * previous call. hf_commander_update is _receive then _advance. */
void hf_commander_receive(hf_commander_t *s, const hf_command_t *cmd, const hf_nav_t *nav, uint32_t now_us);
/* hf_commander_receive's two halves, for a caller that handles a command's request on a later
 * tick than its arrival (flight.c): _heartbeat on the arrival tick (the link watchdog), _request
 * with the arrival time t_us (an activity it starts counts from then). */
void hf_commander_heartbeat(hf_commander_t *s, uint32_t now_us);
void hf_commander_request(hf_commander_t *s, const hf_command_t *cmd, const hf_nav_t *nav, uint32_t t_us);
void hf_commander_advance(hf_commander_t *s, const hf_nav_t *nav, float dt_s, uint32_t now_us);
/* Force DISARMED (safety floor). */
void hf_commander_disarm(hf_commander_t *s);
bool hf_commander_on_ground(const hf_commander_t *s);
/* Minimum-jerk profile s(u) = 10u^3 - 15u^4 + 6u^5 and its first two derivatives, u in [0, 1]. */
void hf_min_jerk(float u, float *s, float *ds, float *dds);

#endif
