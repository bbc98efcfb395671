#include "haptics/scripted_device.h"

#include <algorithm>
#include <numbers>

#include "engine/file_util.h"
#include "haptics/text_fields.h"

namespace endo::haptics {

namespace {
constexpr double kMm = 1e-3;
constexpr double kDeg = std::numbers::pi / 180.0;

DeviceSpec generic_stylus_spec() {
  DeviceSpec s;
  s.name = "virtual stylus 3-DOF";
  s.kind = DeviceKind::Stylus3Dof;
  s.max_force_n = 3.3;  // the smallest of VERIFICATION.md G's devices (Phantom Touch)
  s.max_stiffness_n_per_m = 400.0;
  s.sensed = kDofX | kDofY | kDofZ | kDofButtons;
  s.actuated = kDofX | kDofY | kDofZ;
  return s;
}
}  // namespace

Script parse_script(std::string_view text, DeviceKind kind, const std::string& source) {
  Script script;
  script.kind = kind;
  const std::size_t n_pose = kind == DeviceKind::Coaxial2Dof ? 2 : 3;
  const char* layout = kind == DeviceKind::Coaxial2Dof ? "'t_s insertion_mm rotation_deg [buttons]'"
                                                       : "'t_s x_mm y_mm z_mm [buttons]'";
  detail::for_each_line(text, [&](std::size_t line_no, std::string_view line) {
    const auto tok = detail::split_tokens(line);
    if (tok.empty()) return;
    const std::string where = detail::where_line(source, line_no);
    if (tok.size() != 1 + n_pose && tok.size() != 2 + n_pose) {
      throw InputError(where, std::to_string(tok.size()) + " fields", std::string("a key pose ") + layout);
    }
    ScriptKey key;
    key.t_s = detail::parse_double(tok[0], where, "t_s");
    if (key.t_s < 0.0) throw InputError(where + ": t_s", std::string(tok[0]), "a time >= 0");
    if (!script.keys.empty() && !(key.t_s > script.keys.back().t_s)) {
      throw InputError(where + ": t_s", std::string(tok[0]),
                       "a time after the previous key's " + std::to_string(script.keys.back().t_s) + " s");
    }
    if (kind == DeviceKind::Coaxial2Dof) {
      key.pose.insertion_m = detail::parse_double(tok[1], where, "insertion_mm") * kMm;
      key.pose.rotation_rad = detail::parse_double(tok[2], where, "rotation_deg") * kDeg;
    } else {
      key.pose.position_m[0] = detail::parse_double(tok[1], where, "x_mm") * kMm;
      key.pose.position_m[1] = detail::parse_double(tok[2], where, "y_mm") * kMm;
      key.pose.position_m[2] = detail::parse_double(tok[3], where, "z_mm") * kMm;
    }
    if (tok.size() == 2 + n_pose) {
      const auto b = detail::parse_uint(tok[1 + n_pose], where, "buttons");
      if (b > 0xffffffffu) throw InputError(where + ": buttons", std::string(tok[1 + n_pose]), "a 32-bit bit set");
      key.pose.buttons = static_cast<std::uint32_t>(b);
    }
    script.keys.push_back(key);
  });
  if (script.keys.empty()) throw InputError(source, "no key poses", std::string("at least one line ") + layout);
  return script;
}

Script load_script(const std::string& path, DeviceKind kind) { return parse_script(read_file(path), kind, path); }

DeviceInput sample_script(const Script& script, double t_s, std::size_t* hint) noexcept {
  const auto& k = script.keys;
  if (k.empty()) return {};
  if (t_s <= k.front().t_s) {
    if (hint) *hint = 0;
    return k.front().pose;
  }
  if (t_s >= k.back().t_s) {
    if (hint) *hint = k.size() - 1;
    return k.back().pose;
  }
  // i: last key with t <= t_s.
  std::size_t i = 0;
  if (hint && *hint < k.size() && k[*hint].t_s <= t_s) {
    i = *hint;
    while (i + 1 < k.size() && k[i + 1].t_s <= t_s) ++i;
  } else {
    const auto it = std::upper_bound(k.begin(), k.end(), t_s, [](double t, const ScriptKey& key) { return t < key.t_s; });
    i = static_cast<std::size_t>(it - k.begin()) - 1;
  }
  if (hint) *hint = i;
  const ScriptKey& a = k[i];
  const ScriptKey& b = k[i + 1];
  const double s = (t_s - a.t_s) / (b.t_s - a.t_s);  // linear interpolation
  DeviceInput out = a.pose;
  out.insertion_m = a.pose.insertion_m + s * (b.pose.insertion_m - a.pose.insertion_m);
  out.rotation_rad = a.pose.rotation_rad + s * (b.pose.rotation_rad - a.pose.rotation_rad);
  for (int j = 0; j < 3; ++j) {
    out.position_m[j] = a.pose.position_m[j] + s * (b.pose.position_m[j] - a.pose.position_m[j]);
  }
  return out;
}

ScriptedDevice::ScriptedDevice(Script script, double period_s, DeviceSpec spec)
    : script_(std::move(script)), period_s_(period_s), spec_(std::move(spec)) {
  if (!(period_s_ > 0.0)) throw InputError("ScriptedDevice: period_s", std::to_string(period_s_), "a period > 0");
  if (spec_.kind != script_.kind) {
    throw InputError("ScriptedDevice: spec '" + spec_.name + "'", "a device of another kind than the script",
                     "the script's device kind");
  }
  spec_.native_units = "script file: mm, degrees (converted at load)";
}

ScriptedDevice::ScriptedDevice(Script script, double period_s)
    : ScriptedDevice(script, period_s,
                     script.kind == DeviceKind::Coaxial2Dof ? coaxial_device_spec() : generic_stylus_spec()) {}

void ScriptedDevice::open() { open_ = true; }

void ScriptedDevice::calibrate() {
  reads_ = 0;
  hint_ = 0;
  ended_ = false;
}

bool ScriptedDevice::read(DeviceInput& input) noexcept {
  if (!open_) return false;
  const double t = static_cast<double>(reads_) * period_s_;
  input = sample_script(script_, t, &hint_);
  input.sequence = reads_;
  ended_ = t > script_.duration_s();
  ++reads_;
  return true;
}

void ScriptedDevice::write(const DeviceForce& force) noexcept {
  last_force_ = forces_enabled_ ? force : DeviceForce{};
  ++writes_;
}

DeviceStatus ScriptedDevice::status() const noexcept {
  DeviceStatus s;
  if (!open_) s.faults |= kDeviceNotOpen;
  if (ended_) s.faults |= kDeviceEnded;
  s.samples = reads_;
  return s;
}

}  // namespace endo::haptics
