#include "trainer/haptic_stepper.h"

namespace endo::trainer {

HapticStepper::HapticStepper(const Model& model) : model_(model), state_(make_state(model)) {}

haptics::DeviceForce HapticStepper::to_force(const Output& out) noexcept {
  haptics::DeviceForce f;
  f.axial_force_n = -out.axial_force_N;
  f.torque_nm = -out.torque_Nm;
  return f;
}

haptics::HapticOutput HapticStepper::step(const haptics::HapticInput& input) noexcept {
  const StepFaults before = state_.faults;
  last_ = endo::step(model_, state_, to_input(input.device));
  const StepFaults& after = state_.faults;
  haptics::HapticOutput out;
  out.force = to_force(last_);
  if (last_.fault) out.faults |= haptics::kStepperZeroed;
  if (after.proxy_faults != before.proxy_faults) out.faults |= haptics::kStepperProxyFault;
  if (after.bisection_unconverged != before.bisection_unconverged) out.faults |= haptics::kStepperUnconverged;
  return out;
}

}  // namespace endo::trainer
