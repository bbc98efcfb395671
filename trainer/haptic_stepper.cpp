#include "trainer/haptic_stepper.h"

namespace endo::trainer {

HapticStepper::HapticStepper(const Model& model) : model_(model), state_(make_state(model)) {}

haptics::DeviceForce HapticStepper::to_force(const Output& out) noexcept {
  haptics::DeviceForce f;
  f.axial_force_n = -out.axial_force_N;
  f.torque_nm = -out.torque_Nm;
  return f;
}

std::uint32_t HapticStepper::fault_flags(const StepFaults& before, const StepFaults& after, const Output& out) noexcept {
  std::uint32_t f = 0;
  if (out.fault) f |= haptics::kStepperZeroed;
  if (after.proxy_faults != before.proxy_faults) f |= haptics::kStepperProxyFault;
  if (after.bisection_unconverged != before.bisection_unconverged) f |= haptics::kStepperUnconverged;
  return f;
}

haptics::HapticOutput HapticStepper::step(const haptics::HapticInput& input) noexcept {
  const StepFaults before = state_.faults;
  last_ = endo::step(model_, state_, to_input(input.device));
  haptics::HapticOutput out;
  out.force = to_force(last_);
  out.faults = fault_flags(before, state_.faults, last_);
  return out;
}

}  // namespace endo::trainer
