#include "haptics/force_safety.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "engine/error.h"

namespace endo::haptics {

namespace {
void require_positive(double v, const char* field) {
  if (!(v > 0.0) || !std::isfinite(v)) {
    throw InputError(std::string("ForceSafety: ") + field, std::to_string(v), "a finite value > 0");
  }
}

double clamp_abs(double v, double limit) { return std::clamp(v, -limit, limit); }

// Scales (x, y, z) to norm <= limit, keeping its direction; std::hypot does
// not overflow for huge components.
void clamp_norm(std::array<double, 3>& v, double limit, bool& cut) {
  const double n = std::hypot(v[0], v[1], v[2]);
  if (n > limit) {
    const double s = limit / n;
    for (double& c : v) c *= s;
    cut = true;
  }
}

bool finite(const DeviceForce& f) {
  return std::isfinite(f.axial_force_n) && std::isfinite(f.torque_nm) && std::isfinite(f.force_n[0]) &&
         std::isfinite(f.force_n[1]) && std::isfinite(f.force_n[2]);
}
}  // namespace

ForceSafety::ForceSafety(const DeviceSpec& device, const ForceLimits& scenario, double period_s)
    : kind_(device.kind) {
  require_positive(period_s, "period_s");
  require_positive(device.max_force_n, "device max_force_n");
  if (!(scenario.max_force_n > 0.0)) require_positive(scenario.max_force_n, "max_force_n");    // +inf: no scenario limit
  if (!(scenario.max_torque_nm > 0.0)) require_positive(scenario.max_torque_nm, "max_torque_nm");
  require_positive(scenario.force_slew_n_per_s, "force_slew_n_per_s");
  require_positive(scenario.torque_slew_nm_per_s, "torque_slew_nm_per_s");
  require_positive(scenario.ramp_in_s, "ramp_in_s");
  require_positive(scenario.stale_input_s, "stale_input_s");
  require_positive(scenario.max_period_error_s, "max_period_error_s");
  force_limit_ = std::min(device.max_force_n, scenario.max_force_n);
  const bool torque_actuated = device.kind == DeviceKind::Coaxial2Dof && (device.actuated & kDofRotation) != 0;
  if (torque_actuated) require_positive(device.max_torque_nm, "device max_torque_nm");
  torque_limit_ = torque_actuated ? std::min(device.max_torque_nm, scenario.max_torque_nm) : 0.0;
  force_step_ = scenario.force_slew_n_per_s * period_s;
  torque_step_ = scenario.torque_slew_nm_per_s * period_s;
  ramp_step_ = period_s / scenario.ramp_in_s;
  // Whole steps, so 10 ms at 1 kHz is exactly 10 reads (no summation drift).
  stale_limit_reads_ = static_cast<std::uint64_t>(std::floor(scenario.stale_input_s / period_s + 1e-9));
  max_period_error_s_ = scenario.max_period_error_s;
}

void ForceSafety::engage() noexcept {
  if (!status_.engaged) status_.ramp = 0.0;
  status_.engaged = true;
}

void ForceSafety::disengage() noexcept {
  status_.engaged = false;
  status_.ramp = 0.0;
  previous_ = {};
}

void ForceSafety::reset() noexcept {
  // Only a latched fault needs clearing; the output is already zero then, and
  // the force ramps in again. Without one, reset() leaves a running output alone.
  if (status_.latched == 0) return;
  status_.latched = 0;
  status_.ramp = 0.0;
  previous_ = {};
}

DeviceForce ForceSafety::filter(const DeviceForce& commanded, const SafetyInput& input) noexcept {
  // Watchdog and guards.
  std::uint32_t active = 0;
  stale_reads_ = input.fresh_sample ? 0 : stale_reads_ + 1;
  if (stale_reads_ > stale_limit_reads_) active |= kFaultStaleInput;
  if (!(input.period_error_s <= max_period_error_s_)) active |= kFaultLoopStall;  // NaN counts as a stall
  if (input.device_faults & (kDeviceTimeout | kDeviceNotOpen)) active |= kFaultDevice;
  if (input.physics_fault) active |= kFaultPhysics;
  if (!finite(commanded)) status_.latched |= kFaultNonFinite;
  active |= status_.latched;
  for (int k = 0; k < kSafetyFaultKinds; ++k) {
    const std::uint32_t bit = 1u << k;
    if ((active & bit) && !(status_.active & bit)) ++status_.fault_onsets[k];
  }
  status_.active = active;

  if (active != 0 || !status_.engaged) {
    status_.ramp = 0.0;  // a recovered force comes back through the ramp-in
    previous_ = {};
    return previous_;
  }

  // Ramp-in (CHAI3D force rise), then clamp.
  status_.ramp = std::min(1.0, status_.ramp + ramp_step_);
  const double f_lim = force_limit_ * status_.ramp;
  const double t_lim = torque_limit_ * status_.ramp;
  DeviceForce target;
  bool cut = false;
  if (kind_ == DeviceKind::Coaxial2Dof) {
    target.axial_force_n = clamp_abs(commanded.axial_force_n, f_lim);
    target.torque_nm = clamp_abs(commanded.torque_nm, t_lim);
    cut = target.axial_force_n != commanded.axial_force_n || target.torque_nm != commanded.torque_nm;
  } else {
    target.force_n = commanded.force_n;
    clamp_norm(target.force_n, f_lim, cut);
  }
  if (cut) ++status_.clamped_steps;

  // Slew-rate limit. previous_ and target both lie in the current clamp set
  // (the ramp only grows while engaged), so every point between them does too.
  DeviceForce out = previous_;
  bool slewed = false;
  const double da = target.axial_force_n - previous_.axial_force_n;
  const double dt = target.torque_nm - previous_.torque_nm;
  out.axial_force_n = previous_.axial_force_n + clamp_abs(da, force_step_);
  out.torque_nm = previous_.torque_nm + clamp_abs(dt, torque_step_);
  slewed = std::abs(da) > force_step_ || std::abs(dt) > torque_step_;
  std::array<double, 3> dv{target.force_n[0] - previous_.force_n[0], target.force_n[1] - previous_.force_n[1],
                           target.force_n[2] - previous_.force_n[2]};
  clamp_norm(dv, force_step_, slewed);
  for (int j = 0; j < 3; ++j) out.force_n[j] = previous_.force_n[j] + dv[j];
  if (slewed) ++status_.slewed_steps;
  previous_ = out;
  return out;
}

}  // namespace endo::haptics
