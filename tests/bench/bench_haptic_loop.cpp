// Period accuracy of the 1 kHz haptic loop on the real clock (issue 4:
// "a 10-minute loop at 1 kHz with another thread loading the second core:
// period error percentiles and the overrun count; target <= 0.05 % of periods
// late by more than 1 ms"), plus micro-benchmarks of the state exchange.
//
// Usage: bench_haptic_loop [--duration_s=20] [--rate_hz=1000] [--load=1]
//                          [--cpu=1] [--fifo_priority=80] [--step=renal]
//                          [--work_us=0] [google-benchmark flags]
// The soak is one benchmark iteration; its counters and a printed report give
// the percentiles (from the loop's fixed-bucket histograms: values are bucket
// upper edges, <= 3.1 % above the truth) and the overruns. Timing is measured
// here, never asserted in a unit test.
//
// --step=renal (default): every tick is the real haptic pipeline
// (haptics/pipeline.h: mailbox, device read, trainer::HapticStepper →
// endo::step, force safety, device write, snapshot and sample ring) on the
// small renal phantom of tests/step/step_fixtures.h with the 200-node 0.4 m
// wire of bench_step.cpp, driven by a scripted coaxial device: pushed to
// 300 mm at 20 mm/s (15 s; past ~255 mm the tip meets the capped end of the
// branch and the wire buckles along the wall, tens of nodes in contact), then
// ±0.5 mm triangle at 1 Hz around 300 mm to the end. A session thread drains
// the sample ring as trainer/session does. --step=none: a trivial tick
// spending --work_us of real time (the loop's own overhead).
#include <benchmark/benchmark.h>
#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "haptics/exchange.h"
#include "haptics/force_safety.h"
#include "haptics/histogram.h"
#include "haptics/loop.h"
#include "haptics/pipeline.h"
#include "haptics/scripted_device.h"
#include "tests/step/step_fixtures.h"
#include "trainer/haptic_stepper.h"

namespace eh = endo::haptics;

namespace {

struct Options {
  double duration_s = 20.0;
  double rate_hz = 1000.0;
  bool load = true;
  int cpu = 1;
  int fifo_priority = 80;
  double work_us = 0.0;
  std::string step = "renal";
} g_opt;

// The real step, counting its contacts and faults (read after the loop stops).
class CountingStepper final : public eh::Stepper {
 public:
  explicit CountingStepper(const endo::Model& model) : inner_(model) {}
  eh::HapticOutput step(const eh::HapticInput& input) noexcept override {
    const eh::HapticOutput out = inner_.step(input);
    const int c = inner_.last().contact_count;
    contacts_sum += c;
    contacts_max = std::max(contacts_max, c);
    if (input.device.insertion_m >= 0.2995) {  // pressed into the branch (the oscillation phase)
      pressed_steps += 1;
      pressed_contacts_sum += c;
      pressed_contacts_min = std::min(pressed_contacts_min, c);
    }
    faults += out.faults != 0 ? 1 : 0;
    return out;
  }
  const endo::State& state() const { return inner_.state(); }
  long contacts_sum = 0, pressed_steps = 0, pressed_contacts_sum = 0, faults = 0;
  int contacts_max = 0, pressed_contacts_min = 1 << 30;

 private:
  endo::trainer::HapticStepper inner_;
};

const endo::Model& model200() {
  static const endo::Model model = [] {
    endo::ModelParams mp;
    mp.rod_nodes = 200;
    return endo::make_model(endo::step_testing::renal_anatomy(), endo::step_testing::test_wire(0.4), mp);
  }();
  return model;
}

// 0 → 300 mm in 15 s, then a ±0.5 mm triangle at 1 Hz around 300 mm.
eh::Script pressed_script(double duration_s) {
  eh::Script sc;
  sc.kind = eh::DeviceKind::Coaxial2Dof;
  auto key = [&](double t, double mm) {
    eh::ScriptKey k;
    k.t_s = t;
    k.pose.insertion_m = mm * 1e-3;
    sc.keys.push_back(k);
  };
  key(0.0, 0.0);
  key(15.0, 300.0);
  for (double t = 15.25, sgn = 1.0; t < duration_s + 1.0; t += 0.5, sgn = -sgn) key(t, 300.0 + 0.5 * sgn);
  return sc;
}

// Spends `work_ns` of real time per tick (stand-in for the physics step) and
// publishes a small snapshot, as the pipeline does.
class WorkTick final : public eh::Tickable {
 public:
  explicit WorkTick(std::int64_t work_ns) : work_ns_(work_ns) {}
  void tick(const eh::TickInfo& info) noexcept override {
    const std::int64_t until = info.start_ns + work_ns_;
    double acc = 0.0;
    do {
      acc += std::sqrt(static_cast<double>(info.step) + acc);
    } while (work_ns_ > 0 && eh::MonotonicClock::now_ns() < until);
    snapshots.write_buffer() = {info.step, acc};
    snapshots.publish();
  }
  struct Snap {
    std::uint64_t step;
    double value;
  };
  eh::TripleBuffer<Snap> snapshots;

 private:
  std::int64_t work_ns_;
};

void load_thread(std::atomic<bool>& stop, int cpu) {
  if (cpu >= 0) {
    cpu_set_t one;
    CPU_ZERO(&one);
    CPU_SET(cpu, &one);
    pthread_setaffinity_np(pthread_self(), sizeof one, &one);
  }
  volatile double x = 1.0;
  while (!stop.load(std::memory_order_relaxed)) {
    for (int i = 0; i < 10000; ++i) x = x * 1.0000001 + 1e-9;
  }
}

double us(std::int64_t ns) { return static_cast<double>(ns) * 1e-3; }

void BM_HapticLoopSoak(benchmark::State& state) {
  const bool real = g_opt.step == "renal";
  if (real) model200();  // baked before the loop starts
  for (auto _ : state) {
    WorkTick work(static_cast<std::int64_t>(g_opt.work_us * 1e3));
    // The real pipeline (--step=renal).
    const double period_s = 1.0 / g_opt.rate_hz;
    eh::ScriptedDevice device(pressed_script(g_opt.duration_s), period_s);
    CountingStepper stepper(model200());
    eh::ForceSafety safety(device.spec(), eh::ForceLimits{}, period_s);
    eh::TripleBuffer<eh::HapticSample> snapshots;
    eh::SampleRing samples;
    eh::CommandMailbox commands;
    eh::HapticPipeline pipeline(device, stepper, safety, snapshots, samples, commands);
    if (real) {
      device.open();
      commands.try_push(eh::Command{eh::CommandKind::EngageForces});
    }
    eh::Tickable& tick = real ? static_cast<eh::Tickable&>(pipeline) : static_cast<eh::Tickable&>(work);
    eh::MonotonicClock clock(100'000);
    eh::LoopConfig cfg;
    cfg.rate_hz = g_opt.rate_hz;
    cfg.cpu = g_opt.cpu;
    cfg.fifo_priority = g_opt.fifo_priority;
    eh::FixedRateLoop<eh::MonotonicClock> loop(tick, clock, cfg);

    std::atomic<bool> stop_load{false};
    std::thread loader;
    if (g_opt.load) loader = std::thread(load_thread, std::ref(stop_load), g_opt.cpu == 0 ? 1 : 0);

    std::vector<eh::LoopEvent> events;
    events.reserve(100000);
    loop.start();
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(g_opt.duration_s);
    eh::LoopEvent ev;
    while (std::chrono::steady_clock::now() < end) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      while (loop.events().try_pop(ev)) events.push_back(ev);
      work.snapshots.update();  // a reader, as the visual thread
      eh::HapticSample sample;
      while (samples.try_pop(sample)) {
      }  // the session thread's drain
      snapshots.update();
    }
    loop.stop();
    while (loop.events().try_pop(ev)) events.push_back(ev);
    stop_load.store(true);
    if (loader.joinable()) loader.join();

    const eh::LoopReport r = loop.report();
    const eh::LoopStatus& st = loop.status();
    const double late_pct = r.steps ? 100.0 * static_cast<double>(r.late) / static_cast<double>(r.steps) : 0.0;
    state.counters["steps"] = static_cast<double>(r.steps);
    state.counters["err_p50_us"] = us(r.period_error.p50_ns);
    state.counters["err_p90_us"] = us(r.period_error.p90_ns);
    state.counters["err_p99_us"] = us(r.period_error.p99_ns);
    state.counters["err_p999_us"] = us(r.period_error.p999_ns);
    state.counters["err_max_us"] = us(r.period_error.max_ns);
    state.counters["compute_p99_us"] = us(r.compute.p99_ns);
    state.counters["overruns"] = static_cast<double>(r.overruns);
    state.counters["late_gt_1ms"] = static_cast<double>(r.late);
    state.counters["late_pct"] = late_pct;
    state.counters["fifo"] = st.fifo ? 1 : 0;
    state.counters["pinned"] = st.pinned ? 1 : 0;

    if (real) {
      state.counters["contacts_mean"] = static_cast<double>(stepper.contacts_sum) / static_cast<double>(std::max<std::uint64_t>(r.steps, 1));
      state.counters["contacts_max"] = stepper.contacts_max;
      state.counters["pressed_contacts_mean"] = stepper.pressed_steps ? static_cast<double>(stepper.pressed_contacts_sum) / static_cast<double>(stepper.pressed_steps) : 0.0;
      state.counters["stepper_fault_steps"] = static_cast<double>(stepper.faults);
      // The step's own slow paths (read after loop.stop(): the loop thread is joined).
      state.counters["rod_substep_retries"] = static_cast<double>(stepper.state().rod.counters.substep_retries);
      state.counters["rod_regularised"] = static_cast<double>(stepper.state().rod.counters.regularised);
      state.counters["contact_corrections"] = static_cast<double>(stepper.state().corrections);
    }
    std::printf("\nhaptic loop soak: %.0f Hz for %.1f s, load thread %s, tick %s\n", g_opt.rate_hz, g_opt.duration_s,
                g_opt.load ? "on" : "off",
                real ? "real pipeline + endo::step (small renal phantom, 200-node wire, pressed into the branch)"
                     : (std::to_string(g_opt.work_us) + " us of spinning").c_str());
    if (real)
      std::printf("  contacts per step: mean %.1f, max %d; pressed phase (%ld steps): mean %.1f, min %d; steps with a stepper fault %ld\n",
                  static_cast<double>(stepper.contacts_sum) / static_cast<double>(std::max<std::uint64_t>(r.steps, 1)),
                  stepper.contacts_max, stepper.pressed_steps,
                  stepper.pressed_steps ? static_cast<double>(stepper.pressed_contacts_sum) / static_cast<double>(stepper.pressed_steps) : 0.0,
                  stepper.pressed_steps ? stepper.pressed_contacts_min : 0, stepper.faults);
    std::printf("  realtime: timer slack %s, SCHED_FIFO %s, pinned to CPU %d %s\n", st.timer_slack_set ? "1 ns" : "unset",
                st.fifo ? "yes" : "no", g_opt.cpu, st.pinned ? "yes" : "no");
    if (st.warnings[0]) std::printf("  warnings: %s\n", st.warnings);
    std::printf("  steps %llu, overruns (> 1 period late) %llu, skipped periods %llu, late > 1 ms %llu (%.4f %%)\n",
                static_cast<unsigned long long>(r.steps), static_cast<unsigned long long>(r.overruns),
                static_cast<unsigned long long>(r.skipped_periods), static_cast<unsigned long long>(r.late), late_pct);
    std::printf("  period error us: p50 %.1f p90 %.1f p99 %.1f p99.9 %.1f max %.1f mean %.2f\n", us(r.period_error.p50_ns),
                us(r.period_error.p90_ns), us(r.period_error.p99_ns), us(r.period_error.p999_ns),
                us(r.period_error.max_ns), r.period_error.mean_ns * 1e-3);
    std::printf("  compute us:      p50 %.1f p99 %.1f max %.1f\n", us(r.compute.p50_ns), us(r.compute.p99_ns),
                us(r.compute.max_ns));
    std::sort(events.begin(), events.end(), [](const eh::LoopEvent& a, const eh::LoopEvent& b) {
      return a.start_ns - a.deadline_ns > b.start_ns - b.deadline_ns;
    });
    std::printf("  overrun records %zu (dropped %llu); largest stalls ms:", events.size(),
                static_cast<unsigned long long>(r.events_dropped));
    for (std::size_t i = 0; i < std::min<std::size_t>(10, events.size()); ++i) {
      std::printf(" %.1f", static_cast<double>(events[i].start_ns - events[i].deadline_ns) * 1e-6);
    }
    std::printf("\n");
  }
}
BENCHMARK(BM_HapticLoopSoak)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

void BM_SpscRingPushPop(benchmark::State& state) {
  eh::SpscRing<std::uint64_t, 1024> ring;
  std::uint64_t i = 0, v = 0;
  for (auto _ : state) {
    ring.try_push(i++);
    ring.try_pop(v);
    benchmark::DoNotOptimize(v);
  }
}
BENCHMARK(BM_SpscRingPushPop);

void BM_TripleBufferPublish(benchmark::State& state) {
  struct Snap {
    double values[64];
  };
  eh::TripleBuffer<Snap> tb;
  double x = 0.0;
  for (auto _ : state) {
    tb.write_buffer().values[0] = x;
    x += 1.0;
    tb.publish();
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_TripleBufferPublish);

void BM_TimingHistogramAdd(benchmark::State& state) {
  eh::TimingHistogram h;
  std::int64_t v = 12345;
  for (auto _ : state) {
    h.add(v);
    v = (v * 1103515245 + 12345) & 0xffffff;
  }
  benchmark::DoNotOptimize(h.count());
}
BENCHMARK(BM_TimingHistogramAdd);

bool take(const char* arg, const char* name, std::string& value) {
  const std::size_t n = std::strlen(name);
  if (std::strncmp(arg, name, n) != 0 || arg[n] != '=') return false;
  value = arg + n + 1;
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<char*> rest{argv[0]};
  for (int i = 1; i < argc; ++i) {
    std::string v;
    if (take(argv[i], "--duration_s", v)) g_opt.duration_s = std::atof(v.c_str());
    else if (take(argv[i], "--rate_hz", v)) g_opt.rate_hz = std::atof(v.c_str());
    else if (take(argv[i], "--load", v)) g_opt.load = std::atoi(v.c_str()) != 0;
    else if (take(argv[i], "--cpu", v)) g_opt.cpu = std::atoi(v.c_str());
    else if (take(argv[i], "--fifo_priority", v)) g_opt.fifo_priority = std::atoi(v.c_str());
    else if (take(argv[i], "--work_us", v)) g_opt.work_us = std::atof(v.c_str());
    else if (take(argv[i], "--step", v)) g_opt.step = v;
    else rest.push_back(argv[i]);
  }
  if (!(g_opt.duration_s > 0) || !(g_opt.rate_hz > 0) || g_opt.work_us < 0 ||
      (g_opt.step != "renal" && g_opt.step != "none")) {
    std::fprintf(stderr, "bench_haptic_loop: bad --duration_s / --rate_hz / --work_us / --step (renal|none)\n");
    return 2;
  }
  int n = static_cast<int>(rest.size());
  benchmark::Initialize(&n, rest.data());
  if (benchmark::ReportUnrecognizedArguments(n, rest.data())) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
