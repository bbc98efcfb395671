// Scripted device: timed key poses from a text file, linearly interpolated,
// one sample per read() at t = n·period (n = number of reads so far), so a
// script gives the same input stream on every run (determinism, CI).
//
// File format (one key pose per line; '#' starts a comment; blank lines and
// ',' as separators are allowed):
//
//   coaxial:  t_s  insertion_mm  rotation_deg  [buttons]
//   stylus:   t_s  x_mm  y_mm  z_mm  [buttons]
//
// Times in seconds, strictly increasing, the first >= 0. Millimetres and
// degrees are converted to metres and radians once, at load. Before the first
// key the first pose is held, after the last the last pose is held (the
// device then reports kDeviceEnded). Buttons (a non-negative integer bit set)
// are not interpolated: the value of the key at or before t applies.
// Errors: endo::InputError("<file>:<line>: <field>", found, expected).
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "haptics/device.h"

namespace endo::haptics {

struct ScriptKey {
  double t_s = 0.0;
  DeviceInput pose;  // SI
};

struct Script {
  DeviceKind kind = DeviceKind::Coaxial2Dof;
  std::vector<ScriptKey> keys;
  double duration_s() const noexcept { return keys.empty() ? 0.0 : keys.back().t_s; }
};

// `source` names the text in error messages (the file name).
Script parse_script(std::string_view text, DeviceKind kind, const std::string& source);
Script load_script(const std::string& path, DeviceKind kind);

// The interpolated pose at time t (s). `hint` (optional) is the index of a key
// at or before t from a previous call, for O(1) sequential evaluation.
DeviceInput sample_script(const Script& script, double t_s, std::size_t* hint = nullptr) noexcept;

class ScriptedDevice final : public Device {
 public:
  ScriptedDevice(Script script, double period_s, DeviceSpec spec);
  ScriptedDevice(Script script, double period_s);  // coaxial_device_spec() or a generic stylus spec

  const DeviceSpec& spec() const noexcept override { return spec_; }
  void open() override;
  void close() noexcept override { open_ = false; }
  void calibrate() override;  // restarts the script at t = 0
  bool read(DeviceInput& input) noexcept override;
  void write(const DeviceForce& force) noexcept override;
  void enable_forces(bool enabled) noexcept override { forces_enabled_ = enabled; }
  DeviceStatus status() const noexcept override;

  // What the device was last told to render (zero while forces are disabled).
  const DeviceForce& last_force() const noexcept { return last_force_; }
  std::uint64_t writes() const noexcept { return writes_; }

 private:
  Script script_;
  double period_s_;
  DeviceSpec spec_;
  bool open_ = false;
  bool forces_enabled_ = false;
  std::uint64_t reads_ = 0;
  std::uint64_t writes_ = 0;
  std::size_t hint_ = 0;
  bool ended_ = false;
  DeviceForce last_force_;
};

}  // namespace endo::haptics
