// The physics behind the haptic pipeline (haptics/pipeline.h Stepper): one
// endo::step per haptic tick, the device's coaxial input in, the step's
// feedback out as a device force.
//
// Sign conventions. endo::step reports the sheath reaction: axial force > 0
// pushes the hand back, torque > 0 resists a positive rotation (step.h). The
// device boundary (device.h, docs/udp-device-protocol.md) expresses forces
// along the input's own axes, so a force opposing further insertion is
// negative:  device axial force = −F_ax,  device torque = −τ.
//
// Faults: the step's recovered problems (State::faults, cumulative) are
// compared before and after each step and reported as StepperFault flags of
// this step — kStepperZeroed for a step that zeroed its output (non-finite
// input or state; force safety then zeroes the device at once),
// kStepperProxyFault for nodes whose proxy could not be placed (their contacts
// dropped), kStepperUnconverged for a wall response cut at its iteration limit.
//
// step() allocates nothing, locks nothing, throws nothing and reads no clock;
// the haptic thread owns the State while the loop runs (readers use the
// pipeline's snapshots, not state()).
#pragma once

#include "engine/model.h"
#include "engine/state.h"
#include "engine/step.h"
#include "haptics/pipeline.h"

namespace endo::trainer {

class HapticStepper final : public haptics::Stepper {
 public:
  // `model` must outlive the stepper. The State starts as make_state(model).
  explicit HapticStepper(const Model& model);

  haptics::HapticOutput step(const haptics::HapticInput& input) noexcept override;

  // Coaxial device input → step input (insertion m, rotation rad).
  static Input to_input(const haptics::DeviceInput& device) noexcept {
    return Input{device.insertion_m, device.rotation_rad};
  }
  // Step feedback → device force (signs above); stylus components zero.
  static haptics::DeviceForce to_force(const Output& out) noexcept;
  // The StepperFault flags of one step from State::faults before and after it
  // and its Output (see "Faults" above). Every Stepper around endo::step uses it.
  static std::uint32_t fault_flags(const StepFaults& before, const StepFaults& after, const Output& out) noexcept;

  const Model& model() const noexcept { return model_; }
  const State& state() const noexcept { return state_; }
  State& state() noexcept { return state_; }  // tests and offline tools only, never while the loop runs
  const Output& last() const noexcept { return last_; }

 private:
  const Model& model_;
  State state_;
  Output last_;
};

}  // namespace endo::trainer
