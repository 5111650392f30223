// hoverfly._core — nanobind binding of the flight software (firmware/) through its field tables
// (firmware/include/hoverfly/introspect.h). No struct layout is repeated here: every dict key,
// column and recorded signal is a table entry, so the binding follows the C headers by itself.
//
//   fields(struct_id) -> [(name, type_name, count)]        PARAMS INPUT COMMAND OUTPUT STATE
//   default_params(stack) -> {name: float | [float]}
//   Flight(params).step(input, command) / get(name) / run(inputs, commands, record) / reset()
//   calibration_pack(cal) -> bytes, calibration_unpack(blob) -> dict
//   q_to_euler(q (N, 4)) -> (N, 3)                      the firmware's hf_q_to_euler, float32
//   record_stream(params, inputs, commands, bytes, config) -> dump   the flight recorder on a stream
//
// Derived state: "euler_rad" (roll, pitch, yaw of q_thrust) is no longer computed on board (only
// the yaw is used there, as nav.yaw_rad); get() and run(record=...) derive it from q_thrust with
// the firmware's own hf_q_to_euler, so it has the bits the board computed before.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <mutex>
#include <new>
#include <string>
#include <tuple>
#include <unordered_set>
#include <utility>
#include <vector>

extern "C" {  // the firmware headers have no extern "C" guards of their own
#include "hoverfly/calibration.h"
#include "hoverfly/flight.h"
#include "hoverfly/introspect.h"
#include "hoverfly/recorder.h"
}

namespace nb = nanobind;
using namespace nb::literals;

namespace {

struct Table {
    const hf_field_t *fields = nullptr;
    size_t count = 0;
    const hf_field_t *begin() const { return fields; }
    const hf_field_t *end() const { return fields + count; }
};

Table table(int id) {
    Table t;
    if (id < 0 || id >= HF_STRUCT_COUNT) {
        throw nb::value_error(("unknown struct id " + std::to_string(id) +
                               " (use PARAMS, INPUT, COMMAND, OUTPUT or STATE)")
                                  .c_str());
    }
    t.fields = hf_fields(static_cast<hf_struct_id_t>(id), &t.count);
    return t;
}

const char *type_name(uint8_t type) {
    switch (type) {
    case HF_T_F32: return "f32";
    case HF_T_U32: return "u32";
    case HF_T_I32: return "i32";
    case HF_T_U16: return "u16";
    case HF_T_I16: return "i16";
    case HF_T_U8: return "u8";
    case HF_T_BOOL: return "bool";
    default: return "?";
    }
}

nb::object numpy() { return nb::module_::import_("numpy"); }

// State signals the host derives (hf_flight_t no longer holds them): name, count, compute.
struct Derived {
    const char *name;
    size_t count;
    void (*get)(const hf_flight_t *f, double *out);
};
void derive_euler(const hf_flight_t *f, double *out) {
    float r, p, y;
    hf_q_to_euler(f->q_thrust, &r, &p, &y);
    out[0] = r;
    out[1] = p;
    out[2] = y;
}
const Derived k_derived[] = {{"euler_rad", 3, derive_euler}};
const Derived *find_derived(const std::string &name) {
    for (const Derived &d : k_derived)
        if (name == d.name) return &d;
    return nullptr;
}

// A field's value as a Python float (count 1) or list of floats.
nb::object field_value(const void *base, const hf_field_t &f) {
    if (f.count == 1) return nb::float_(hf_field_get(base, &f, 0));
    nb::list l;
    for (size_t i = 0; i < f.count; i++) l.append(nb::float_(hf_field_get(base, &f, i)));
    return l;
}

nb::dict struct_to_dict(int id, const void *base, const char *strip_prefix = nullptr) {
    nb::dict d;
    size_t plen = strip_prefix ? std::strlen(strip_prefix) : 0;
    for (const hf_field_t &f : table(id)) {
        if (strip_prefix && std::strncmp(f.name, strip_prefix, plen) != 0) continue;
        d[f.name + plen] = field_value(base, f);
    }
    return d;
}

// Numbers from a Python scalar, a (nested) sequence or an array, flattened row-major.
void read_values(nb::handle obj, size_t count, const std::string &what, std::vector<double> &out) {
    out.clear();
    PyObject *o = obj.ptr();
    if (PyFloat_Check(o) || PyLong_Check(o)) {  // includes bool and numpy.float64
        double v = PyFloat_AsDouble(o);
        if (v == -1.0 && PyErr_Occurred()) throw nb::python_error();
        out.push_back(v);
    } else {
        bool flat = PyList_Check(o) || PyTuple_Check(o);
        if (flat) {
            for (nb::handle item : obj) {
                PyObject *io = item.ptr();
                if (!(PyFloat_Check(io) || PyLong_Check(io))) {
                    flat = false;
                    break;
                }
                double v = PyFloat_AsDouble(io);
                if (v == -1.0 && PyErr_Occurred()) throw nb::python_error();
                out.push_back(v);
            }
        }
        if (!flat) {
            out.clear();
            nb::object arr;
            try {
                arr = numpy().attr("ascontiguousarray")(obj, "dtype"_a = "float64").attr("reshape")(-1);
            } catch (nb::python_error &e) {
                throw nb::value_error((what + ": expected a number or a sequence of numbers, got " +
                                       std::string(nb::str(nb::type_name(obj.type())).c_str()))
                                          .c_str());
            }
            auto a = nb::cast<nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>>(arr);
            out.assign(a.data(), a.data() + a.shape(0));
        }
    }
    if (out.size() != count) {
        throw nb::value_error((what + ": expected " + std::to_string(count) + " value" +
                               (count == 1 ? "" : "s") + ", got " + std::to_string(out.size()))
                                  .c_str());
    }
}

std::string key_of(nb::handle k, const char *label) {
    if (!nb::isinstance<nb::str>(k)) {
        throw nb::type_error((std::string(label) + " keys must be str, got " +
                              nb::str(nb::type_name(k.type())).c_str())
                                 .c_str());
    }
    return nb::borrow<nb::str>(k).c_str();
}

// Fill a struct from a dict of table names (optionally all prefixed: "cal." for calibrations,
// given without it). complete: every table entry (under the prefix) must be present.
void fill_struct(int id, void *base, nb::dict d, bool complete, const char *label,
                 const char *prefix = nullptr) {
    std::string pre = prefix ? prefix : "";
    std::vector<double> vals;
    for (auto [k, v] : d) {
        std::string key = key_of(k, label);
        const hf_field_t *f = hf_field_find(static_cast<hf_struct_id_t>(id), (pre + key).c_str());
        if (!f) throw nb::value_error(("unknown " + std::string(label) + " key '" + key + "'").c_str());
        read_values(v, f->count, std::string(label) + " '" + key + "'", vals);
        for (size_t i = 0; i < vals.size(); i++) hf_field_set(base, f, i, vals[i]);
    }
    if (complete) {
        std::vector<std::string> missing;
        for (const hf_field_t &f : table(id)) {
            if (!pre.empty() && std::strncmp(f.name, pre.c_str(), pre.size()) != 0) continue;
            const char *key = f.name + pre.size();
            if (!d.contains(key)) missing.emplace_back(key);
        }
        if (!missing.empty()) {
            std::string msg = "missing " + std::string(label) + " key '" + missing[0] + "'";
            if (missing.size() > 1) msg += " (and " + std::to_string(missing.size() - 1) + " more)";
            msg += ": every key is required (start from default_params())";
            throw nb::key_error(msg.c_str());
        }
    }
}

const char *cal_status_text(hf_cal_status_t s) {
    switch (s) {
    case HF_CAL_OK: return "ok (HF_CAL_OK)";
    case HF_CAL_BAD_LENGTH: return "bad length (HF_CAL_BAD_LENGTH)";
    case HF_CAL_BAD_MAGIC: return "bad magic, not a calibration blob (HF_CAL_BAD_MAGIC)";
    case HF_CAL_BAD_VERSION: return "unsupported version (HF_CAL_BAD_VERSION)";
    case HF_CAL_BAD_CRC: return "CRC mismatch, the blob is corrupted (HF_CAL_BAD_CRC)";
    case HF_CAL_BAD_VALUE: return "values out of range or not monotonic (HF_CAL_BAD_VALUE)";
    default: return "unknown status";
    }
}

nb::bytes calibration_pack(nb::dict cal) {
    hf_flight_params_t tmp;
    std::memset(&tmp, 0, sizeof tmp);
    fill_struct(HF_STRUCT_PARAMS, &tmp, cal, true, "calibration", "cal.");
    hf_cal_status_t st = hf_calibration_validate(&tmp.cal);
    if (st != HF_CAL_OK) {
        throw nb::value_error(
            (std::string("calibration_pack: invalid calibration: ") + cal_status_text(st)).c_str());
    }
    std::vector<uint8_t> buf(hf_calibration_blob_size());
    size_t n = hf_calibration_pack(&tmp.cal, buf.data(), buf.size());
    if (n == 0) throw std::runtime_error("hf_calibration_pack failed");
    return nb::bytes(reinterpret_cast<const char *>(buf.data()), n);
}

nb::dict calibration_unpack(nb::bytes blob) {
    hf_flight_params_t tmp;
    std::memset(&tmp, 0, sizeof tmp);
    size_t len = blob.size();
    hf_cal_status_t st = hf_calibration_unpack(&tmp.cal, static_cast<const uint8_t *>(blob.data()), len);
    if (st != HF_CAL_OK) {
        std::string msg = std::string("calibration blob rejected: ") + cal_status_text(st);
        if (st == HF_CAL_BAD_LENGTH) {
            msg += ": expected " + std::to_string(hf_calibration_blob_size()) + " bytes, got " +
                   std::to_string(len);
        }
        throw nb::value_error(msg.c_str());
    }
    return struct_to_dict(HF_STRUCT_PARAMS, &tmp, "cal.");
}

nb::dict default_params(int stack) {
    if (stack != HF_STACK_PAPER && stack != HF_STACK_HOVERFLY) {
        throw nb::value_error(("unknown stack " + std::to_string(stack) +
                               " (0 = paper, 1 = hoverfly)")
                                  .c_str());
    }
    hf_flight_params_t p;
    std::memset(&p, 0, sizeof p);
    hf_flight_params_default(&p, static_cast<hf_stack_t>(stack));
    return struct_to_dict(HF_STRUCT_PARAMS, &p);
}

// One column of a run() matrix: element `index` of field `f`.
struct Column {
    const hf_field_t *f;
    size_t index;
};

std::vector<Column> columns(int id) {
    std::vector<Column> c;
    for (const hf_field_t &f : table(id))
        for (size_t i = 0; i < f.count; i++) c.push_back({&f, i});
    return c;
}

// Zero `*dst` and fill it from row `t` of a (N, cols.size()) matrix (the run() layout).
template <typename T>
void fill_from_row(T *dst, const std::vector<Column> &cols, const double *data, size_t t) {
    std::memset(dst, 0, sizeof *dst);
    const double *row = data + t * cols.size();
    for (size_t c = 0; c < cols.size(); c++) hf_field_set(dst, cols[c].f, cols[c].index, row[c]);
}

// Batch arrays go with the inputs row for row: one clear error when they do not.
static void require_same_rows(size_t n_inputs, size_t n_other, const char *other) {
    if (n_other != n_inputs) {
        throw nb::value_error(("inputs has " + std::to_string(n_inputs) + " rows but " + other + " has " +
                               std::to_string(n_other) + ": one row per tick in both")
                                  .c_str());
    }
}

// A 2-D float64 C-contiguous view of `obj` with `ncols` columns; clear errors otherwise.
nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>
as_matrix(nb::handle obj, size_t ncols, const char *what, const char *columns_fn, nb::object &keep) {
    try {
        keep = numpy().attr("ascontiguousarray")(obj, "dtype"_a = "float64");
    } catch (nb::python_error &e) {
        throw nb::value_error((std::string(what) + ": cannot convert to a float64 array: " + e.what()).c_str());
    }
    nb::tuple shape = nb::borrow<nb::tuple>(keep.attr("shape"));
    std::string shape_s = nb::str(shape).c_str();
    if (shape.size() != 2 || nb::cast<size_t>(shape[1]) != ncols) {
        throw nb::value_error((std::string(what) + " must have shape (N, " + std::to_string(ncols) +
                               ") — one column per element, in the order of " + columns_fn +
                               " — got shape " + shape_s)
                                  .c_str());
    }
    return nb::cast<nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>>(keep);
}

class Flight {
public:
    explicit Flight(const hf_flight_params_t &p) : params_(p) { init(); }

    void init() {
        std::memset(&flight_, 0, sizeof flight_);
        if (!hf_flight_init(&flight_, &params_)) {
            throw std::runtime_error(
                "hf_flight_init failed: the module layout is degenerate (allocate.module_x_m, "
                "allocate.module_y_m, allocate.yaw_arm_m give a singular allocation matrix)");
        }
    }

    void reset() {
        Lock lock(*this);
        init();
    }

    nb::dict step(nb::dict input, nb::object command) {
        hf_input_t in;
        hf_command_t cmd;
        hf_output_t out;
        std::memset(&in, 0, sizeof in);
        std::memset(&cmd, 0, sizeof cmd);
        std::memset(&out, 0, sizeof out);
        fill_struct(HF_STRUCT_INPUT, &in, input, false, "input");
        if (!command.is_none()) {
            if (!nb::isinstance<nb::dict>(command)) throw nb::type_error("command must be a dict or None");
            fill_struct(HF_STRUCT_COMMAND, &cmd, nb::borrow<nb::dict>(command), false, "command");
        }
        {
            Lock lock(*this);
            hf_flight_step(&flight_, &in, &cmd, &out);
        }
        return struct_to_dict(HF_STRUCT_OUTPUT, &out);
    }

    nb::object get(const std::string &name) {
        Lock lock(*this);
        if (const hf_field_t *f = hf_field_find(HF_STRUCT_STATE, name.c_str())) return field_value(&flight_, *f);
        if (const Derived *d = find_derived(name)) {
            double v[4];
            d->get(&flight_, v);
            nb::list l;
            for (size_t i = 0; i < d->count; i++) l.append(nb::float_(v[i]));
            return l;
        }
        if (name.rfind("params.", 0) == 0) {
            if (const hf_field_t *f = hf_field_find(HF_STRUCT_PARAMS, name.c_str() + 7))
                return field_value(&flight_.params, *f);
        }
        throw nb::key_error(("unknown state field '" + name + "' (see fields(STATE))").c_str());
    }

    nb::dict params() const { return struct_to_dict(HF_STRUCT_PARAMS, &params_); }

    // --- raw state (the flight recorder's snapshots: hf_flight_t bytes from the M4 build, whose
    // layout is the host's; firmware/ports/cortex-m4/layout.c checks that) ----------------------
    nb::bytes state_bytes() {
        Lock lock(*this);
        return nb::bytes(reinterpret_cast<const char *>(&flight_), sizeof flight_);
    }
    void load_state(nb::bytes b) {
        if (b.size() != sizeof flight_) {
            throw nb::value_error(("load_state: expected " + std::to_string(sizeof flight_) +
                                   " bytes (sizeof hf_flight_t), got " + std::to_string(b.size()))
                                      .c_str());
        }
        Lock lock(*this);
        std::memcpy(&flight_, b.data(), sizeof flight_);
    }

    nb::dict run(nb::handle inputs, nb::handle commands, std::vector<std::string> record) {
        const std::vector<Column> in_cols = columns(HF_STRUCT_INPUT);
        const std::vector<Column> cmd_cols = columns(HF_STRUCT_COMMAND);
        nb::object keep_in, keep_cmd;
        auto in_m = as_matrix(inputs, in_cols.size(), "inputs", "hoverfly.firmware.input_columns()", keep_in);
        auto cmd_m = as_matrix(commands, cmd_cols.size(), "commands", "hoverfly.firmware.command_columns()", keep_cmd);
        const size_t n = in_m.shape(0);
        require_same_rows(n, cmd_m.shape(0), "commands");

        // Signals to write per tick: every output field, then each recorded state field.
        struct Signal {
            const hf_field_t *f;
            bool from_state;
            double *data;
            const Derived *derived;  // instead of f: computed from the state
        };
        std::vector<Signal> signals;
        std::vector<std::pair<std::string, nb::object>> arrays;
        nb::object np = numpy();
        auto add = [&](const hf_field_t *f, bool from_state, const std::string &key) {
            nb::object shape = f->count == 1 ? nb::object(nb::make_tuple(n)) : nb::object(nb::make_tuple(n, size_t(f->count)));
            nb::object a = np.attr("empty")(shape, "dtype"_a = "float64");
            auto view = nb::cast<nb::ndarray<double, nb::c_contig, nb::device::cpu>>(a);
            signals.push_back({f, from_state, view.data(), nullptr});
            arrays.emplace_back(key, a);
        };
        std::unordered_set<std::string> out_names, seen;
        for (const hf_field_t &f : table(HF_STRUCT_OUTPUT)) {
            add(&f, false, f.name);
            out_names.insert(f.name);
        }
        for (const std::string &name : record) {
            if (!seen.insert(name).second) continue;
            const hf_field_t *f = hf_field_find(HF_STRUCT_STATE, name.c_str());
            if (!f) {
                if (const Derived *d = find_derived(name)) {
                    nb::object a = np.attr("empty")(nb::make_tuple(n, d->count), "dtype"_a = "float64");
                    auto view = nb::cast<nb::ndarray<double, nb::c_contig, nb::device::cpu>>(a);
                    signals.push_back({nullptr, true, view.data(), d});
                    arrays.emplace_back(name, a);
                    continue;
                }
            }
            if (!f) throw nb::key_error(("record: unknown state field '" + name + "' (see fields(STATE))").c_str());
            // "fault" is both an output and a state field: the state copy is "state.fault"
            add(f, true, out_names.count(name) ? "state." + name : name);
        }

        const double *in_data = in_m.data();
        const double *cmd_data = cmd_m.data();
        {
            nb::gil_scoped_release nogil;
            Lock lock(*this);  // inside the GIL release: never wait for the lock holding the GIL
            hf_input_t in;
            hf_command_t cmd;
            hf_output_t out;
            for (size_t t = 0; t < n; t++) {
                fill_from_row(&in, in_cols, in_data, t);
                fill_from_row(&cmd, cmd_cols, cmd_data, t);
                std::memset(&out, 0, sizeof out);
                hf_flight_step(&flight_, &in, &cmd, &out);
                for (const Signal &s : signals) {
                    if (s.derived) {
                        s.derived->get(&flight_, s.data + t * s.derived->count);
                        continue;
                    }
                    const void *base = s.from_state ? static_cast<const void *>(&flight_) : static_cast<const void *>(&out);
                    double *dst = s.data + t * s.f->count;
                    for (size_t i = 0; i < s.f->count; i++) dst[i] = hf_field_get(base, s.f, i);
                }
            }
        }
        nb::dict result;
        for (auto &kv : arrays) result[kv.first.c_str()] = kv.second;
        return result;
    }

private:
    // Guards the state against a second thread while run() has released the GIL.
    struct Lock {
        explicit Lock(Flight &f) : lock(f.mutex_, std::try_to_lock) {
            if (!lock.owns_lock()) throw std::runtime_error("this Flight is busy in run() on another thread");
        }
        std::unique_lock<std::mutex> lock;
    };

    hf_flight_params_t params_;
    hf_flight_t flight_;
    std::mutex mutex_;
};

hf_flight_params_t params_from_dict(nb::dict d) {
    hf_flight_params_t p;
    std::memset(&p, 0, sizeof p);
    fill_struct(HF_STRUCT_PARAMS, &p, d, true, "parameter");
    return p;
}

// hf_q_to_euler on every row of an (N, 4) array (w, x, y, z; rounded to float32 as the state holds
// them) -> (N, 3) roll, pitch, yaw.
nb::object q_to_euler(nb::handle q) {
    nb::object keep;
    auto m = as_matrix(q, 4, "q", "(w, x, y, z)", keep);
    const size_t n = m.shape(0);
    nb::object a = numpy().attr("empty")(nb::make_tuple(n, size_t(3)), "dtype"_a = "float64");
    auto out = nb::cast<nb::ndarray<double, nb::c_contig, nb::device::cpu>>(a);
    const double *src = m.data();
    double *dst = out.data();
    for (size_t t = 0; t < n; t++) {
        hf_quat_t qq = {(float)src[4 * t], (float)src[4 * t + 1], (float)src[4 * t + 2], (float)src[4 * t + 3]};
        float r, p, y;
        hf_q_to_euler(qq, &r, &p, &y);
        dst[3 * t] = r;
        dst[3 * t + 1] = p;
        dst[3 * t + 2] = y;
    }
    return a;
}

// hf_recorder_config_t from a dict (missing keys: hf_recorder_config_default's values).
hf_recorder_config_t recorder_config(nb::handle cfg) {
    hf_recorder_config_t c;
    hf_recorder_config_default(&c);
    if (cfg.is_none()) return c;
    if (!nb::isinstance<nb::dict>(cfg)) throw nb::type_error("config must be a dict or None");
    for (auto [k, v] : nb::borrow<nb::dict>(cfg)) {
        std::string key = key_of(k, "config");
        auto as_u = [&](uint32_t max) {
            double x = nb::cast<double>(v);
            if (!(x >= 0.0 && x <= (double)max) || x != (double)(uint32_t)x)
                throw nb::value_error(("recorder config '" + key + "': expected an integer in [0, " +
                                       std::to_string(max) + "]").c_str());
            return (uint32_t)x;
        };
        if (key == "gyro_lsb_rads") c.gyro_lsb_rads = nb::cast<float>(v);
        else if (key == "acc_lsb_ms2") c.acc_lsb_ms2 = nb::cast<float>(v);
        else if (key == "tof_lsb_m") c.tof_lsb_m = nb::cast<float>(v);
        else if (key == "tick_us") c.tick_us = as_u(0xFFFFFFFFu);
        else if (key == "block_bytes") c.block_bytes = (uint16_t)as_u(0xFFFFu);
        else if (key == "block_ticks") c.block_ticks = (uint16_t)as_u(0xFFFFu);
        else if (key == "season") c.season = (uint16_t)as_u(0xFFFFu);
        else if (key == "snapshot_every") c.snapshot_every = (uint16_t)as_u(0xFFFFu);
        else if (key == "snapshot_chunk") c.snapshot_chunk = (uint16_t)as_u(0xFFFFu);
        else if (key == "digest") c.digest = nb::cast<bool>(v);
        else
            throw nb::value_error(("unknown recorder config key '" + key +
                                   "' (gyro_lsb_rads, acc_lsb_ms2, tof_lsb_m, tick_us, block_bytes, block_ticks, "
                                   "season, snapshot_every, snapshot_chunk, digest)")
                                      .c_str());
    }
    return c;
}

nb::dict recorder_config_default() {
    hf_recorder_config_t c;
    hf_recorder_config_default(&c);
    nb::dict d;
    d["gyro_lsb_rads"] = c.gyro_lsb_rads;
    d["acc_lsb_ms2"] = c.acc_lsb_ms2;
    d["tof_lsb_m"] = c.tof_lsb_m;
    d["tick_us"] = c.tick_us;
    d["block_bytes"] = c.block_bytes;
    d["block_ticks"] = c.block_ticks;
    d["season"] = c.season;
    d["snapshot_every"] = c.snapshot_every;
    d["snapshot_chunk"] = c.snapshot_chunk;
    d["digest"] = c.digest;
    return d;
}

// The flight recorder on a stream, as on the board: hf_flight_init, then per tick hf_flight_step
// and hf_recorder_log_tick on `bytes` of recorder memory (the ring keeps the newest blocks),
// hf_recorder_finish and hf_recorder_dump. Returns the dump (what `hoverfly replay` reads).
// start_event: the value of an HF_EVENT_START logged with the first tick, as the ports do (None:
// no event).
nb::bytes record_stream(nb::dict params, nb::handle inputs, nb::handle commands, size_t bytes, nb::handle config,
                        nb::handle start_event) {
    const bool has_start = !start_event.is_none();
    const uint32_t start_value = has_start ? nb::cast<uint32_t>(start_event) : 0u;
    hf_flight_params_t p = params_from_dict(params);
    hf_recorder_config_t cfg = recorder_config(config);
    const std::vector<Column> in_cols = columns(HF_STRUCT_INPUT);
    const std::vector<Column> cmd_cols = columns(HF_STRUCT_COMMAND);
    nb::object keep_in, keep_cmd;
    auto in_m = as_matrix(inputs, in_cols.size(), "inputs", "hoverfly.firmware.input_columns()", keep_in);
    auto cmd_m = as_matrix(commands, cmd_cols.size(), "commands", "hoverfly.firmware.command_columns()", keep_cmd);
    const size_t n = in_m.shape(0);
    require_same_rows(n, cmd_m.shape(0), "commands");
    std::vector<uint8_t> dump;
    std::string error;
    {
        nb::gil_scoped_release nogil;
        std::unique_ptr<hf_flight_t> flight(new hf_flight_t);
        std::unique_ptr<hf_recorder_t> rec(new hf_recorder_t);
        std::memset(flight.get(), 0, sizeof(hf_flight_t));
        std::vector<uint32_t> mem((bytes + 3) / 4);
        if (!hf_flight_init(flight.get(), &p)) {
            error = "hf_flight_init failed: degenerate module layout (allocate.*)";
        } else if (!hf_recorder_init(rec.get(), mem.data(), mem.size() * 4, &cfg, flight.get())) {
            error = "hf_recorder_init failed: " + std::to_string(bytes) + " bytes is less than the " +
                    std::to_string(hf_recorder_min_bytes(&cfg)) + " this configuration needs, or the configuration "
                    "is invalid (block_bytes 64.." + std::to_string(HF_REC_BLOCK_BYTES_MAX) +
                    ", block_ticks > 0, season <= 32, snapshot_chunk a multiple of 4)";
        } else {
            if (has_start) hf_recorder_event(rec.get(), HF_EVENT_START, start_value);
            const double *in_data = in_m.data(), *cmd_data = cmd_m.data();
            hf_input_t in;
            hf_command_t cmd;
            hf_output_t out;
            for (size_t t = 0; t < n; t++) {
                fill_from_row(&in, in_cols, in_data, t);
                fill_from_row(&cmd, cmd_cols, cmd_data, t);
                std::memset(&out, 0, sizeof out);
                hf_flight_step(flight.get(), &in, &cmd, &out);
                hf_recorder_log_tick(rec.get(), &in, &cmd, &out);
            }
            hf_recorder_finish(rec.get());
            hf_recorder_dump(rec.get(), [](void *ctx, const uint8_t *data, size_t len) {
                auto *v = static_cast<std::vector<uint8_t> *>(ctx);
                v->insert(v->end(), data, data + len);
            }, &dump);
        }
    }
    if (!error.empty()) throw nb::value_error(error.c_str());
    return nb::bytes(reinterpret_cast<const char *>(dump.data()), dump.size());
}

// ---- the estimators alone, on another vehicle's log (hoverfly.analysis.estimators) -----------
// The altitude and lateral filters and their measurement models, exactly the in-air branch of
// hf_flight_step (flight.c), driven by an attitude, a body rate and process inputs that come
// from outside instead of from the flight software's own attitude filter and controller:
//   inputs: hf_input_t columns (input_columns()); gyro_rads is taken as the bias-corrected body
//           rate (pushed into the gyro history for flow derotation when imu_new), acc_ms2 unused;
//   aux:    (N, 8) per tick: q_w, q_x, q_y, q_z (body-to-world attitude), the altitude filter's
//           process input (vertical acceleration, gravity removed, m/s^2), the lateral one
//           (world x, y acceleration, m/s^2), and on_ground (1: flight.c's ground branch, the
//           altitude filter reset to each ToF reading at rest, the lateral velocity to 0).
// The altitude filter starts (hf_altitude_reset) at the first accepted ToF height; the lateral
// filter at rest at the origin. Returns {recorded state field: (N,) or (N, k) array}.
nb::dict run_estimators(nb::dict params, nb::handle inputs, nb::handle aux, std::vector<std::string> record) {
    hf_flight_params_t p = params_from_dict(params);
    const std::vector<Column> in_cols = columns(HF_STRUCT_INPUT);
    nb::object keep_in, keep_aux;
    auto in_m = as_matrix(inputs, in_cols.size(), "inputs", "hoverfly.firmware.input_columns()", keep_in);
    auto aux_m = as_matrix(aux, 8, "aux", "q_w, q_x, q_y, q_z, acc_up, acc_x, acc_y, on_ground", keep_aux);
    const size_t n = in_m.shape(0);
    require_same_rows(n, aux_m.shape(0), "aux");
    struct Signal {
        const hf_field_t *f;
        double *data;
    };
    std::vector<Signal> signals;
    nb::dict result;
    nb::object np = numpy();
    std::unordered_set<std::string> seen;
    for (const std::string &name : record) {
        if (!seen.insert(name).second) continue;
        const hf_field_t *f = hf_field_find(HF_STRUCT_STATE, name.c_str());
        if (!f) throw nb::key_error(("record: unknown state field '" + name + "' (see fields(STATE))").c_str());
        nb::object shape = f->count == 1 ? nb::object(nb::make_tuple(n)) : nb::object(nb::make_tuple(n, size_t(f->count)));
        nb::object a = np.attr("empty")(shape, "dtype"_a = "float64");
        signals.push_back({f, nb::cast<nb::ndarray<double, nb::c_contig, nb::device::cpu>>(a).data()});
        result[name.c_str()] = a;
    }
    std::unique_ptr<hf_flight_t> fl(new hf_flight_t);
    std::memset(fl.get(), 0, sizeof *fl);
    hf_flight_init(fl.get(), &p);  // (a degenerate allocation does not concern the estimators)
    const double *in_data = in_m.data();
    const double *aux_data = aux_m.data();
    {
        nb::gil_scoped_release nogil;
        hf_flight_t &f = *fl;
        hf_input_t in;
        bool has_t = false, has_imu = false, alt_started = false;
        uint32_t last_t = 0, last_imu = 0;
        for (size_t t = 0; t < n; t++) {
            fill_from_row(&in, in_cols, in_data, t);
            const double *ax = aux_data + t * 8;
            const bool on_ground = ax[7] > 0.5;
            hf_quat_t q = {float(ax[0]), float(ax[1]), float(ax[2]), float(ax[3])};
            float dt = has_t ? float(int32_t(in.t_us - last_t)) * 1e-6f : 0.0f;
            dt = hf_clampf(dt, 0.0f, p.safety.max_dt_s);
            last_t = in.t_us;
            has_t = true;
            f.dt_s = dt;
            f.time_s += dt;
            f.ticks++;
            f.att.q = q;
            if (in.imu_new) {
                f.att.rate_rads = hf_v3(in.gyro_rads[0], in.gyro_rads[1], in.gyro_rads[2]);
                float imu_dt = has_imu ? float(int32_t(in.imu_t_us - last_imu)) * 1e-6f : 0.0f;
                hf_gyro_history_push(&f.gyro_hist, in.imu_t_us, hf_clampf(imu_dt, 0.0f, p.attitude.max_dt_s),
                                     f.att.rate_rads);
                last_imu = in.imu_t_us;
                has_imu = true;
            }
            f.q_thrust = q;
            // altitude (flight.c: on the ground, track the reading; in the air, predict and update)
            if (alt_started && !on_ground) hf_altitude_predict(&f.alt, dt, float(ax[4]));
            if (in.tof_new) {
                f.tof_meas = hf_tof_measure(&p.tof, &f.tof_trig, in.tof_distance_m, p.cal.tof_offset_m, in.tof_reliability, q);
                if (on_ground || !alt_started) {
                    if (f.tof_meas.status == HF_TOF_OK) {
                        hf_altitude_reset(&f.alt, f.tof_meas.z_m);
                        alt_started = true;
                    }
                } else {
                    float lag = float(int32_t(in.t_us - in.tof_t_us)) * 1e-6f;
                    hf_altitude_update(&f.alt, &f.tof_meas, lag);
                }
            }
            if (on_ground) f.alt.zdot_ms = 0.0f;
            // lateral (flight.c: on the ground at rest, position kept; in the air, predict)
            if (t == 0) hf_lateral_reset(&f.lat, 0.0f, 0.0f);
            if (on_ground)
                hf_lateral_reset(&f.lat, f.lat.pos_m[0], f.lat.pos_m[1]);
            else
                hf_lateral_predict(&f.lat, dt, float(ax[5]), float(ax[6]));
            if (in.flow_new) {
                if (f.has_last_flow && alt_started && !on_ground) {
                    uint32_t lat_us = uint32_t(hf_clampf(p.flow.latency_s, 0.0f, 0.05f) * 1e6f + 0.5f);
                    float window = float(int32_t(in.flow_t_us - f.last_flow_t_us)) * 1e-6f;
                    hf_vec3_t w_int = hf_gyro_history_integrate(&f.gyro_hist, f.last_flow_t_us - lat_us, in.flow_t_us - lat_us);
                    f.flow_meas = hf_flow_measure(&p.flow, &f.flow_trig, &p.cal, in.flow_dx, in.flow_dy, in.flow_squal, window, w_int,
                                                  f.att.rate_rads, f.alt.z_m, q);
                    hf_lateral_propagate(&f.lat); /* the lazy covariance (lateral.cov_lazy), as flight.c */
                    hf_lateral_update(&f.lat, &f.flow_meas, q, f.alt.zdot_ms);
                }
                f.last_flow_t_us = in.flow_t_us;
                f.has_last_flow = true;
            }
            if (!on_ground) hf_lateral_integrate(&f.lat, dt);
            f.nav.pos_m[0] = f.lat.pos_m[0];
            f.nav.pos_m[1] = f.lat.pos_m[1];
            f.nav.pos_m[2] = f.alt.z_m;
            f.nav.vel_ms[0] = f.lat.v_ms[0];
            f.nav.vel_ms[1] = f.lat.v_ms[1];
            f.nav.vel_ms[2] = f.alt.zdot_ms;
            for (const Signal &s : signals) {
                double *dst = s.data + t * s.f->count;
                for (size_t i = 0; i < s.f->count; i++) dst[i] = hf_field_get(&f, s.f, i);
            }
        }
    }
    return result;
}

}  // namespace

NB_MODULE(_core, m) {
    m.doc() = "hoverfly flight software (C11 float32), bound through its field tables";

    // The C++ view of the structs must be the C one (same compiler ABI; checked, not assumed).
    if (hf_struct_size(HF_STRUCT_PARAMS) != sizeof(hf_flight_params_t) ||
        hf_struct_size(HF_STRUCT_INPUT) != sizeof(hf_input_t) ||
        hf_struct_size(HF_STRUCT_COMMAND) != sizeof(hf_command_t) ||
        hf_struct_size(HF_STRUCT_OUTPUT) != sizeof(hf_output_t) ||
        hf_struct_size(HF_STRUCT_STATE) != sizeof(hf_flight_t)) {
        throw nb::import_error("hoverfly._core: struct sizes differ between C and C++");
    }

    m.attr("PARAMS") = int(HF_STRUCT_PARAMS);
    m.attr("INPUT") = int(HF_STRUCT_INPUT);
    m.attr("COMMAND") = int(HF_STRUCT_COMMAND);
    m.attr("OUTPUT") = int(HF_STRUCT_OUTPUT);
    m.attr("STATE") = int(HF_STRUCT_STATE);
    m.attr("STACK_PAPER") = int(HF_STACK_PAPER);
    m.attr("STACK_HOVERFLY") = int(HF_STACK_HOVERFLY);

    m.def(
        "fields",
        [](int id) {
            std::vector<std::tuple<std::string, std::string, int>> out;
            for (const hf_field_t &f : table(id)) out.emplace_back(f.name, type_name(f.type), int(f.count));
            return out;
        },
        "struct_id"_a, "The table of one struct: [(name, type_name, count)] in declaration order.");
    m.def(
        "struct_size", [](int id) { table(id); return hf_struct_size(static_cast<hf_struct_id_t>(id)); },
        "struct_id"_a, "sizeof the struct, in bytes.");
    m.def("default_params", &default_params, "stack"_a,
          "hf_flight_params_default(stack) as {name: float | list[float]} (0 = paper, 1 = hoverfly).");
    m.def("calibration_pack", &calibration_pack, "cal"_a,
          "Validate and serialize a calibration ({name without 'cal.': value}, every key) to a blob.");
    m.def("calibration_unpack", &calibration_unpack, "blob"_a,
          "Parse and validate a calibration blob; ValueError naming the status on any error.");
    m.def("calibration_blob_size", [] { return hf_calibration_blob_size(); });
    m.def("run_estimators", &run_estimators, "params"_a, "inputs"_a, "aux"_a, "record"_a = std::vector<std::string>(),
          "The altitude and lateral filters alone (flight.c's in-air branch) over N ticks, with the "
          "attitude, body rate and process inputs given (hoverfly.analysis.estimators).");
    m.def("q_to_euler", &q_to_euler, "q"_a,
          "hf_q_to_euler on each row of an (N, 4) array of w-first quaternions (as float32) -> (N, 3) "
          "roll, pitch, yaw: the bits the flight software computes.");
    m.def("recorder_config_default", &recorder_config_default, "hf_recorder_config_default as a dict.");
    m.def("record_stream", &record_stream, "params"_a, "inputs"_a, "commands"_a, "bytes"_a = size_t(200 * 1024),
          "config"_a = nb::none(), "start_event"_a = nb::none(),
          "The flight software and its flight recorder on a stream, as on the board: inputs (N, n_in) and "
          "commands (N, n_cmd) matrices, `bytes` of recorder memory, a recorder config dict (missing keys: "
          "recorder_config_default()), optionally an HF_EVENT_START value logged with the first tick -> the "
          "recorder dump (hf_recorder_dump), for hoverfly replay.");

    nb::class_<Flight>(m, "Flight")
        .def("__init__",
             [](Flight *self, nb::dict params) {
                 hf_flight_params_t p = params_from_dict(params);  // may raise before construction
                 new (self) Flight(p);
             },
             "params"_a, "A flight software instance from a COMPLETE parameter dict (see default_params).")
        .def("step", &Flight::step, "input"_a, "command"_a = nb::none(),
             "One tick: input/command dicts (missing keys are 0) -> output dict.")
        .def("get", &Flight::get, "name"_a,
             "A state field by name (fields(STATE), or the derived 'euler_rad'); 'params.<name>' reads the parameters.")
        .def("run", &Flight::run, "inputs"_a, "commands"_a, "record"_a = std::vector<std::string>(),
             "N ticks in C++ without the GIL: inputs (N, n_in) and commands (N, n_cmd) float64 matrices "
             "-> {output field or recorded state field: (N,) or (N, count) float64 array}.")
        .def("reset", &Flight::reset, "Re-initialise with the same parameters.")
        .def("state_bytes", &Flight::state_bytes, "The whole hf_flight_t as bytes (recorder snapshots).")
        .def("load_state", &Flight::load_state, "state"_a,
             "Replace the whole hf_flight_t with these bytes (a recorder snapshot); run() continues from it.")
        .def_prop_ro("params", &Flight::params, "The parameters, as a dict.");
}
