// Replay device: a recorded input stream played back sample-exact, one
// recorded sample per read(), so a recorded session re-runs bit-identically.
//
// Recording file (text, exact: every double is written in its shortest
// round-trip form, std::to_chars, and read back with std::from_chars):
//
//   endotrainer-device-recording 1 coaxial        # or: stylus
//   # step insertion_m rotation_rad x_m y_m z_m buttons
//   0 0 0 0 0 0 0
//   1 1.0000000000000001e-05 0 0 0 0 0
//   ...
//
// SI units. Steps are consecutive from 0 (a gap is an InputError: a replay
// must not silently shift samples). After the last sample the last one is
// held, read() returns false (no fresh sample: force safety's stale-input
// watchdog then zeroes the force) and the device reports kDeviceEnded.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "haptics/device.h"

namespace endo::haptics {

struct Recording {
  DeviceKind kind = DeviceKind::Coaxial2Dof;
  std::vector<DeviceInput> samples;  // sample i is step i; `sequence` = i
};

std::string format_recording(const Recording& recording);
Recording parse_recording(std::string_view text, const std::string& source);
// Atomic write (temp file + rename, engine/file_util.h).
void write_recording(const std::string& path, const Recording& recording);
Recording read_recording(const std::string& path);

class ReplayDevice final : public Device {
 public:
  ReplayDevice(Recording recording, DeviceSpec spec);
  explicit ReplayDevice(Recording recording);

  const DeviceSpec& spec() const noexcept override { return spec_; }
  void open() override { open_ = true; }
  void close() noexcept override { open_ = false; }
  void calibrate() override { next_ = 0; }  // rewinds
  bool read(DeviceInput& input) noexcept override;
  void write(const DeviceForce& force) noexcept override { last_force_ = forces_enabled_ ? force : DeviceForce{}; }
  void enable_forces(bool enabled) noexcept override { forces_enabled_ = enabled; }
  DeviceStatus status() const noexcept override;
  const DeviceForce& last_force() const noexcept { return last_force_; }

 private:
  Recording recording_;
  DeviceSpec spec_;
  bool open_ = false;
  bool forces_enabled_ = false;
  std::size_t next_ = 0;
  DeviceForce last_force_;
};

}  // namespace endo::haptics
