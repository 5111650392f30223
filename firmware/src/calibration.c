/* calibration.c — defaults, validation and the CRC-checked binary blob of the calibration store. */
#include "hoverfly/calibration.h"

#include <string.h>

#include "hoverfly/hf_math.h"

#define CAL_HEADER_BYTES 8u
#define CAL_CRC_BYTES 4u
#define CAL_FLOATS (3u + 2u + 2u * HF_NUM_MODULES * HF_LIFT_TABLE_POINTS + 3u + 5u)
#define CAL_PAYLOAD_BYTES (CAL_FLOATS * 4u)

/* Default lift table: the paper's module (600 mg max lift, 330 Hz). The paper gives no curve, so
 * this shape is an assumption: lift starts at a 400 V amplitude threshold and rises slightly faster
 * than linearly to 600 mg at 1000 V (DEA strain grows with V^2 but the wing stroke saturates).
 * The robot description (robots/ TOML files) replaces it per module. */
static const float default_table_v[HF_LIFT_TABLE_POINTS] = {400.0f, 500.0f, 600.0f, 700.0f,
                                                            800.0f, 900.0f, 950.0f, 1000.0f};
static const float default_table_mg[HF_LIFT_TABLE_POINTS] = {0.0f,   45.0f,  120.0f, 215.0f,
                                                             325.0f, 445.0f, 520.0f, 600.0f};

HF_COLD void hf_calibration_default(hf_calibration_t *cal) {
    memset(cal, 0, sizeof(*cal));
    for (int m = 0; m < HF_NUM_MODULES; ++m) {
        for (int i = 0; i < HF_LIFT_TABLE_POINTS; ++i) {
            cal->lift_table_v[m][i] = default_table_v[i];
            cal->lift_table_n[m][i] = default_table_mg[i] * 1e-6f * HF_GRAVITY_MS2;
        }
    }
    cal->flow_rad_per_count = 2.13e-3f; /* PX4 paa3905 driver scale at its default resolution */
    cal->flow_sign_x = 1.0f;
    cal->flow_sign_y = 1.0f;
    cal->flow_swap_xy = 0.0f;
    cal->tof_offset_m = 0.0f;
}

static bool finite_in(float x, float lo, float hi) { return hf_isfinitef(x) && x >= lo && x <= hi; }

hf_cal_status_t hf_calibration_validate(const hf_calibration_t *cal) {
    for (int i = 0; i < 3; ++i) {
        if (!finite_in(cal->gyro_bias_rads[i], -0.5f, 0.5f)) return HF_CAL_BAD_VALUE;
        if (!finite_in(cal->torque_trim_nm[i], -1e-3f, 1e-3f)) return HF_CAL_BAD_VALUE;
    }
    if (!finite_in(cal->trim_roll_rad, -0.35f, 0.35f) || !finite_in(cal->trim_pitch_rad, -0.35f, 0.35f))
        return HF_CAL_BAD_VALUE;
    for (int m = 0; m < HF_NUM_MODULES; ++m) {
        for (int i = 0; i < HF_LIFT_TABLE_POINTS; ++i) {
            if (!finite_in(cal->lift_table_v[m][i], 0.0f, 5000.0f)) return HF_CAL_BAD_VALUE;
            if (!finite_in(cal->lift_table_n[m][i], 0.0f, 1.0f)) return HF_CAL_BAD_VALUE;
            if (i > 0) { /* non-decreasing; the inverse needs strictly rising lift where it rises */
                if (cal->lift_table_v[m][i] < cal->lift_table_v[m][i - 1]) return HF_CAL_BAD_VALUE;
                if (cal->lift_table_n[m][i] < cal->lift_table_n[m][i - 1]) return HF_CAL_BAD_VALUE;
            }
        }
        if (!(cal->lift_table_n[m][HF_LIFT_TABLE_POINTS - 1] > cal->lift_table_n[m][0]))
            return HF_CAL_BAD_VALUE;
    }
    if (!finite_in(cal->flow_rad_per_count, 1e-5f, 0.1f)) return HF_CAL_BAD_VALUE;
    if (!(cal->flow_sign_x == 1.0f || cal->flow_sign_x == -1.0f)) return HF_CAL_BAD_VALUE;
    if (!(cal->flow_sign_y == 1.0f || cal->flow_sign_y == -1.0f)) return HF_CAL_BAD_VALUE;
    if (!(cal->flow_swap_xy == 0.0f || cal->flow_swap_xy == 1.0f)) return HF_CAL_BAD_VALUE;
    if (!finite_in(cal->tof_offset_m, -0.1f, 0.1f)) return HF_CAL_BAD_VALUE;
    return HF_CAL_OK;
}

uint32_t hf_crc32(const uint8_t *data, size_t len) {
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < len; ++i) {
        crc ^= data[i];
        for (int b = 0; b < 8; ++b) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return crc ^ 0xFFFFFFFFu;
}

size_t hf_calibration_blob_size(void) { return CAL_HEADER_BYTES + CAL_PAYLOAD_BYTES + CAL_CRC_BYTES; }

static void put_u16(uint8_t *p, uint16_t v) {
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}
static void put_u32(uint8_t *p, uint32_t v) {
    for (int i = 0; i < 4; ++i) p[i] = (uint8_t)((v >> (8 * i)) & 0xFFu);
}
static uint32_t get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static void put_f32(uint8_t *p, float f) {
    uint32_t u;
    memcpy(&u, &f, 4);
    put_u32(p, u);
}
static float get_f32(const uint8_t *p) {
    uint32_t u = get_u32(p);
    float f;
    memcpy(&f, &u, 4);
    return f;
}

/* The payload's float order: one list, used by pack and unpack alike. */
static void cal_floats(hf_calibration_t *cal, float *ptrs[CAL_FLOATS]) {
    size_t n = 0;
    for (int i = 0; i < 3; ++i) ptrs[n++] = &cal->gyro_bias_rads[i];
    ptrs[n++] = &cal->trim_roll_rad;
    ptrs[n++] = &cal->trim_pitch_rad;
    for (int m = 0; m < HF_NUM_MODULES; ++m)
        for (int i = 0; i < HF_LIFT_TABLE_POINTS; ++i) ptrs[n++] = &cal->lift_table_v[m][i];
    for (int m = 0; m < HF_NUM_MODULES; ++m)
        for (int i = 0; i < HF_LIFT_TABLE_POINTS; ++i) ptrs[n++] = &cal->lift_table_n[m][i];
    for (int i = 0; i < 3; ++i) ptrs[n++] = &cal->torque_trim_nm[i];
    ptrs[n++] = &cal->flow_rad_per_count;
    ptrs[n++] = &cal->flow_sign_x;
    ptrs[n++] = &cal->flow_sign_y;
    ptrs[n++] = &cal->flow_swap_xy;
    ptrs[n++] = &cal->tof_offset_m;
}

size_t hf_calibration_pack(const hf_calibration_t *cal, uint8_t *out, size_t cap) {
    size_t total = hf_calibration_blob_size();
    if (cap < total) return 0;
    hf_calibration_t copy = *cal;
    float *ptrs[CAL_FLOATS];
    cal_floats(&copy, ptrs);
    out[0] = 'H';
    out[1] = 'F';
    out[2] = 'C';
    out[3] = 'L';
    put_u16(out + 4, (uint16_t)HF_CAL_VERSION);
    put_u16(out + 6, (uint16_t)CAL_PAYLOAD_BYTES);
    for (size_t i = 0; i < CAL_FLOATS; ++i) put_f32(out + CAL_HEADER_BYTES + 4u * i, *ptrs[i]);
    put_u32(out + CAL_HEADER_BYTES + CAL_PAYLOAD_BYTES, hf_crc32(out, CAL_HEADER_BYTES + CAL_PAYLOAD_BYTES));
    return total;
}

hf_cal_status_t hf_calibration_unpack(hf_calibration_t *cal, const uint8_t *blob, size_t len) {
    if (len < CAL_HEADER_BYTES) return HF_CAL_BAD_LENGTH;
    if (blob[0] != 'H' || blob[1] != 'F' || blob[2] != 'C' || blob[3] != 'L') return HF_CAL_BAD_MAGIC;
    if (get_u16(blob + 4) != HF_CAL_VERSION) return HF_CAL_BAD_VERSION;
    if (get_u16(blob + 6) != CAL_PAYLOAD_BYTES || len != hf_calibration_blob_size()) return HF_CAL_BAD_LENGTH;
    if (get_u32(blob + CAL_HEADER_BYTES + CAL_PAYLOAD_BYTES) != hf_crc32(blob, CAL_HEADER_BYTES + CAL_PAYLOAD_BYTES))
        return HF_CAL_BAD_CRC;
    hf_calibration_t tmp;
    memset(&tmp, 0, sizeof(tmp));
    float *ptrs[CAL_FLOATS];
    cal_floats(&tmp, ptrs);
    for (size_t i = 0; i < CAL_FLOATS; ++i) *ptrs[i] = get_f32(blob + CAL_HEADER_BYTES + 4u * i);
    if (hf_calibration_validate(&tmp) != HF_CAL_OK) return HF_CAL_BAD_VALUE;
    *cal = tmp;
    return HF_CAL_OK;
}
