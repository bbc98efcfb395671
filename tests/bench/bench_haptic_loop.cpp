// Period accuracy of the 1 kHz haptic loop on the real clock (issue 4:
// "a 10-minute loop at 1 kHz with another thread loading the second core:
// period error percentiles and the overrun count; target <= 0.05 % of periods
// late by more than 1 ms"), plus micro-benchmarks of the state exchange.
//
// Usage: bench_haptic_loop [--duration_s=20] [--rate_hz=1000] [--load=1]
//                          [--cpu=1] [--fifo_priority=80] [--work_us=0]
//                          [google-benchmark flags]
// The soak is one benchmark iteration; its counters and a printed report give
// the percentiles (from the loop's fixed-bucket histograms: values are bucket
// upper edges, <= 3.1 % above the truth) and the overruns. Timing is measured
// here, never asserted in a unit test.
//
// Header-only use of haptics/ (loop.h, exchange.h, histogram.h) because the
// bench targets link endo_engine and benchmark only.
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
#include "haptics/histogram.h"
#include "haptics/loop.h"

namespace eh = endo::haptics;

namespace {

struct Options {
  double duration_s = 20.0;
  double rate_hz = 1000.0;
  bool load = true;
  int cpu = 1;
  int fifo_priority = 80;
  double work_us = 0.0;
} g_opt;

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
  for (auto _ : state) {
    WorkTick tick(static_cast<std::int64_t>(g_opt.work_us * 1e3));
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
      tick.snapshots.update();  // a reader, as the visual thread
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

    std::printf("\nhaptic loop soak: %.0f Hz for %.1f s, load thread %s, work %.0f us/step\n", g_opt.rate_hz,
                g_opt.duration_s, g_opt.load ? "on" : "off", g_opt.work_us);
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
    else rest.push_back(argv[i]);
  }
  if (!(g_opt.duration_s > 0) || !(g_opt.rate_hz > 0) || g_opt.work_us < 0) {
    std::fprintf(stderr, "bench_haptic_loop: bad --duration_s / --rate_hz / --work_us\n");
    return 2;
  }
  int n = static_cast<int>(rest.size());
  benchmark::Initialize(&n, rest.data());
  if (benchmark::ReportUnrecognizedArguments(n, rest.data())) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
