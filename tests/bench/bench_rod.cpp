// One implicit rod step (forces + Jacobians + CHOLMOD numeric factorisation + solve)
// at 100, 200 and 400 nodes (issue 3 target: median ≤ 150 µs at 200 nodes, 400 nodes
// ≤ 2.2 × 200), a 0.035" angled wire 0.6 m long in a rigid straight tube with penalty
// contacts where it touches:
//   BM_RodStep      100 mm inserted (1/6 of the nodes free, the rest held by the sheath,
//                   whose prescribed dofs the step does not solve for);
//   BM_RodStepHalf  pushed in to half the wire, then settled;
//   BM_RodStepFree  fully inserted (every node but the first two free): the worst case.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/guidewire/device.h"
#include "engine/guidewire/rod.h"

using namespace endo::guidewire;

namespace {

void tube_contacts(const RodModel& m, const RodState& s, double R, double k, ContactSet& c) {
  c.clear();
  for (int i = 0; i < m.n_nodes; ++i) {
    const Vec3& x = s.x[static_cast<size_t>(i)];
    if (x.x() <= 0.0) continue;
    const Vec3 radial(0.0, x.y(), x.z());
    const double rho = radial.norm();
    const double pen = rho + m.radius[0] - R;
    if (pen <= 0.0 || rho == 0.0) continue;
    const Vec3 n = -radial / rho;
    c.force[static_cast<size_t>(i)] = k * pen * n;
    c.stiffness[static_cast<size_t>(i)] = k * n * n.transpose();
    c.normal[static_cast<size_t>(i)] = n;
  }
}

void BM_RodStep(benchmark::State& st) {
  const int N = static_cast<int>(st.range(0));
  DeviceParams p;
  p.name = "bench";
  p.length = 0.6;
  p.tip_shape = TipShape::angled;
  p.tip_angle = 3.14159265358979 / 4;
  p.tip_bend_radius = 5e-3;
  p.tip_straight_length = 3e-3;
  p.tip_length = 0.03;
  const RodModel m = make_rod_model(p, N, 1e-3, Sheath{});
  RodState s = make_rod_state(m, {0.0, 0.0});
  ContactSet c(m.n_nodes);
  double d = 0.0;
  for (int k = 0; k < 2000; ++k) {  // 2 s of insertion at 50 mm/s: half the wire inside
    d += 0.05 * m.dt;
    tube_contacts(m, s, 2e-3, 2000.0, c);
    rod_step(m, s, {d, 0.5 * k * m.dt}, &c);
  }
  tube_contacts(m, s, 2e-3, 2000.0, c);
  for (auto _ : st) {
    rod_step(m, s, s.input, &c);
    benchmark::DoNotOptimize(s.x.back());
  }
  st.counters["substep_retries"] = static_cast<double>(s.counters.substep_retries);
}

// Inserted at 200 mm/s to `fraction` of the largest insertion, then settled.
void inserted_step(benchmark::State& st, double fraction) {
  const int N = static_cast<int>(st.range(0));
  DeviceParams p;
  p.name = "bench";
  p.length = 0.6;
  p.tip_shape = TipShape::angled;
  p.tip_angle = 3.14159265358979 / 4;
  p.tip_bend_radius = 5e-3;
  p.tip_straight_length = 3e-3;
  p.tip_length = 0.03;
  const RodModel m = make_rod_model(p, N, 1e-3, Sheath{});
  RodState s = make_rod_state(m, {0.0, 0.0});
  ContactSet c(m.n_nodes);
  const double d_end = fraction * clamp_insertion(m, m.length());
  double d = 0.0;
  while (d < d_end) {  // pushed in at 200 mm/s
    d = std::min(d_end, d + 0.2 * m.dt);
    tube_contacts(m, s, 2e-3, 2000.0, c);
    rod_step(m, s, {d, 0.0}, &c);
  }
  for (int k = 0; k < 200; ++k) {  // settle
    tube_contacts(m, s, 2e-3, 2000.0, c);
    rod_step(m, s, s.input, &c);
  }
  const auto retries_before = s.counters.substep_retries;
  tube_contacts(m, s, 2e-3, 2000.0, c);
  for (auto _ : st) {
    rod_step(m, s, s.input, &c);
    benchmark::DoNotOptimize(s.x.back());
  }
  st.counters["substep_retries"] = static_cast<double>(s.counters.substep_retries - retries_before);
}

void BM_RodStepFree(benchmark::State& st) { inserted_step(st, 1.0); }
void BM_RodStepHalf(benchmark::State& st) { inserted_step(st, 0.5); }

}  // namespace

// The machine is shared: the minimum over repetitions is reported next to the median.
double min_of(const std::vector<double>& v) { return *std::min_element(v.begin(), v.end()); }

BENCHMARK(BM_RodStep)->Arg(100)->Arg(200)->Arg(400)->Unit(benchmark::kMicrosecond)->Repetitions(5)->ComputeStatistics("min", min_of)->ReportAggregatesOnly(true);

BENCHMARK(BM_RodStepHalf)->Arg(100)->Arg(200)->Arg(400)->Unit(benchmark::kMicrosecond)->Repetitions(5)->ComputeStatistics("min", min_of)->ReportAggregatesOnly(true);
BENCHMARK(BM_RodStepFree)->Arg(100)->Arg(200)->Arg(400)->Unit(benchmark::kMicrosecond)->Repetitions(5)->ComputeStatistics("min", min_of)->ReportAggregatesOnly(true);

BENCHMARK_MAIN();
