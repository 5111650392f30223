/* planner.h — the onboard high-level planner (1-2 Hz, the MCU's second core): take off, fly to
 * the flower prior, find the flower head with the downward ToF, land on it. No operator.
 *
 * It sees ONLY what the robot has (hf_planner_input_t): the flight software's estimates (nav
 * position/velocity/yaw, altitude estimate and validity, lateral validity, commander mode and
 * setpoint) and the downward ToF samples since the last update, plus a prior on the flower
 * (hf_flower_prior_t: head centre, 1-sigma horizontal uncertainty, head radius). There is no
 * field for the simulator's truth; the output is one hf_command_t for the commander.
 *
 *   TAKEOFF -> CLIMB (cruise height) -> TRANSIT (to the search start) -> SEARCH (raster lines
 *   along -u, from the prior region's far edge toward the way in, never past its near edge: what
 *   the robot flew over on the way in lies behind it) -> CROSS (a line along w through the first
 *   chord's middle) -> REFINE (along u through the centre) -> RECROSS (along w again) -> APPROACH
 *   (over the predicted centre at cruise) -> DESCEND (quickly, to 2 cm above the rest height; the
 *   head checked below) -> LAND (the commander's; the drive cut once the feet are down, as the
 *   paper's operator's kill switch) -> DONE       (FAILED: gave up, landing where it is)
 *
 * Drift: each chord fixes the head's coordinate along its line at a known value of the height-
 * time integral A = int alt_z dt; two fixes on the same axis (SEARCH/REFINE along u,
 * CROSS/RECROSS along w) give that axis' drift per metre-second, and the head is predicted
 * forward from the latest fix by drift_fraction of it. With the flight software's earlier gains
 * the estimate drifted at a steady rate proportional to the height (~4 mm/s at 0.31 m); with the
 * current ones its error wanders instead, and drift_fraction is 0 (the latest fix holds). Each
 * chord's middle is moved back along the line's way out by edge_lag_s x speed x (zs / (zs - h) +
 * (zs - h) / zs - 2): nav's error gained over the head's two edges (measured, docs/planner.md).
 *
 * Finding the head relative to what the ToF sees, not the prior alone (the lateral estimate
 * drifts): the planner follows the surface elevation under the robot from the ToF steps. The
 * robot's own height changes slowly (a few mm between 30 Hz samples) while flying over an edge
 * makes the range jump by the step (the histogram-peak sensor switches surface once the nearer
 * one fills ~30 % of the cone); a jump of more than step_m against the range predicted from its
 * rate, confirmed by the next sample, moves the tracked elevation by minus the jump. The surface
 * is "head" when the elevation is above the lowest one of the current line by head_level_fraction
 * of the prior's head height. Each line is flown out and back: the points where the head begins
 * going out and coming back (nav position at the sample times, Hermite-interpolated between
 * updates) are the chord's two ends, and its middle is the head centre along the line. Only
 * entries are used: once over the head the flight software's terrain following climbs, and from
 * the higher point of view the head may fill less than 30 % of the cone (the reading flickers to
 * the floor), so where the head ENDS going out is not trustworthy; where it begins is, from
 * either side at the same height, and the cone's bias is the same at both ends, so it cancels in
 * the middle. Two crossed chords give the centre in the nav frame, the frame the robot then flies
 * in, so the estimate's drift only matters from the last chord to touchdown (a few seconds).
 *
 * Small heads (2.5-3 cm, within the sensor's pulse width of the floor) often slide in over
 * ~0.25 s instead of stepping: with the height setpoint constant, a range that was level and then
 * slides by more than the step threshold within ramp_window_s is the same event as a step (the
 * ramp test, on a ring of the last HF_PLANNER_RING samples kept as integers for the M0+). Nav's
 * lead along the way in over the transit and during the final descent (measured on the twin,
 * docs/planner.md): the raster is shifted by along_lead_fraction x the transit (0 on the current
 * gains), and the descent aims descent_lead_per_m x the height descended further along it.
 *
 * Environment assumptions (documented in docs/planner.md): the nav frame at take-off is the
 * prior's frame (take-off pad at the origin, heading +x); no obstacle is taller than
 * max_obstacle_height_m (no lateral sensing: the robot cruises above every obstacle at
 * cruise_clearance_m, the flight software's terrain following holding it above whatever is
 * below); the search region around the prior is a clearing, free of obstacles up to the search
 * height (the prior's head top + search_clearance_m); the floor there is flat within a step_m.
 *
 * Bounded memory: everything in hf_planner_t; at most HF_PLANNER_MAX_TOF samples per update (the
 * oldest beyond that are the caller's to drop; 30 Hz for 1 s is 30). Never NaN: non-finite inputs
 * are ignored (the planner holds), every target is clamped to the search region and heights.
 */
#ifndef HOVERFLY_PLANNER_H
#define HOVERFLY_PLANNER_H

#include <stdbool.h>
#include <stdint.h>

#include "hoverfly/commander.h"

#define HF_PLANNER_MAX_TOF 64
#define HF_PLANNER_RING 24    /* recent ToF ranges kept for the ramp test (0.8 s at 30 Hz) */

typedef enum {
    HF_PLAN_IDLE = 0,
    HF_PLAN_TAKEOFF = 1,
    HF_PLAN_CLIMB = 2,
    HF_PLAN_TRANSIT = 3,
    HF_PLAN_SEARCH = 4,
    HF_PLAN_CROSS = 5,
    HF_PLAN_REFINE = 6,
    HF_PLAN_RECROSS = 7,
    HF_PLAN_APPROACH = 8,
    HF_PLAN_DESCEND = 9,
    HF_PLAN_LAND = 10,
    HF_PLAN_DONE = 11,
    HF_PLAN_FAILED = 12,
} hf_plan_phase_t;

typedef enum {
    HF_PLAN_OK = 0,
    HF_PLAN_FAIL_NOT_FOUND = 1,  /* the raster ended without a head chord */
    HF_PLAN_FAIL_TIMEOUT = 2,    /* mission_timeout_s passed */
    HF_PLAN_FAIL_ESTIMATE = 3,   /* altitude estimate invalid for too long */
    HF_PLAN_FAIL_LOST_HEAD = 4,  /* the head was not under the robot before landing, retries spent */
    HF_PLAN_FAIL_GROUNDED = 5,   /* the commander landed / disarmed on its own */
} hf_plan_failure_t;

typedef struct {
    float pos_m[3];       /* prior head centre, world frame = nav frame at take-off */
    float sigma_m;        /* 1-sigma horizontal uncertainty of pos_m */
    float head_radius_m;
} hf_flower_prior_t;

typedef struct {
    float t_s;            /* sample time (flight-software clock) */
    float range_m;        /* distance along the sensor axis */
    float status;         /* reliability 0..63 (0: no object) */
} hf_planner_range_t;

typedef struct {
    float t_s;            /* flight-software time of this update */
    float nav_pos_m[3];   /* nav.pos_m: x, y (lateral filter), z = height above the surface */
    float nav_vel_ms[3];
    float nav_yaw_rad;
    float alt_z_m;
    float alt_zdot_ms;
    bool alt_valid;
    bool lat_valid;
    uint8_t mode;         /* hf_mode_t */
    bool airborne;
    float sp_pos_m[3];    /* the commander's current setpoint */
    uint32_t n_tof;
    hf_planner_range_t tof[HF_PLANNER_MAX_TOF]; /* downward ToF since the last update, in order */
    /* (alt_zdot_ms, lat_valid, airborne: what the robot has, passed for other strategies; this
     * one does not use them) */
} hf_planner_input_t;

typedef struct {
    float cruise_clearance_m;     /* cruise height above the higher of head and obstacles */
    float max_obstacle_height_m;  /* environment assumption (no lateral sensing) */
    float land_from_m;            /* LAND from this far above the rest (gear) height */
    float descend_speed_ms;       /* the quick descent over the head */
    float disarm_height_m;        /* touchdown: within this of the rest height, cut the drive */
    float scan_speed_ms;          /* operator-rate speed along a cross/refine line */
    float search_speed_ms;        /* ... along a raster (search) line */
    float transit_speed_ms;       /* top speed of the steered moves between lines */
    float climb_speed_ms;         /* top vertical speed of the steered climb / descent */
    float search_clearance_m;     /* search lines this far above the prior's head top (<= cruise) */
    float search_sigmas;          /* search half-width: search_sigmas * sigma + head radius */
    float search_min_half_m;      /* ... at least this */
    float line_spacing_radii;     /* raster line spacing in head radii */
    float cross_margin_m;         /* cross/refine lines extend this beyond 2 head radii */
    float step_m;                 /* range jump (against the predicted range) that is a surface step */
    float step_fraction;          /* ... at least this fraction of the prior's head height */
    float head_level_fraction;    /* head: elevation above the line's lowest by this x head height */
    float min_reliability;        /* ToF samples below are skipped */
    float min_chord_m;            /* shorter head chords are noise */
    float max_chord_radii;        /* longer chords (in head radii) are not the head */
    float update_period_s;        /* the planner's period (the steering law's step) */
    float steer_gain;             /* fraction of the remaining distance covered per period */
    float arrive_m;               /* the setpoint has arrived this close to the target */
    float settle_tol_m;           /* ... and the estimate is this close (or settle_s passed) */
    float settle_s;               /* (also the wait at a line's turn, twice that while the height moves) */
    float move_timeout_s;         /* a move that never settles: go on anyway */
    float estimate_timeout_s;     /* altitude invalid this long: fail (land) */
    float mission_timeout_s;      /* give up and land after this long */
    float retries;                /* re-searches / re-take-offs after losing the head */
    float along_lead_fraction;    /* nav's lead along the way in, per metre of transit (measured) */
    float ramp_window_s;          /* a range slide within this, from level, is a surface change */
    float descent_lead_per_m;     /* nav's lead along u per metre of the final descent (measured) */
    float drift_fraction;         /* of the two fixes' drift rate, this much predicts the head forward */
    float edge_lag_s;             /* nav's scale transient over the head's edges, as a time (measured) */
    float runup_m;                /* raster lines start this far beyond the region's far edge */
} hf_planner_params_t;

typedef struct {
    uint8_t kind;                 /* hf_plan_phase_t of the line: SEARCH, CROSS or REFINE */
    float dir[2];                 /* unit direction of travel */
    float start_m[2];             /* nav frame */
    float length_m;               /* without the head: the line ends here */
    float max_progress_m;         /* with it: out at most this far (the near limit) */
    uint8_t leg;                  /* 0: along dir, 1: back along -dir */
    bool at_start;                /* reached the start (then: to the search height there) */
    bool turning;                 /* stopped at the turn, the height settling */
    float turn_t_s;
    bool extended;                /* started on the head: moved back once */
    bool in_head;                 /* the surface below is the head (this leg) */
    bool have_entry, have_back_entry, have_chord;
    float entry_m[2];             /* nav position where the head began, going out */
    float back_entry_m[2];        /* ... and coming back: the chord's far end */
    float entry_at_ms, back_entry_at_ms; /* the height-time integral at the two */
    float chord_m;
    float min_elev_m;             /* lowest surface elevation seen on this line */
} hf_plan_line_t;

typedef struct {
    float coord_m;                /* the head centre's coordinate along one axis (from the prior) */
    float at_ms;                  /* the height-time integral when it was seen there */
} hf_plan_fix_t;

typedef struct {
    hf_planner_params_t p;
    hf_flower_prior_t prior;
    uint8_t phase;                /* hf_plan_phase_t */
    uint8_t failure;              /* hf_plan_failure_t */
    bool started;
    float t_start_s, t_phase_s;
    float cruise_m;               /* cruise height above the surface below */
    float search_z_m;             /* the search lines' height */
    float search_half_m;
    float line_spacing_m;
    float step_m;                 /* the step threshold in use */
    float axis_u[2], axis_w[2];   /* the raster frame */
    int32_t raster_index;         /* next raster line: offsets 0, +1, -1, +2, -2 ... */
    int32_t raster_lines;         /* lines in the first pass (a re-search: the other parity) */
    uint8_t raster_pass;          /* 0: first pass, 1, 2: re-searches */
    hf_plan_line_t line;
    bool line_active;             /* flying along the line (else: moving to its start) */
    float target_m[3];            /* the current move's target */
    bool moving, settling;
    float t_move_s, t_settle_s;
    bool have_head;               /* head_m holds a crossed-chord estimate */
    float head_m[2];              /* predicted head centre now (nav frame) */
    float ht_ms;                  /* height-time integral A = int alt_z dt (m s), at the last update */
    float prev_alt_z_m;
    hf_plan_fix_t fix_u[2], fix_w[2]; /* first and latest fix on each axis */
    uint8_t n_fix_u, n_fix_w;
    float w_guess_m;              /* across, from the first chord's middle, before a w fix */
    float drift_u, drift_w;       /* nav drift per unit height-time (m / (m s) = 1/s) */
    float floor_elev_m;           /* the floor's elevation at the last line */
    uint32_t takeoffs;
    float ground_z_m;             /* the height reading at rest on the pad */
    bool disarmed;                /* the planner cut the drive at touchdown */
    /* surface tracking from the ToF */
    bool have_range;
    float last_range_m, last_range_t_s;
    float range_rate_ms;          /* the range's rate from the robot's own vertical motion */
    bool step_pending;
    float pending_range_m;
    float pending_jump_m;
    float pending_t_s;
    float elev_m;                 /* tracked surface elevation (relative; jumps at steps) */
    uint32_t steps;
    uint32_t ramps;               /* surface changes seen as a slide, not a step (small heads) */
    float last_event_t_s;         /* the last step or ramp (the ramp test looks after it only) */
    int32_t ring_t_ms[HF_PLANNER_RING];  /* recent ToF samples as integers (no FPU on the M0+): ms, */
    int32_t ring_r_dmm[HF_PLANNER_RING]; /* ... and the range in 0.1 mm (the sensor's register is 1 mm) */
    uint32_t ring_n, ring_head;   /* samples held, the newest's index */
    float sp_z_m, sp_z_since_s;   /* the height setpoint and since when it is constant */
    float lead_m;                 /* the raster's shift along u for nav's lead over the transit */
    float descend_top_m;          /* the height setpoint where the final descent began */
    /* the previous update's nav (for interpolating sample positions) */
    bool have_prev;
    float prev_t_s, prev_pos_m[2], prev_vel_ms[2];
    float invalid_s;
    int32_t retries_left;
    uint32_t updates;
    uint32_t chords;
} hf_planner_t;

typedef struct {
    bool send;                    /* a command to send now */
    hf_command_t cmd;
    uint8_t phase;                /* hf_plan_phase_t after this update */
    bool done;                    /* DONE or FAILED and on the ground */
} hf_planner_output_t;

void hf_planner_params_default(hf_planner_params_t *p);
void hf_planner_init(hf_planner_t *s, const hf_planner_params_t *p, const hf_flower_prior_t *prior);
void hf_planner_update(hf_planner_t *s, const hf_planner_input_t *in, hf_planner_output_t *out);
const char *hf_planner_phase_name(uint8_t phase);
const char *hf_planner_failure_name(uint8_t failure);

#endif
