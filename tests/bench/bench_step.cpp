// The whole haptic step (rod → collision → wall → feedback → grade) on the small
// renal phantom with a 200-node wire partly in contact with the iliac wall.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "tests/step/step_fixtures.h"

namespace {

void BM_StepRenal200Nodes(benchmark::State& bs) {
  using namespace endo;
  static const Model model = [] {
    ModelParams mp;
    mp.rod_nodes = 200;
    return make_model(step_testing::renal_anatomy(), step_testing::test_wire(0.4), mp);
  }();
  State s = make_state(model);
  // Advance to 60 mm at 20 mm/s: the tip region lies on the wall.
  int i = 1;
  for (; i <= 3000; ++i) step(model, s, Input{0.02 * i * 1e-3, 0.0});
  long contacts = 0, steps = 0;
  for (auto _ : bs) {
    // Oscillate ±0.5 mm around 60 mm so the contact persists over any run length.
    const double d = 0.06 + 0.5e-3 * std::sin(2.0 * 3.14159265358979 * (i++) * 1e-3);
    const Output o = step(model, s, Input{d, 0.0});
    benchmark::DoNotOptimize(o);
    contacts += o.contact_count;
    ++steps;
  }
  bs.counters["contacts_per_step"] = static_cast<double>(contacts) / static_cast<double>(steps);
}
// p99 over the repetitions' mean step times (nearest rank).
double p99(const std::vector<double>& v) {
  std::vector<double> s(v);
  std::sort(s.begin(), s.end());
  const size_t r = static_cast<size_t>(std::ceil(0.99 * static_cast<double>(s.size())));
  return s[std::max<size_t>(r, 1) - 1];
}
BENCHMARK(BM_StepRenal200Nodes)
    ->Unit(benchmark::kMicrosecond)
    ->Repetitions(20)
    ->ComputeStatistics("p99", p99)
    ->ReportAggregatesOnly(true);

}  // namespace

BENCHMARK_MAIN();
