// Isolation of the haptic thread from the visual thread (issue 5 acceptance):
// the haptic step's p99 in a 1 kHz FixedRateLoop pinned to CPU 1, with and
// without a VisualThread rendering both views at 30 Hz, 1024 × 768, on CPU 0
// (llvmpipe limited to one rasteriser thread, inheriting the pinning). Target:
// p99 with rendering ≤ 1.10 × p99 without.
//
// Haptic side: endo::step on the step fixtures' small renal model (151-node
// wire) oscillating ±0.5 mm around 45 mm of insertion, where the tip lies on
// the iliac wall (contacts every step), then fill_render_snapshot into the
// visual thread's triple buffer — the real haptic thread's work, in both
// configurations. The visual side renders the renal phantom's full lumen
// surface at 0.75 mm (~105k facets, the render bench's scene) with its CT
// background; the snapshot's wire and contacts come from the live state, its
// wall displacements are dropped (their vertex indices belong to the step
// model's decimated lumen, not to this surface).
//
// BM_IsolationPairs (the measurement): one VisualThread, started and warmed
// up once (GL context, scene, the C-arm background), one haptic state. A run
// is ENDO_ISOLATION_SECONDS (default 4) of the loop; "with rendering" the tick
// publishes its snapshot (the visual thread renders each new one at its 30 Hz),
// "without" it fills the same slot and does not publish (the visual thread
// wakes at 30 Hz, finds nothing new and skips: no frame is rendered). The same
// work on the haptic side, the same threads alive, only the rendering differs.
// ENDO_ISOLATION_PAIRS (default 16) pairs, interleaved ABBA (pair k runs
// without-then-with for even k, with-then-without for odd k) so a drift of the
// shared machine's load falls on both halves. Reported: per pair the p99
// ratio (with / without), their median, a bootstrap 95 % interval of the
// median (2000 resamples of the pairs, fixed seed), the fraction of pairs
// above 1.10, the medians of both p99s and the visual fps; the pair table on
// stderr.
//   ENDO_ISOLATION_PAIRS=24 ENDO_ISOLATION_SECONDS=4 build/h/bench/bench_visual_isolation
#include <benchmark/benchmark.h>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "engine/step.h"
#include "haptics/loop.h"
#include "tests/render/render_fixtures.h"
#include "tests/step/step_fixtures.h"
#include "trainer/snapshot.h"
#include "trainer/visual.h"

namespace {

using namespace endo;

struct HapticTick final : haptics::Tickable {
  const Model& model;
  State state;
  trainer::VisualThread& visual;
  trainer::SnapshotExtras extras;
  haptics::TimingHistogram step_ns, tick_ns;
  long contacts = 0;
  int i = 1;
  bool publish = true;  // false: fill the slot, do not publish (nothing for the visual thread to render)
  HapticTick(const Model& m, trainer::VisualThread& v) : model(m), state(make_state(m)), visual(v) {
    for (; i <= 2250; ++i) step(model, state, Input{0.02 * i * 1e-3, 0.0});  // to 45 mm: tip on the wall
  }
  void tick(const haptics::TickInfo&) noexcept override {
    const std::int64_t t0 = haptics::MonotonicClock::now_ns();
    const double d = 0.045 + 0.5e-3 * std::sin(2.0 * 3.14159265358979 * (i++) * 1e-3);
    const Output o = step(model, state, Input{d, 0.0});
    const std::int64_t t1 = haptics::MonotonicClock::now_ns();
    render::RenderSnapshot& s = visual.write_snapshot();
    trainer::fill_render_snapshot(model, state, o, extras, s);
    s.wall.clear();  // indices of the step model's lumen, not of the rendered surface
    if (publish) visual.publish();
    const std::int64_t t2 = haptics::MonotonicClock::now_ns();
    step_ns.add(t1 - t0);
    tick_ns.add(t2 - t0);
    contacts += o.contact_count;
  }
};

struct World {
  render::testing::PhantomScene ps;
  render::RenderSnapshot prototype;
  trainer::SnapshotExtras extras;
};

World& world() {
  static std::unique_ptr<World> w;
  if (w) return *w;
  w = std::make_unique<World>();
  setenv("LP_NUM_THREADS", "1", 1);  // before any thread of this program starts
  w->ps = render::testing::renal_scene(0.75e-3, true);
  trainer::prepare_render_snapshot(step_testing::renal_model(), w->prototype);
  render::CArm& c = w->extras.carm;
  c.detector_width_m = 0.40;
  c.detector_height_m = 0.30;
  c.primary_rad = 0.26;
  const auto b = anatomy::bounds(w->ps.scene->lumen);
  c.isocenter = 0.5 * (b[0] + b[1]);
  w->extras.contrast_on = true;
  return *w;
}

double env_number(const char* name, double fallback) {
  const char* v = std::getenv(name);
  if (!v || !*v) return fallback;
  char* end = nullptr;
  const double x = std::strtod(v, &end);
  return (end && *end == '\0' && x > 0) ? x : fallback;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

void BM_IsolationPairs(benchmark::State& bs) {
  const int pairs = static_cast<int>(env_number("ENDO_ISOLATION_PAIRS", 16));
  const double seconds = env_number("ENDO_ISOLATION_SECONDS", 4.0);
  World& w = world();
  const Model& model = step_testing::renal_model();
  trainer::VisualParams vp;
  vp.rate_hz = 30.0;
  vp.width = 1024;
  vp.height = 768;
  vp.cpu = 0;
  vp.camera.target = w.extras.carm.isocenter;
  vp.camera.azimuth_rad = 0.5;
  vp.camera.elevation_rad = 0.26;
  vp.camera.distance_m = 0.45;
  trainer::VisualThread visual(w.ps.scene, w.prototype, vp);
  HapticTick tick(model, visual);
  tick.extras = w.extras;
  if (!visual.start()) {
    bs.SkipWithError(visual.error().c_str());
    return;
  }
  {  // Warm up: first frames and the C-arm background (computed on the worker).
    render::RenderSnapshot& s = visual.write_snapshot();
    trainer::fill_render_snapshot(model, tick.state, Output{}, w.extras, s);
    s.wall.clear();
    visual.publish();
    sleep(3);
  }
  struct Run {
    double p50_us = 0, p99_us = 0, fps = 0;
    std::uint64_t late = 0;
  };
  auto run = [&](bool render) {
    tick.publish = render;
    tick.step_ns.clear();
    tick.tick_ns.clear();
    const trainer::VisualStats v0 = visual.stats();
    haptics::LoopConfig lc;
    lc.rate_hz = 1000.0;
    lc.cpu = 1;
    lc.max_steps = static_cast<std::uint64_t>(std::llround(seconds * 1000.0));
    haptics::MonotonicClock clock;
    haptics::FixedRateLoop<haptics::MonotonicClock> loop(tick, clock, lc);
    loop.start();
    while (loop.running()) usleep(20'000);
    loop.stop();
    usleep(100'000);  // the last frame of a render run finishes before the next run
    const trainer::VisualStats v1 = visual.stats();
    const auto st = haptics::summarize(tick.step_ns);
    const auto& status = loop.status();
    if (status.warnings[0]) std::fprintf(stderr, "loop: %s\n", status.warnings);
    Run r;
    r.p50_us = st.p50_ns * 1e-3;
    r.p99_us = st.p99_ns * 1e-3;
    r.late = loop.report().late;
    r.fps = static_cast<double>(v1.frames_rendered - v0.frames_rendered) / (static_cast<double>(loop.report().steps) * 1e-3);
    return r;
  };
  std::vector<double> ratio, p99_without, p99_with, fps;
  for (auto _ : bs) {
    std::fprintf(stderr, "pair  order     p50 without/with us   p99 without/with us   ratio   visual fps\n");
    for (int k = 0; k < pairs; ++k) {
      Run a, b;  // a without, b with rendering
      if (k % 2 == 0) {
        a = run(false);
        b = run(true);
      } else {
        b = run(true);
        a = run(false);
      }
      const double r = a.p99_us > 0 ? b.p99_us / a.p99_us : 0.0;
      ratio.push_back(r);
      p99_without.push_back(a.p99_us);
      p99_with.push_back(b.p99_us);
      fps.push_back(b.fps);
      std::fprintf(stderr, "%4d  %-8s  %8.0f / %-8.0f     %8.0f / %-8.0f     %5.2f   %5.1f\n", k + 1,
                   k % 2 == 0 ? "AB" : "BA", a.p50_us, b.p50_us, a.p99_us, b.p99_us, r, b.fps);
    }
  }
  visual.stop();
  // Bootstrap of the median ratio (Efron 1979): resample the pairs with replacement.
  std::mt19937_64 rng(12345);
  std::uniform_int_distribution<std::size_t> pick(0, ratio.size() - 1);
  std::vector<double> medians;
  for (int b = 0; b < 2000; ++b) {
    std::vector<double> sample(ratio.size());
    for (double& x : sample) x = ratio[pick(rng)];
    medians.push_back(median(std::move(sample)));
  }
  std::sort(medians.begin(), medians.end());
  const double over = static_cast<double>(std::count_if(ratio.begin(), ratio.end(), [](double x) { return x > 1.10; }));
  bs.counters["pairs"] = static_cast<double>(ratio.size());
  bs.counters["p99_ratio_median"] = median(ratio);
  bs.counters["p99_ratio_ci95_lo"] = medians[static_cast<std::size_t>(0.025 * medians.size())];
  bs.counters["p99_ratio_ci95_hi"] = medians[static_cast<std::size_t>(0.975 * medians.size()) - 1];
  bs.counters["pairs_over_1.10"] = over / static_cast<double>(ratio.size());
  bs.counters["p99_without_us"] = median(p99_without);
  bs.counters["p99_with_us"] = median(p99_with);
  bs.counters["visual_fps"] = median(fps);
  std::string sorted;
  std::sort(ratio.begin(), ratio.end());
  for (double x : ratio) sorted += " " + std::to_string(x).substr(0, 4);
  std::fprintf(stderr, "p99 ratios sorted:%s\n", sorted.c_str());
}

BENCHMARK(BM_IsolationPairs)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
