// Force safety between the step and the device (DESIGN.md "One haptic step"
// item 5; REFERENCES.md "Haptic devices", safety conventions):
//
//   1. clamp to min(device continuous max, scenario limit) — force magnitude
//      (axial force, or the norm of a stylus force vector, direction kept) and
//      axial torque; components the device does not actuate are zeroed;
//   2. ramp-in on engage: the clamp rises linearly 0 -> full over ramp_in_s
//      (CHAI3D's "force rise"), so engaging never jerks the hand;
//   3. slew-rate limit: per step the output changes by at most slew·T
//      (vector: the norm of the change);
//   4. NaN/Inf anywhere in the command -> zero force and a latched fault until
//      reset();
//   5. watchdog: zero force while the device is stale (no fresh sample for
//      more than stale_input_s), faulted (timeout, not open), or the loop is
//      late (period error above max_period_error_s), or the physics reports
//      it zeroed its output this step (non-finite input or state). These
//      faults clear by themselves; the force then comes back through the
//      ramp-in.
//
// A fault takes the output to exactly zero at once (releasing the hand is
// always safe); every other change obeys the clamp and the slew limit, so the
// output never spikes. Deterministic and allocation-free; filter() is
// noexcept and O(1).
#pragma once

#include <cstdint>
#include <limits>

#include "haptics/device.h"

namespace endo::haptics {

struct ForceLimits {
  double max_force_n = std::numeric_limits<double>::infinity();    // scenario limit
  double max_torque_nm = std::numeric_limits<double>::infinity();  // scenario limit
  double force_slew_n_per_s = 100.0;    // 0.1 N per 1 ms step
  double torque_slew_nm_per_s = 0.5;
  double ramp_in_s = 0.5;               // 0 -> full clamp after engage
  double stale_input_s = 0.020;         // watchdog: no fresh device sample for longer
  double max_period_error_s = 0.005;    // watchdog: a step starting later than this
};

enum SafetyFault : std::uint32_t {
  kFaultNonFinite = 1u << 0,   // NaN/Inf in the command (latched until reset)
  kFaultStaleInput = 1u << 1,  // no fresh device sample for > stale_input_s
  kFaultLoopStall = 1u << 2,   // period error > max_period_error_s
  kFaultDevice = 1u << 3,      // the device reports timeout / not open
  kFaultPhysics = 1u << 4,     // the physics zeroed its output this step (pipeline.h kStepperZeroed)
};
inline constexpr int kSafetyFaultKinds = 5;

// What the watchdog needs from this step.
struct SafetyInput {
  bool fresh_sample = true;
  double period_error_s = 0.0;
  std::uint32_t device_faults = 0;  // DeviceStatus::faults
  bool physics_fault = false;       // the physics zeroed its output this step
};

struct SafetyStatus {
  std::uint32_t active = 0;   // faults zeroing the force this step
  std::uint32_t latched = 0;  // faults held until reset()
  std::uint64_t fault_onsets[kSafetyFaultKinds] = {};  // times each fault began
  std::uint64_t clamped_steps = 0;  // steps where the clamp cut the command
  std::uint64_t slewed_steps = 0;   // steps where the slew limit cut the change
  bool engaged = false;
  double ramp = 0.0;                // current ramp factor in [0, 1]
};

class ForceSafety {
 public:
  // Throws InputError for limits that are not positive (NaN included).
  ForceSafety(const DeviceSpec& device, const ForceLimits& scenario, double period_s);

  // The force to send to the device this step.
  DeviceForce filter(const DeviceForce& commanded, const SafetyInput& input) noexcept;

  void engage() noexcept;     // forces on, ramp-in from zero
  void disengage() noexcept;  // forces off (zero output)
  void reset() noexcept;      // clears latched faults (the force then ramps in again); no-op without one

  const SafetyStatus& status() const noexcept { return status_; }
  double force_limit_n() const noexcept { return force_limit_; }    // min(device, scenario)
  double torque_limit_nm() const noexcept { return torque_limit_; }
  double max_force_step_n() const noexcept { return force_step_; }  // slew · T
  double max_torque_step_nm() const noexcept { return torque_step_; }

 private:
  DeviceKind kind_;
  double force_limit_, torque_limit_;
  double force_step_, torque_step_;
  double ramp_step_;
  std::uint64_t stale_limit_reads_;
  double max_period_error_s_;
  std::uint64_t stale_reads_ = 0;
  DeviceForce previous_;
  SafetyStatus status_;
};

}  // namespace endo::haptics
