/* test_introspect.c — the field tables (ports/host/introspect.c) against the real structs.
 *
 * The exact check: fill a struct with 0xFF, clear its padding with GCC's
 * __builtin_clear_padding, and require that the bytes still set (every member byte) are exactly
 * the bytes the table covers plus the members it skips on purpose (hf_flight_t's params and each
 * sub-struct's own params copy p). So a member missing from a table fails here even when it
 * hides in what the compile-time fold in introspect.c cannot tell from padding.
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <string.h>

#include "hf_test.h"
#include "hoverfly/flight.h"
#include "hoverfly/introspect.h"

#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 11
#define HAVE_CLEAR_PADDING 1
#endif

static const char *const k_struct_names[HF_STRUCT_COUNT] = {"PARAMS", "INPUT", "COMMAND",
                                                            "OUTPUT", "STATE"};

static size_t elem_size(uint8_t type) {
    switch (type) {
    case HF_T_F32: case HF_T_U32: case HF_T_I32: return 4;
    case HF_T_U16: case HF_T_I16: return 2;
    case HF_T_U8: case HF_T_BOOL: return 1;
    default: return 0;
    }
}

typedef struct {
    size_t offset, size;
} region_t;

#define SKIP(m) {offsetof(hf_flight_t, m), sizeof(((hf_flight_t *)0)->m)}
static const region_t k_state_skipped[] = {
    SKIP(params), SKIP(att.p),     SKIP(alt.p),     SKIP(lat.p),   SKIP(cmd.p),
    SKIP(pos_ctl.p), SKIP(att_ctl.p), SKIP(alloc.p), SKIP(drive.p), SKIP(tof_meas.reserved),
};

/* covered[b] = how many table entries (or deliberately skipped members) cover byte b */
static unsigned char g_covered[sizeof(hf_flight_t) + sizeof(hf_flight_params_t)];

static void test_tables_basic(void) {
    size_t n = 99;
    CHECK(hf_fields(HF_STRUCT_COUNT, &n) == NULL);
    CHECK_EQ(n, 0);
    CHECK_EQ(hf_struct_size(HF_STRUCT_COUNT), 0);
    CHECK_EQ(hf_struct_size(HF_STRUCT_PARAMS), sizeof(hf_flight_params_t));
    CHECK_EQ(hf_struct_size(HF_STRUCT_INPUT), sizeof(hf_input_t));
    CHECK_EQ(hf_struct_size(HF_STRUCT_COMMAND), sizeof(hf_command_t));
    CHECK_EQ(hf_struct_size(HF_STRUCT_OUTPUT), sizeof(hf_output_t));
    CHECK_EQ(hf_struct_size(HF_STRUCT_STATE), sizeof(hf_flight_t));
    for (int id = 0; id < HF_STRUCT_COUNT; id++) {
        const hf_field_t *t = hf_fields((hf_struct_id_t)id, &n);
        CHECK(t != NULL);
        CHECK(n > 0);
        if (!t) continue;
        size_t size = hf_struct_size((hf_struct_id_t)id);
        size_t prev_end = 0;
        for (size_t i = 0; i < n; i++) {
            size_t es = elem_size(t[i].type);
            CHECK_MSG(es > 0, "%s %s: bad type %u", k_struct_names[id], t[i].name, t[i].type);
            CHECK_MSG(t[i].count > 0, "%s %s", k_struct_names[id], t[i].name);
            CHECK_MSG(t[i].offset % es == 0, "%s %s misaligned", k_struct_names[id], t[i].name);
            CHECK_MSG(t[i].offset + t[i].count * es <= size, "%s %s beyond the struct",
                      k_struct_names[id], t[i].name);
            CHECK_MSG(t[i].offset >= prev_end, "%s %s overlaps or is out of order",
                      k_struct_names[id], t[i].name);
            prev_end = t[i].offset + t[i].count * es;
            CHECK_MSG(hf_field_find((hf_struct_id_t)id, t[i].name) == &t[i],
                      "%s %s: name not unique or not found", k_struct_names[id], t[i].name);
            CHECK_MSG(strncmp(t[i].name, "params.", 7) != 0 && strstr(t[i].name, ".p.") == NULL,
                      "%s %s: params are not part of the state table", k_struct_names[id],
                      t[i].name);
        }
    }
    CHECK(hf_field_find(HF_STRUCT_PARAMS, "no.such.field") == NULL);
    CHECK(hf_field_find(HF_STRUCT_PARAMS, NULL) == NULL);
    CHECK(hf_field_find(HF_STRUCT_COUNT, "stack") == NULL);
}

static void compute_covered(hf_struct_id_t id) {
    size_t n = 0;
    const hf_field_t *t = hf_fields(id, &n);
    size_t size = hf_struct_size(id);
    memset(g_covered, 0, sizeof g_covered);
    for (size_t i = 0; t && i < n; i++) {
        size_t end = t[i].offset + t[i].count * elem_size(t[i].type);
        for (size_t b = t[i].offset; b < end && b < size; b++) g_covered[b]++;
    }
    if (id == HF_STRUCT_STATE) {
        for (size_t r = 0; r < sizeof k_state_skipped / sizeof k_state_skipped[0]; r++) {
            for (size_t b = 0; b < k_state_skipped[r].size; b++)
                g_covered[k_state_skipped[r].offset + b]++;
        }
    }
}

static void test_tables_no_overlap(void) {
    for (int id = 0; id < HF_STRUCT_COUNT; id++) {
        compute_covered((hf_struct_id_t)id);
        size_t size = hf_struct_size((hf_struct_id_t)id);
        for (size_t b = 0; b < size; b++)
            CHECK_MSG(g_covered[b] <= 1, "%s: byte %zu covered twice", k_struct_names[id], b);
    }
}

#ifdef HAVE_CLEAR_PADDING
/* The member bytes of an object of the given type: all ones, padding cleared. */
#define MEMBER_MASK(type, out)                                                                  \
    do {                                                                                        \
        static type obj_;                                                                       \
        memset(&obj_, 0xFF, sizeof obj_);                                                       \
        __builtin_clear_padding(&obj_);                                                         \
        (out) = (const unsigned char *)&obj_;                                                   \
    } while (0)

/* Compare the member bytes mask (of an object placed at `offset` in struct `id`) against the
 * table's coverage (g_covered, computed for `id`). */
static void check_mask(hf_struct_id_t id, const char *what, size_t offset,
                       const unsigned char *mask, size_t size) {
    size_t n = 0;
    const hf_field_t *t = hf_fields(id, &n);
    for (size_t b = 0; b < size; b++) {
        bool member = mask[b] != 0;
        bool covered = g_covered[offset + b] != 0;
        if (member != covered) {
            const char *before = "(start)";
            for (size_t i = 0; t && i < n; i++) {
                if (t[i].offset <= offset + b) before = t[i].name;
            }
            CHECK_MSG(false, "%s %s: byte %zu is %s but %s by the table (after field %s)",
                      k_struct_names[id], what, b, member ? "a member byte" : "padding",
                      covered ? "covered" : "not covered", before);
            return;
        }
    }
    CHECK(true);
}

/* GCC 12 mis-places the padding it clears after an array of padding-free structs (hf_vec3_t
 * rate[48] in hf_gyro_history_t): probe for that before trusting it on hf_flight_t as a whole. */
typedef struct {
    bool a;
    hf_vec3_t r[HF_GYRO_HISTORY];
    bool b;
} probe_t;

static bool clear_padding_handles_struct_arrays(void) {
    const unsigned char *m;
    MEMBER_MASK(probe_t, m);
    for (size_t b = 0; b < sizeof(probe_t); b++) {
        bool member = b < offsetof(probe_t, r) ? b == 0
                      : b < offsetof(probe_t, b) ? true
                                                 : b == offsetof(probe_t, b);
        if ((m[b] != 0) != member) return false;
    }
    return true;
}
#endif

/* Every member byte is covered by exactly the table (+ the skipped members), byte-exact. */
static void test_tables_cover_members(void) {
#ifdef HAVE_CLEAR_PADDING
    const unsigned char *m;
    compute_covered(HF_STRUCT_PARAMS);
    MEMBER_MASK(hf_flight_params_t, m);
    check_mask(HF_STRUCT_PARAMS, "", 0, m, sizeof(hf_flight_params_t));
    compute_covered(HF_STRUCT_INPUT);
    MEMBER_MASK(hf_input_t, m);
    check_mask(HF_STRUCT_INPUT, "", 0, m, sizeof(hf_input_t));
    compute_covered(HF_STRUCT_COMMAND);
    MEMBER_MASK(hf_command_t, m);
    check_mask(HF_STRUCT_COMMAND, "", 0, m, sizeof(hf_command_t));
    compute_covered(HF_STRUCT_OUTPUT);
    MEMBER_MASK(hf_output_t, m);
    check_mask(HF_STRUCT_OUTPUT, "", 0, m, sizeof(hf_output_t));

    compute_covered(HF_STRUCT_STATE);
    /* each embedded struct on its own ... */
#define SUB(member, type)                                                                       \
    do {                                                                                        \
        MEMBER_MASK(type, m);                                                                   \
        check_mask(HF_STRUCT_STATE, #member, offsetof(hf_flight_t, member), m, sizeof(type));   \
    } while (0)
    SUB(att, hf_attitude_t);
    SUB(gyro_hist, hf_gyro_history_t);
    SUB(alt, hf_altitude_t);
    SUB(tof_meas, hf_tof_measurement_t);
    SUB(lat, hf_lateral_t);
    SUB(flow_meas, hf_flow_measurement_t);
    SUB(cmd, hf_commander_t);
    SUB(pos_ctl, hf_position_control_t);
    SUB(att_ctl, hf_attitude_control_t);
    SUB(alloc, hf_allocate_t);
    SUB(drive, hf_drive_t);
    SUB(nav, hf_nav_t);
#undef SUB
    /* ... and the whole of hf_flight_t where the compiler gets it right */
    if (clear_padding_handles_struct_arrays()) {
        MEMBER_MASK(hf_flight_t, m);
        check_mask(HF_STRUCT_STATE, "", 0, m, sizeof(hf_flight_t));
    } else {
        printf("note: __builtin_clear_padding mishandles struct arrays on this compiler; "
               "hf_flight_t checked member struct by member struct only\n");
    }
#else
    printf("note: no __builtin_clear_padding: byte-exact coverage not checked\n");
#endif
}

static void test_known_entries(void) {
    const hf_field_t *f = hf_field_find(HF_STRUCT_PARAMS, "cal.lift_table_v");
    CHECK(f != NULL);
    if (f) {
        CHECK_EQ(f->count, HF_NUM_MODULES * HF_LIFT_TABLE_POINTS);
        CHECK_EQ(f->type, HF_T_F32);
        CHECK_EQ(f->offset, offsetof(hf_flight_params_t, cal.lift_table_v));
    }
    f = hf_field_find(HF_STRUCT_STATE, "att.q");
    CHECK(f != NULL && f->count == 4 && f->type == HF_T_F32);
    f = hf_field_find(HF_STRUCT_STATE, "att.rate_rads");
    CHECK(f != NULL && f->count == 3 && f->type == HF_T_F32);
    f = hf_field_find(HF_STRUCT_STATE, "gyro_hist.rate");
    CHECK(f != NULL && f->count == 3 * HF_GYRO_HISTORY);
    f = hf_field_find(HF_STRUCT_STATE, "cmd.mode");
    CHECK(f != NULL && f->count == 1 && f->type == HF_T_U8); /* stored as uint8_t on every ABI */
    f = hf_field_find(HF_STRUCT_STATE, "alt.last_status");
    CHECK(f != NULL && f->count == 1 && f->type == HF_T_U8);
    f = hf_field_find(HF_STRUCT_INPUT, "flow_dx");
    CHECK(f != NULL && f->type == HF_T_I16);
    f = hf_field_find(HF_STRUCT_OUTPUT, "drive_enabled");
    CHECK(f != NULL && f->type == HF_T_BOOL);
    CHECK(hf_field_find(HF_STRUCT_STATE, "params") == NULL);
    CHECK(hf_field_find(HF_STRUCT_STATE, "att.p.kp") == NULL);
}

static void test_get_set(void) {
    static hf_flight_params_t p;
    static hf_flight_t s;
    static hf_input_t in;
    memset(&p, 0, sizeof p);
    memset(&s, 0, sizeof s);
    memset(&in, 0, sizeof in);

    const hf_field_t *kp = hf_field_find(HF_STRUCT_PARAMS, "attitude.kp");
    p.attitude.kp = 1.25f;
    CHECK_EQ(hf_field_get(&p, kp, 0), 1.25);
    hf_field_set(&p, kp, 0, 0.1);
    CHECK_EQ(p.attitude.kp, 0.1f);
    CHECK(isnan(hf_field_get(&p, kp, 1)));     /* index out of range */
    hf_field_set(&p, kp, 1, 5.0);              /* ignored */
    CHECK(isnan(hf_field_get(&p, NULL, 0)));

    const hf_field_t *lv = hf_field_find(HF_STRUCT_PARAMS, "cal.lift_table_v");
    hf_field_set(&p, lv, 1 * HF_LIFT_TABLE_POINTS + 2, 7.5); /* row-major */
    CHECK_EQ(p.cal.lift_table_v[1][2], 7.5f);

    s.att.q.z = 0.5f;
    s.alt.P[1][0] = 3.0f;
    s.gyro_hist.rate[2].y = -2.0f;
    s.cmd.mode = HF_MODE_LANDING;
    s.has_last_flow = true;
    CHECK_EQ(hf_field_get(&s, hf_field_find(HF_STRUCT_STATE, "att.q"), 3), 0.5);
    CHECK_EQ(hf_field_get(&s, hf_field_find(HF_STRUCT_STATE, "alt.P"), 2), 3.0);
    CHECK_EQ(hf_field_get(&s, hf_field_find(HF_STRUCT_STATE, "gyro_hist.rate"), 7), -2.0);
    CHECK_EQ(hf_field_get(&s, hf_field_find(HF_STRUCT_STATE, "cmd.mode"), 0), HF_MODE_LANDING);
    CHECK_EQ(hf_field_get(&s, hf_field_find(HF_STRUCT_STATE, "has_last_flow"), 0), 1.0);
    hf_field_set(&s, hf_field_find(HF_STRUCT_STATE, "cmd.mode"), 0, 2.0);
    CHECK_EQ(s.cmd.mode, HF_MODE_FLYING);

    const hf_field_t *rel = hf_field_find(HF_STRUCT_INPUT, "tof_reliability");
    hf_field_set(&in, rel, 0, 300.0);
    CHECK_EQ(in.tof_reliability, 255);
    hf_field_set(&in, rel, 0, -5.0);
    CHECK_EQ(in.tof_reliability, 0);
    hf_field_set(&in, rel, 0, 2.5);
    CHECK_EQ(in.tof_reliability, 3);
    hf_field_set(&in, rel, 0, (double)NAN);
    CHECK_EQ(in.tof_reliability, 0);
    const hf_field_t *dx = hf_field_find(HF_STRUCT_INPUT, "flow_dx");
    hf_field_set(&in, dx, 0, -40000.0);
    CHECK_EQ(in.flow_dx, -32768);
    hf_field_set(&in, dx, 0, -2.5);
    CHECK_EQ(in.flow_dx, -3);
    const hf_field_t *t = hf_field_find(HF_STRUCT_INPUT, "t_us");
    hf_field_set(&in, t, 0, 4294967295.0);
    CHECK_EQ(in.t_us, 4294967295u);
    CHECK_EQ(hf_field_get(&in, t, 0), 4294967295.0);
    hf_field_set(&in, t, 0, 1e12);
    CHECK_EQ(in.t_us, 4294967295u);
    const hf_field_t *imu = hf_field_find(HF_STRUCT_INPUT, "imu_new");
    hf_field_set(&in, imu, 0, 0.5);
    CHECK(in.imu_new == true);
    hf_field_set(&in, imu, 0, 0.0);
    CHECK(in.imu_new == false);
    const hf_field_t *gyro = hf_field_find(HF_STRUCT_INPUT, "gyro_rads");
    hf_field_set(&in, gyro, 2, -1.5);
    CHECK_EQ(in.gyro_rads[2], -1.5f);
}

int main(void) {
    RUN_TEST(test_tables_basic);
    RUN_TEST(test_tables_no_overlap);
    RUN_TEST(test_tables_cover_members);
    RUN_TEST(test_known_entries);
    RUN_TEST(test_get_set);
    return hf_test_finish();
}
