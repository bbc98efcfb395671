// The whole haptic step (rod → collision → wall → feedback → grade) on the small
// renal phantom (decimated to 3000 facets, tests/step/step_fixtures.h) with a
// 200-node wire:
//   - BM_StepRenal200Nodes: 60 mm in, the tip region on the iliac wall
//     (a few nodes in contact), mean per step over repetitions;
//   - BM_StepRenal200NodesPressedIntoBranch: pushed 300 mm in, the tip against
//     the capped end of a branch, the wire buckled along the curved vessel with
//     tens of nodes in contact; per-step latencies (steady_clock around each
//     step) give p50 / p99 / max, and the contact count is reported.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <vector>

#include "tests/step/step_fixtures.h"

namespace {

using namespace endo;

const Model& model200() {
  static const Model model = [] {
    ModelParams mp;
    mp.rod_nodes = 200;
    return make_model(step_testing::renal_anatomy(), step_testing::test_wire(0.4), mp);
  }();
  return model;
}

void BM_StepRenal200Nodes(benchmark::State& bs) {
  const Model& model = model200();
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

double thread_cpu_us() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e6 + static_cast<double>(ts.tv_nsec) * 1e-3;
}

// Nearest-rank percentile of a sample (q in (0, 1]).
double percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const size_t r = static_cast<size_t>(std::ceil(q * static_cast<double>(v.size())));
  return v[std::min(v.size(), std::max<size_t>(r, 1)) - 1];
}

void BM_StepRenal200NodesPressedIntoBranch(benchmark::State& bs) {
  const Model& model = model200();
  // Insert 300 mm at 20 mm/s (15 s simulated): past ~255 mm the tip meets
  // the capped end of the branch and the wire buckles along the vessel wall.
  // (State is move-only: one pressed state, carried on by every run.)
  static State s = [&] {
    State st = make_state(model);
    for (int i = 1; i <= 15000; ++i) step(model, st, Input{0.02 * i * 1e-3, 0.0});
    return st;
  }();
  const std::int64_t faults0 = s.faults.total();
  std::vector<double> us;
  std::vector<double> cpu;  // this thread's CPU time per step: robust to a shared, loaded machine
  us.reserve(static_cast<size_t>(bs.max_iterations));
  cpu.reserve(static_cast<size_t>(bs.max_iterations));
  long contacts = 0, min_contacts = 1 << 30;
  std::int64_t i = 0;
  for (auto _ : bs) {
    // ±0.5 mm at 1 Hz around 300 mm: the contact set persists and changes.
    const double d = 0.300 + 0.5e-3 * std::sin(2.0 * 3.14159265358979 * static_cast<double>(i++) * 1e-3);
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = thread_cpu_us();
    const Output o = step(model, s, Input{d, 0.0});
    const double c1 = thread_cpu_us();
    const auto t1 = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(o);
    us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    cpu.push_back(c1 - c0);
    contacts += o.contact_count;
    min_contacts = std::min<long>(min_contacts, o.contact_count);
  }
  bs.counters["contacts_mean"] = static_cast<double>(contacts) / static_cast<double>(us.size());
  bs.counters["contacts_min"] = static_cast<double>(min_contacts);
  bs.counters["p50_us"] = percentile(us, 0.50);
  bs.counters["p99_us"] = percentile(us, 0.99);
  bs.counters["max_us"] = percentile(us, 1.0);
  bs.counters["cpu_p50_us"] = percentile(cpu, 0.50);
  bs.counters["cpu_p99_us"] = percentile(cpu, 0.99);
  bs.counters["faults"] = static_cast<double>(s.faults.total() - faults0);
}
BENCHMARK(BM_StepRenal200NodesPressedIntoBranch)->Unit(benchmark::kMicrosecond)->Iterations(5000);

}  // namespace

BENCHMARK_MAIN();
