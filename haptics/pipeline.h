// One haptic step around the physics (DESIGN.md "Threads and what they
// share"): mailbox commands -> device read -> Stepper -> force safety ->
// device write -> snapshot into the triple buffer and sample into the SPSC
// ring. It is the loop's Tickable; nothing in tick() locks, allocates or
// throws.
//
// The physics is behind the Stepper interface so this layer is testable
// without engine/step: the adapter that calls endo::step(model, state, input)
// implements Stepper.
#pragma once

#include <cstdint>

#include "haptics/device.h"
#include "haptics/exchange.h"
#include "haptics/force_safety.h"
#include "haptics/loop.h"

namespace endo::haptics {

struct HapticInput {
  std::uint64_t step = 0;
  double time_s = 0.0;          // step · period: simulation time, not wall clock
  DeviceInput device;
  bool fresh = false;           // device delivered a new sample this step
  std::uint32_t device_faults = 0;
};

// What went wrong in the physics this step (HapticOutput::faults, bit flags).
enum StepperFault : std::uint32_t {
  // The physics zeroed its whole output (non-finite input or state): force
  // safety takes the device to zero at once (kFaultPhysics) and ramps back in.
  kStepperZeroed = 1u << 0,
  // One or more nodes' proxies could not be placed: their contacts were
  // dropped (zero force from those nodes); the rest of the feedback stands.
  kStepperProxyFault = 1u << 1,
  // A wall response did not converge (its best iterate was used).
  kStepperUnconverged = 1u << 2,
};

struct HapticOutput {
  DeviceForce force;            // the feedback the physics asks for (before safety)
  std::uint32_t faults = 0;     // StepperFault flags of this step
};

class Stepper {
 public:
  virtual ~Stepper() = default;
  virtual HapticOutput step(const HapticInput& input) noexcept = 0;
};

// One step as seen by the visual and session threads.
struct HapticSample {
  std::uint64_t step = 0;
  double time_s = 0.0;
  DeviceInput input;
  DeviceForce commanded;        // from the stepper
  DeviceForce rendered;         // after force safety, sent to the device
  std::uint32_t safety_faults = 0;
  std::uint32_t device_faults = 0;
  std::uint32_t stepper_faults = 0;  // StepperFault flags from the stepper
  std::int64_t period_error_ns = 0;
  bool fresh = false;
  bool overrun = false;
};

enum class CommandKind : std::uint8_t { EngageForces, DisengageForces, ResetFaults };
struct Command {
  CommandKind kind = CommandKind::EngageForces;
};

inline constexpr std::size_t kSampleRingCapacity = 4096;  // 4 s at 1 kHz
using SampleRing = SpscRing<HapticSample, kSampleRingCapacity>;
using CommandMailbox = Mailbox<Command, 64>;

class HapticPipeline final : public Tickable {
 public:
  HapticPipeline(Device& device, Stepper& stepper, ForceSafety& safety, TripleBuffer<HapticSample>& snapshots,
                 SampleRing& samples, CommandMailbox& commands)
      : device_(device), stepper_(stepper), safety_(safety), snapshots_(snapshots), samples_(samples),
        commands_(commands) {}

  void tick(const TickInfo& info) noexcept override {
    Command c;
    while (commands_.try_pop(c)) apply(c);

    HapticInput in;
    in.step = info.step;
    in.time_s = static_cast<double>(info.step) * static_cast<double>(info.period_ns) * 1e-9;
    in.fresh = device_.read(last_input_);
    in.device = last_input_;
    in.device_faults = device_.status().faults;
    const HapticOutput out = stepper_.step(in);

    SafetyInput si;
    si.fresh_sample = in.fresh;
    si.period_error_s = static_cast<double>(info.period_error_ns) * 1e-9;
    si.device_faults = in.device_faults;
    si.physics_fault = (out.faults & kStepperZeroed) != 0;
    const DeviceForce rendered = safety_.filter(out.force, si);
    device_.write(rendered);

    HapticSample& s = snapshots_.write_buffer();
    s.step = info.step;
    s.time_s = in.time_s;
    s.input = in.device;
    s.commanded = out.force;
    s.rendered = rendered;
    s.safety_faults = safety_.status().active;
    s.device_faults = in.device_faults;
    s.stepper_faults = out.faults;
    s.period_error_ns = info.period_error_ns;
    s.fresh = in.fresh;
    s.overrun = info.overrun;
    samples_.try_push(s);
    snapshots_.publish();
  }

 private:
  void apply(const Command& c) noexcept {
    switch (c.kind) {
      case CommandKind::EngageForces:
        device_.enable_forces(true);
        safety_.engage();
        break;
      case CommandKind::DisengageForces:
        safety_.disengage();
        device_.enable_forces(false);
        break;
      case CommandKind::ResetFaults:
        safety_.reset();
        break;
    }
  }

  Device& device_;
  Stepper& stepper_;
  ForceSafety& safety_;
  TripleBuffer<HapticSample>& snapshots_;
  SampleRing& samples_;
  CommandMailbox& commands_;
  DeviceInput last_input_;
};

}  // namespace endo::haptics
