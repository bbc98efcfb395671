// A session without threads or clocks (issue 6 item 4, "as fast as
// possible"): controller → step → sample, in one loop, deterministic. The
// threaded session (haptic + visual + session threads) runs the same per-step
// sequence; this is what tests, the autopilot check of every library scenario
// and replay verification use.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "engine/model.h"
#include "engine/state.h"
#include "engine/step.h"
#include "trainer/controller.h"
#include "trainer/metrics.h"
#include "trainer/sampling.h"

namespace endo::trainer {

struct OfflineOptions {
  double max_time_s = 600.0;        // stop after this much simulated time
  bool stop_when_finished = true;   // stop when controller.finished()
  SampleContext sample;             // target for target_distance
  // Called after every step with its sample, the state after it and its output
  // (e.g. a progress bar, a writer, a renderer).
  std::function<void(const Sample&, const State&, const Output&)> on_sample;
};

struct OfflineRun {
  std::vector<Sample> samples;
  Output last;                      // the last step's output
  std::uint64_t final_digest = 0;   // state_digest after the last step
  std::int64_t steps = 0;
};

// Runs from `state` (usually make_state(model)) until the time limit or the
// controller is finished.
OfflineRun run_offline(const Model& model, State& state, Controller& controller, const OfflineOptions& options);

}  // namespace endo::trainer
