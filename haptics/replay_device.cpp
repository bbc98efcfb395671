#include "haptics/replay_device.h"

#include <charconv>

#include "engine/file_util.h"
#include "haptics/text_fields.h"

namespace endo::haptics {

namespace {
constexpr std::string_view kMagic = "endotrainer-device-recording";

void append_double(std::string& out, double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);  // shortest round-trip form
  out.append(buf, r.ptr);
}
}  // namespace

std::string format_recording(const Recording& recording) {
  std::string out;
  out.reserve(64 + recording.samples.size() * 64);
  out += kMagic;
  out += recording.kind == DeviceKind::Coaxial2Dof ? " 1 coaxial\n" : " 1 stylus\n";
  out += "# step insertion_m rotation_rad x_m y_m z_m buttons\n";
  for (std::size_t i = 0; i < recording.samples.size(); ++i) {
    const DeviceInput& s = recording.samples[i];
    out += std::to_string(i);
    for (double v : {s.insertion_m, s.rotation_rad, s.position_m[0], s.position_m[1], s.position_m[2]}) {
      out += ' ';
      append_double(out, v);
    }
    out += ' ';
    out += std::to_string(s.buttons);
    out += '\n';
  }
  return out;
}

Recording parse_recording(std::string_view text, const std::string& source) {
  Recording rec;
  bool header = false;
  detail::for_each_line(text, [&](std::size_t line_no, std::string_view line) {
    const auto tok = detail::split_tokens(line);
    if (tok.empty()) return;
    const std::string where = detail::where_line(source, line_no);
    if (!header) {
      if (tok.size() != 3 || tok[0] != kMagic || tok[1] != "1" || (tok[2] != "coaxial" && tok[2] != "stylus")) {
        throw InputError(where, "'" + std::string(line) + "'",
                         "the header 'endotrainer-device-recording 1 coaxial|stylus'");
      }
      rec.kind = tok[2] == "coaxial" ? DeviceKind::Coaxial2Dof : DeviceKind::Stylus3Dof;
      header = true;
      return;
    }
    if (tok.size() != 7) {
      throw InputError(where, std::to_string(tok.size()) + " fields",
                       "7 fields 'step insertion_m rotation_rad x_m y_m z_m buttons'");
    }
    const auto step = detail::parse_uint(tok[0], where, "step");
    if (step != rec.samples.size()) {
      throw InputError(where + ": step", std::string(tok[0]), "step " + std::to_string(rec.samples.size()) +
                                                                  " (consecutive from 0)");
    }
    DeviceInput s;
    s.insertion_m = detail::parse_double(tok[1], where, "insertion_m");
    s.rotation_rad = detail::parse_double(tok[2], where, "rotation_rad");
    s.position_m[0] = detail::parse_double(tok[3], where, "x_m");
    s.position_m[1] = detail::parse_double(tok[4], where, "y_m");
    s.position_m[2] = detail::parse_double(tok[5], where, "z_m");
    const auto b = detail::parse_uint(tok[6], where, "buttons");
    if (b > 0xffffffffu) throw InputError(where + ": buttons", std::string(tok[6]), "a 32-bit bit set");
    s.buttons = static_cast<std::uint32_t>(b);
    s.sequence = step;
    rec.samples.push_back(s);
  });
  if (!header) throw InputError(source, "no header", "'endotrainer-device-recording 1 coaxial|stylus'");
  if (rec.samples.empty()) throw InputError(source, "no samples", "at least one recorded step");
  return rec;
}

void write_recording(const std::string& path, const Recording& recording) {
  write_file_atomic(path, format_recording(recording));
}

Recording read_recording(const std::string& path) { return parse_recording(read_file(path), path); }

ReplayDevice::ReplayDevice(Recording recording, DeviceSpec spec) : recording_(std::move(recording)), spec_(std::move(spec)) {
  if (recording_.samples.empty()) throw InputError("ReplayDevice", "an empty recording", "at least one sample");
  if (spec_.kind != recording_.kind) {
    throw InputError("ReplayDevice: spec '" + spec_.name + "'", "a device of another kind than the recording",
                     "the recording's device kind");
  }
}

ReplayDevice::ReplayDevice(Recording recording) : ReplayDevice(recording, [&] {
  DeviceSpec s = coaxial_device_spec();
  if (recording.kind == DeviceKind::Stylus3Dof) {
    s = phantom_touch_spec();
    s.name = "replayed stylus";
    s.native_units = "SI (m, rad, N, N·m)";
  } else {
    s.name = "replayed coaxial";
  }
  return s;
}()) {}

bool ReplayDevice::read(DeviceInput& input) noexcept {
  if (!open_) return false;
  const std::size_t i = next_ < recording_.samples.size() ? next_ : recording_.samples.size() - 1;
  input = recording_.samples[i];
  const bool fresh = next_ < recording_.samples.size();
  if (fresh) ++next_;
  return fresh;
}

DeviceStatus ReplayDevice::status() const noexcept {
  DeviceStatus s;
  if (!open_) s.faults |= kDeviceNotOpen;
  if (next_ >= recording_.samples.size()) s.faults |= kDeviceEnded;
  s.samples = next_;
  return s;
}

}  // namespace endo::haptics
