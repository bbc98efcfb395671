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
#include <cstdlib>
#include <ctime>
#include <string>
#include <vector>

#include "tests/bench/step_bench_setup.h"
#include "trainer/autopilot.h"
#include "trainer/offline.h"
#include "trainer/scenario.h"
#include "trainer/scenario_model.h"

namespace {

using namespace endo;

using step_bench::model200;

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
  // (step_bench_setup.h; State is move-only: one pressed state, carried on by every run.)
  static State s = step_bench::make_pressed_state(model);
  const std::int64_t faults0 = s.faults.total();
  const std::int64_t corrections0 = s.corrections;
  std::vector<double> us;
  std::vector<double> cpu;  // this thread's CPU time per step: robust to a shared, loaded machine
  us.reserve(static_cast<size_t>(bs.max_iterations));
  cpu.reserve(static_cast<size_t>(bs.max_iterations));
  long contacts = 0, min_contacts = 1 << 30;
  std::int64_t i = 0;
  for (auto _ : bs) {
    // ±0.5 mm at 1 Hz around 300 mm: the contact set persists and changes.
    const double d = step_bench::pressed_insertion(i++);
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
  bs.counters["corrections_per_step"] = static_cast<double>(s.corrections - corrections0) / static_cast<double>(us.size());
}
// Where the pressed step's time goes: before each step, the rod stage alone
// (rod_step from a copy of the step's start state with the same loaded contact
// set: the step's stage (a) exactly, deterministic) and the same rod step with
// no contact set; then the whole step. contact side = step − rod stage (the
// collision walk, the wall response, the contact correction's check and its
// rare re-solve, friction, feedback, grading), per node in contact.
void BM_StepRenal200NodesPressedBreakdown(benchmark::State& bs) {
  const Model& model = model200();
  static State s = step_bench::make_pressed_state(model);
  guidewire::RodState scratch = guidewire::make_rod_state(model.rod);
  std::vector<double> step_cpu, rod_cpu, free_cpu, side, per_contact;
  const size_t n = static_cast<size_t>(bs.max_iterations);
  for (auto* v : {&step_cpu, &rod_cpu, &free_cpu, &side, &per_contact}) v->reserve(n);
  std::int64_t i = 0;
  long contacts = 0, casts = 0, hops = 0, tracked = 0, kinds[4] = {0, 0, 0, 0};
  for (auto _ : bs) {
    const double d = step_bench::pressed_insertion(i++);
    const guidewire::RodInput rin{d, 0.0};
    scratch = s.rod;
    const double r0 = thread_cpu_us();
    guidewire::rod_step(model.rod, scratch, rin, &s.contacts);
    const double r1 = thread_cpu_us();
    scratch = s.rod;
    const double f0 = thread_cpu_us();
    guidewire::rod_step(model.rod, scratch, rin, nullptr);
    const double f1 = thread_cpu_us();
    const double c0 = thread_cpu_us();
    const Output o = step(model, s, Input{d, 0.0});
    const double c1 = thread_cpu_us();
    benchmark::DoNotOptimize(o);
    step_cpu.push_back(c1 - c0);
    rod_cpu.push_back(r1 - r0);
    free_cpu.push_back(f1 - f0);
    side.push_back((c1 - c0) - (r1 - r0));
    if (o.contact_count > 0) per_contact.push_back(side.back() / o.contact_count);
    contacts += o.contact_count;
    for (size_t k = 0; k < s.proxies.size(); ++k) {
      if (!s.tracked[k]) continue;
      const contact::Proxy& p = s.proxies[k];
      casts += p.casts;
      hops += p.hops;
      ++tracked;
      if (s.in_contact[k]) ++kinds[static_cast<int>(p.kind)];
    }
  }
  const double steps = static_cast<double>(step_cpu.size());
  bs.counters["tracked_mean"] = static_cast<double>(tracked) / steps;
  bs.counters["casts_per_step"] = static_cast<double>(casts) / steps;
  bs.counters["hops_per_step"] = static_cast<double>(hops) / steps;
  bs.counters["on_facet_mean"] = static_cast<double>(kinds[1]) / steps;
  bs.counters["on_edge_mean"] = static_cast<double>(kinds[2]) / steps;
  bs.counters["on_vertex_mean"] = static_cast<double>(kinds[3]) / steps;
  bs.counters["contacts_mean"] = static_cast<double>(contacts) / static_cast<double>(step_cpu.size());
  bs.counters["cpu_step_p50_us"] = percentile(step_cpu, 0.50);
  bs.counters["cpu_rod_p50_us"] = percentile(rod_cpu, 0.50);
  bs.counters["cpu_rod_nocontact_p50_us"] = percentile(free_cpu, 0.50);
  bs.counters["cpu_contact_side_p50_us"] = percentile(side, 0.50);
  bs.counters["cpu_per_contact_p50_us"] = per_contact.empty() ? 0.0 : percentile(per_contact, 0.50);
}
BENCHMARK(BM_StepRenal200NodesPressedBreakdown)->Unit(benchmark::kMicrosecond)->Iterations(3000);

// The full-size renal scenario (scenarios/renal_artery_cannulation.yaml as
// `endotrainer run` builds it: full phantom, 126,688 lumen facets, 200-node
// wire over the 262 mm working length, bake cached in <source>/out/cache):
// the autopilot to the left renal target, then the wire pushed further into
// the renal artery at 20 mm/s, by ENDO_BENCH_RENAL_PUSH_MM (default 40 mm, at
// most to 0.5 mm short of the end of its working length), settled 0.3 s; then ±0.5 mm at 1 Hz around that
// insertion, every step timed (CPU and wall), and after the timed steps a
// breakdown pass like BM_StepRenal200NodesPressedBreakdown (rod stage alone,
// contact side = step − rod stage, per node in contact).
// ENDO_BENCH_RENAL=1 to run (without the cache the full bake takes minutes).
void BM_StepRenalScenarioPressed(benchmark::State& bs) {
  if (std::getenv("ENDO_BENCH_RENAL") == nullptr) {
    bs.SkipWithError("set ENDO_BENCH_RENAL=1 (the full renal bake takes minutes without out/cache)");
    return;
  }
  static const trainer::ScenarioModel sm = [] {
    const std::string root = ENDO_SOURCE_DIR;
    trainer::ScenarioModelOptions mo;
    mo.cache_dir = root + "/out/cache";
    return trainer::build_scenario_model(trainer::load_scenario(root + "/scenarios/renal_artery_cannulation.yaml"), mo);
  }();
  const Model& model = *sm.model;
  static double base = 0.0;
  static State s = [&] {
    State st = make_state(model);
    trainer::Autopilot pilot(model, sm.scenario);
    trainer::OfflineOptions o;
    o.max_time_s = 60.0;
    trainer::run_offline(model, st, pilot, o);
    Input in = st.input;
    // ENDO_BENCH_RENAL_PUSH_MM past the target (default 40), at most to 0.5 mm
    // short of the end of the working length.
    const char* e = std::getenv("ENDO_BENCH_RENAL_PUSH_MM");
    const double push = (e ? std::atof(e) : 40.0) * 1e-3;
    const double deepest = std::min(in.insertion_m + push, guidewire::clamp_insertion(model.rod, 1e3) - 0.5e-3);
    while (in.insertion_m < deepest) {
      in.insertion_m = std::min(deepest, in.insertion_m + 0.02 * model.params.dt);
      step(model, st, in);
    }
    for (int k = 0; k < 300; ++k) step(model, st, in);
    base = in.insertion_m;
    return st;
  }();
  const std::int64_t faults0 = s.faults.total(), corrections0 = s.corrections;
  std::vector<double> us, cpu;
  us.reserve(static_cast<size_t>(bs.max_iterations));
  cpu.reserve(static_cast<size_t>(bs.max_iterations));
  long contacts = 0, min_contacts = 1 << 30;
  std::int64_t i = 0;
  const double rot = s.input.rotation_rad;
  for (auto _ : bs) {
    const double d = base + 0.5e-3 * std::sin(2.0 * 3.14159265358979 * static_cast<double>(i++) * 1e-3);
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = thread_cpu_us();
    const Output o = step(model, s, Input{d, rot});
    const double c1 = thread_cpu_us();
    const auto t1 = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(o);
    us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    cpu.push_back(c1 - c0);
    contacts += o.contact_count;
    min_contacts = std::min<long>(min_contacts, o.contact_count);
  }
  const double steps = static_cast<double>(us.size());
  bs.counters["insertion_mm"] = base * 1e3;
  bs.counters["contacts_mean"] = static_cast<double>(contacts) / steps;
  bs.counters["contacts_min"] = static_cast<double>(min_contacts);
  bs.counters["cpu_p50_us"] = percentile(cpu, 0.50);
  bs.counters["cpu_p99_us"] = percentile(cpu, 0.99);
  bs.counters["p50_us"] = percentile(us, 0.50);
  bs.counters["p99_us"] = percentile(us, 0.99);
  bs.counters["faults"] = static_cast<double>(s.faults.total() - faults0);
  bs.counters["corrections_per_step"] = static_cast<double>(s.corrections - corrections0) / steps;
  // Breakdown pass (not part of the timed steps above).
  // And which nodes the corrected steps' residual sits on: at the step's end,
  // the loaded model f₀ − K₀ (x − x₀) against the final contact force, split
  // into nodes not loaded at the start (new contacts) and loaded ones.
  guidewire::RodState scratch = guidewire::make_rod_state(model.rod);
  std::vector<double> rod_cpu, per_contact;
  std::vector<Eigen::Vector3d> x0(s.rod.x.size()), f0(s.rod.x.size());
  std::vector<Eigen::Matrix3d> K0(s.rod.x.size());
  const double tol = kContactCorrectionTolerance * model.coupling_stiffness;
  long corrected = 0, on_new = 0, on_loaded = 0;
  double stray = 0.0;
  int stray_node = -1, stray_in_contact = 0;
  for (int k = 0; k < 2000; ++k) {
    const double d = base + 0.5e-3 * std::sin(2.0 * 3.14159265358979 * static_cast<double>(i++) * 1e-3);
    scratch = s.rod;
    for (size_t j = 0; j < x0.size(); ++j) {
      x0[j] = s.rod.x[j];
      f0[j] = s.contacts.force[j];
      K0[j] = s.contacts.stiffness[j];
    }
    const std::int64_t c_before = s.corrections;
    const double r0 = thread_cpu_us();
    guidewire::rod_step(model.rod, scratch, guidewire::RodInput{d, rot}, &s.contacts);
    const double r1 = thread_cpu_us();
    const Output o = step(model, s, Input{d, rot});
    const double c1 = thread_cpu_us();
    rod_cpu.push_back(r1 - r0);
    if (o.contact_count > 0) per_contact.push_back(((c1 - r1) - (r1 - r0)) / o.contact_count);
    if (s.corrections == c_before) continue;
    ++corrected;
    // How far the first solve (the rod stage above, = the step's stage (a)) strayed from the corrected one.
    for (size_t j = 0; j < x0.size(); ++j) {
      const double dev = (scratch.x[j] - s.rod.x[j]).norm();
      if (dev > stray) {
        stray = dev;
        stray_node = static_cast<int>(j);
        stray_in_contact = s.in_contact[j];
      }
    }
    bool n_new = false, n_loaded = false;
    for (size_t j = 0; j < x0.size(); ++j) {
      if (!s.in_contact[j]) continue;
      const Eigen::Vector3d pred = f0[j] - K0[j] * (s.rod.x[j] - x0[j]);
      if ((s.contacts.force[j] - pred).norm() <= tol) continue;
      (f0[j].squaredNorm() == 0.0 ? n_new : n_loaded) = true;
    }
    on_new += n_new;
    on_loaded += n_loaded;
  }
  bs.counters["breakdown_corrected_steps"] = static_cast<double>(corrected);
  bs.counters["breakdown_first_solve_stray_max_um"] = stray * 1e6;
  bs.counters["breakdown_first_solve_stray_node"] = stray_node;
  bs.counters["breakdown_first_solve_stray_node_in_contact"] = stray_in_contact;
  bs.counters["breakdown_residual_on_new"] = static_cast<double>(on_new);
  bs.counters["breakdown_residual_on_loaded"] = static_cast<double>(on_loaded);
  bs.counters["cpu_rod_p50_us"] = percentile(rod_cpu, 0.50);
  bs.counters["cpu_per_contact_p50_us"] = per_contact.empty() ? 0.0 : percentile(per_contact, 0.50);
}
BENCHMARK(BM_StepRenalScenarioPressed)->Unit(benchmark::kMicrosecond)->Iterations(5000);

// ENDO_BENCH_PRESSED_STEPS (default 5000): more timed steps, e.g. to profile the
// pressed steps rather than the preparation (perf record on this benchmark).
std::int64_t pressed_steps() {
  const char* e = std::getenv("ENDO_BENCH_PRESSED_STEPS");
  const long long n = e ? std::atoll(e) : 0;
  return n > 0 ? n : 5000;
}
BENCHMARK(BM_StepRenal200NodesPressedIntoBranch)->Unit(benchmark::kMicrosecond)->Iterations(pressed_steps());

}  // namespace

BENCHMARK_MAIN();
