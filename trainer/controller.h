// Where a session's input comes from (issue 6 item 4): a Controller turns the
// simulation as it stands into the next device input. The autopilot reads the
// State; a scripted or replayed stream ignores it; a live device is read by
// the haptic pipeline instead (haptics/pipeline.h).
//
// next() runs in the haptic thread once per 1 ms step, before endo::step: it
// must not allocate, lock, throw, do I/O or read a clock, and it must be a
// deterministic function of its arguments and of its own state, so that a run
// can be replayed bit for bit from its recorded inputs.
#pragma once

#include <cstdint>

#include "engine/model.h"
#include "engine/state.h"
#include "engine/step.h"

namespace endo::trainer {

// Commands a controller gives besides the wire's motion (fluoroscopy pedal,
// contrast syringe). Recorded in the session's samples.
struct Aux {
  bool fluoroscopy_on = false;
  double contrast_flow = 0.0;  // m³/s
};

struct ControlContext {
  const Model& model;
  const State& state;   // after the previous step (make_state before the first)
  const Output& last;   // the previous step's output (default Output before the first)
  std::uint64_t step;   // index of the step about to run (0, 1, …)
  double time_s;        // step · dt
};

class Controller {
 public:
  virtual ~Controller() = default;
  virtual Input next(const ControlContext& context, Aux& aux) noexcept = 0;
  // True once the controller has nothing more to do (target reached and held,
  // script ended, given up); the session then stops.
  virtual bool finished() const noexcept { return false; }
  virtual const char* source_name() const noexcept = 0;  // "autopilot", "script", "replay", "device"
};

}  // namespace endo::trainer
