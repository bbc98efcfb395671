#include "trainer/offline.h"

#include <cmath>

namespace endo::trainer {

OfflineRun run_offline(const Model& model, State& state, Controller& controller, const OfflineOptions& options) {
  OfflineRun run;
  const double dt = model.params.dt;
  const auto max_steps = static_cast<std::int64_t>(std::floor(options.max_time_s / dt + 1e-9));
  run.samples.reserve(static_cast<std::size_t>(std::max<std::int64_t>(max_steps, 0)));
  SampleContext sc = options.sample;
  Output last;
  for (std::int64_t n = 0; n < max_steps; ++n) {
    if (options.stop_when_finished && controller.finished()) break;
    Aux aux;
    const ControlContext ctx{model, state, last, static_cast<std::uint64_t>(n), static_cast<double>(n) * dt};
    const Input in = controller.next(ctx, aux);
    last = step(model, state, in);
    run.samples.push_back(make_sample(model, state, last, in, aux, last.axial_force_N, sc));
    if (options.on_sample) options.on_sample(run.samples.back(), state, last);
  }
  run.last = last;
  run.steps = static_cast<std::int64_t>(run.samples.size());
  run.final_digest = state_digest(state);
  return run;
}

}  // namespace endo::trainer
