// hoverfly._planner — nanobind binding of the onboard planner (firmware/include/hoverfly/planner.h).
//
//   default_params() -> {name: float}
//   Planner(params: dict | None, pos_m, sigma_m, head_radius_m)
//     .update(t_s, nav_pos_m, nav_vel_ms, nav_yaw_rad, alt_z_m, alt_zdot_ms, alt_valid, lat_valid,
//             mode, airborne, sp_pos_m, tof (k, 3): t_s, range_m, status) -> command dict
//     .state -> {phase, failure, head_m, ...}
//
// The update's arguments ARE hf_planner_input_t, field by field: the estimates and samples a robot
// has. There is no argument through which anything else could reach the planner.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <cstddef>
#include <cstring>
#include <string>
#include <vector>

extern "C" {
#include "hoverfly/planner.h"
}

namespace nb = nanobind;
using namespace nb::literals;

namespace {

struct ParamField {
    const char *name;
    size_t offset;
};

#define PF(n) {#n, offsetof(hf_planner_params_t, n)}
const ParamField kParams[] = {
    PF(cruise_clearance_m), PF(max_obstacle_height_m), PF(land_from_m), PF(descend_speed_ms),
    PF(disarm_height_m), PF(scan_speed_ms), PF(search_speed_ms),
    PF(transit_speed_ms), PF(climb_speed_ms), PF(search_clearance_m), PF(search_sigmas), PF(search_min_half_m),
    PF(line_spacing_radii), PF(cross_margin_m), PF(step_m), PF(step_fraction),
    PF(head_level_fraction), PF(min_reliability), PF(min_chord_m), PF(max_chord_radii),
    PF(update_period_s), PF(steer_gain), PF(arrive_m), PF(settle_tol_m), PF(settle_s),
    PF(move_timeout_s), PF(estimate_timeout_s), PF(mission_timeout_s), PF(retries),
    PF(along_lead_fraction), PF(ramp_window_s), PF(descent_lead_per_m), PF(drift_fraction), PF(edge_lag_s), PF(runup_m),
};
#undef PF
static_assert(sizeof(kParams) / sizeof(kParams[0]) * sizeof(float) == sizeof(hf_planner_params_t),
              "every hf_planner_params_t field is in kParams");

float *param_ptr(hf_planner_params_t &p, const ParamField &f) {
    return reinterpret_cast<float *>(reinterpret_cast<char *>(&p) + f.offset);
}

nb::dict params_to_dict(hf_planner_params_t p) {
    nb::dict d;
    for (const ParamField &f : kParams) d[f.name] = double(*param_ptr(p, f));
    return d;
}

hf_planner_params_t params_from_dict(nb::object obj) {
    hf_planner_params_t p;
    hf_planner_params_default(&p);
    if (obj.is_none()) return p;
    nb::dict d = nb::cast<nb::dict>(obj);
    for (auto item : d) {
        std::string key = nb::cast<std::string>(item.first);
        bool found = false;
        for (const ParamField &f : kParams) {
            if (key == f.name) {
                double v = nb::cast<double>(item.second);
                if (!std::isfinite(v)) throw nb::value_error(("planner params: " + key + " is not finite").c_str());
                *param_ptr(p, f) = float(v);
                found = true;
            }
        }
        if (!found) throw nb::key_error(("planner params: unknown field " + key).c_str());
    }
    return p;
}

template <size_t N>
void vec_from(nb::object o, float (&dst)[N], const char *what) {
    std::vector<double> v = nb::cast<std::vector<double>>(o);
    if (v.size() != N) throw nb::value_error((std::string(what) + ": expected " + std::to_string(N) + " values").c_str());
    for (size_t i = 0; i < N; ++i) dst[i] = float(v[i]);
}

nb::list floats(const float *v, size_t n) {
    nb::list l;
    for (size_t i = 0; i < n; ++i) l.append(double(v[i]));
    return l;
}

struct Planner {
    hf_planner_t s;
    hf_planner_input_t in;

    Planner(nb::object params, nb::object pos_m, double sigma_m, double head_radius_m) {
        hf_planner_params_t p = params_from_dict(params);
        hf_flower_prior_t prior;
        vec_from(pos_m, prior.pos_m, "pos_m");
        prior.sigma_m = float(sigma_m);
        prior.head_radius_m = float(head_radius_m);
        hf_planner_init(&s, &p, &prior);
        std::memset(&in, 0, sizeof in);
    }

    nb::dict update(double t_s, nb::object nav_pos_m, nb::object nav_vel_ms, double nav_yaw_rad,
                    double alt_z_m, double alt_zdot_ms, bool alt_valid, bool lat_valid, int mode,
                    bool airborne, nb::object sp_pos_m,
                    nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu> tof) {
        std::memset(&in, 0, sizeof in);
        in.t_s = float(t_s);
        vec_from(nav_pos_m, in.nav_pos_m, "nav_pos_m");
        vec_from(nav_vel_ms, in.nav_vel_ms, "nav_vel_ms");
        in.nav_yaw_rad = float(nav_yaw_rad);
        in.alt_z_m = float(alt_z_m);
        in.alt_zdot_ms = float(alt_zdot_ms);
        in.alt_valid = alt_valid;
        in.lat_valid = lat_valid;
        in.mode = uint8_t(mode);
        in.airborne = airborne;
        vec_from(sp_pos_m, in.sp_pos_m, "sp_pos_m");
        if (tof.shape(0) > 0 && tof.shape(1) != 3) throw nb::value_error("tof: expected (k, 3): t_s, range_m, status");
        size_t k = tof.shape(0);
        size_t first = k > HF_PLANNER_MAX_TOF ? k - HF_PLANNER_MAX_TOF : 0; /* keep the newest */
        const double *d = tof.data();
        for (size_t i = first; i < k; ++i) {
            hf_planner_range_t &r = in.tof[in.n_tof++];
            r.t_s = float(d[3 * i]);
            r.range_m = float(d[3 * i + 1]);
            r.status = float(d[3 * i + 2]);
        }
        hf_planner_output_t out;
        hf_planner_update(&s, &in, &out);
        nb::dict c;
        c["send"] = out.send;
        c["fresh"] = int(out.cmd.fresh);
        c["request"] = int(out.cmd.request);
        c["target_m"] = floats(out.cmd.target_m, 3);
        c["target_yaw_rad"] = double(out.cmd.target_yaw_rad);
        c["rate"] = floats(out.cmd.rate, 4);
        c["phase"] = int(out.phase);
        c["done"] = out.done;
        return c;
    }

    nb::dict state() const {
        nb::dict d;
        d["phase"] = std::string(hf_planner_phase_name(s.phase));
        d["failure"] = std::string(hf_planner_failure_name(s.failure));
        d["have_head"] = s.have_head;
        d["head_m"] = floats(s.head_m, 2);
        d["prior_m"] = floats(s.prior.pos_m, 3);
        d["cruise_m"] = double(s.cruise_m);
        d["search_z_m"] = double(s.search_z_m);
        d["search_half_m"] = double(s.search_half_m);
        d["line_spacing_m"] = double(s.line_spacing_m);
        d["raster_index"] = int(s.raster_index);
        d["raster_lines"] = int(s.raster_lines);
        d["elev_m"] = double(s.elev_m);
        d["floor_elev_m"] = double(s.floor_elev_m);
        d["steps"] = int(s.steps);
        d["ramps"] = int(s.ramps);
        d["lead_m"] = double(s.lead_m);
        d["chords"] = int(s.chords);
        d["last_chord_m"] = double(s.line.chord_m);
        d["retries_left"] = int(s.retries_left);
        d["takeoffs"] = int(s.takeoffs);
        d["ground_z_m"] = double(s.ground_z_m);
        d["disarmed"] = s.disarmed;
        d["drift_u"] = double(s.drift_u);
        d["drift_w"] = double(s.drift_w);
        d["n_fix_u"] = int(s.n_fix_u);
        d["n_fix_w"] = int(s.n_fix_w);
        d["updates"] = int(s.updates);
        d["ht_ms"] = double(s.ht_ms);
        d["fix_u"] = std::vector<double>{s.fix_u[0].coord_m, s.fix_u[0].at_ms, s.fix_u[1].coord_m, s.fix_u[1].at_ms};
        d["fix_w"] = std::vector<double>{s.fix_w[0].coord_m, s.fix_w[0].at_ms, s.fix_w[1].coord_m, s.fix_w[1].at_ms};
        return d;
    }
};

}  // namespace

NB_MODULE(_planner, m) {
    m.doc() = "hoverfly onboard planner (C11 float32, planner.h)";
    m.attr("MAX_TOF") = int(HF_PLANNER_MAX_TOF);
    m.def("default_params", [] {
        hf_planner_params_t p;
        hf_planner_params_default(&p);
        return params_to_dict(p);
    });
    for (size_t i = 0; i < sizeof(kParams) / sizeof(kParams[0]); ++i)
        if (kParams[i].offset != i * sizeof(float))
            throw nb::import_error("hoverfly._planner: kParams is not in hf_planner_params_t declaration order");
    m.def("param_names", [] {
        std::vector<std::string> v;
        for (const ParamField &f : kParams) v.push_back(f.name);
        return v;
    }, "hf_planner_params_t field names in declaration order");
    m.def("phase_name", [](int p) { return std::string(hf_planner_phase_name(uint8_t(p))); });
    nb::class_<Planner>(m, "Planner")
        .def(nb::init<nb::object, nb::object, double, double>(), "params"_a, "pos_m"_a, "sigma_m"_a,
             "head_radius_m"_a)
        .def("update", &Planner::update, "t_s"_a, "nav_pos_m"_a, "nav_vel_ms"_a, "nav_yaw_rad"_a,
             "alt_z_m"_a, "alt_zdot_ms"_a, "alt_valid"_a, "lat_valid"_a, "mode"_a, "airborne"_a,
             "sp_pos_m"_a, "tof"_a)
        .def_prop_ro("state", &Planner::state);
}
