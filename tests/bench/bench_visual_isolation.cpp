// Isolation of the haptic thread from the visual thread (issue 5 acceptance):
// the haptic step's p50/p99 in a 1 kHz FixedRateLoop pinned to CPU 1, with and
// without a VisualThread rendering both views at 30 Hz, 1024 × 768, on CPU 0
// (llvmpipe limited to one rasteriser thread, inheriting the pinning). Target:
// p99 with rendering ≤ 1.10 × p99 without.
//
// Haptic side: endo::step on the step fixtures' small renal model (151-node
// wire) oscillating ±0.5 mm around 45 mm of insertion, where the tip lies on
// the iliac wall (contacts every step), then fill_render_snapshot into the
// visual thread's triple buffer and publish — the real haptic thread's work,
// in both configurations. The visual side renders the renal phantom's full
// lumen surface at 0.75 mm (~105k facets, the render bench's scene) with its
// CT background; the snapshot's wire and contacts come from the live state,
// its wall displacements are dropped (their vertex indices belong to the
// step model's decimated lumen, not to this surface).
//
// Runs alternate without rendering (Arg 0) and with it (Arg 1 fluoroscopy,
// 2 the 3D view, 3 both) so slow drifts of the shared machine's load hit
// both; each run is 8 s of loop (8000 steps).
// Counters: step_p50_us, step_p99_us, step_max_us, tick_p99_us (step + fill +
// publish), late (period error > 1 ms), visual_fps, and on the render runs
// p99_ratio against the previous run without rendering.
#include <benchmark/benchmark.h>

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <memory>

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
    visual.publish();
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
  setenv("LP_NUM_THREADS", "1", 1);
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

double baseline_p99_us = 0.0;

void BM_HapticStepIsolation(benchmark::State& bs) {
  const int views = static_cast<int>(bs.range(0));  // 0 none, 1 fluoroscopy, 2 3D view, 3 both
  const bool render = views != 0;
  World& w = world();
  const Model& model = step_testing::renal_model();
  trainer::VisualParams vp;
  vp.rate_hz = 30.0;
  vp.width = 1024;
  vp.height = 768;
  vp.cpu = 0;
  if (render) {  // without rendering the thread is built (its buffer takes the snapshots) but not started
    vp.fluoro = (views & 1) != 0;
    vp.view3d = (views & 2) != 0;
  }
  vp.camera.target = w.extras.carm.isocenter;
  vp.camera.azimuth_rad = 0.5;
  vp.camera.elevation_rad = 0.26;
  vp.camera.distance_m = 0.45;
  trainer::VisualThread visual(w.ps.scene, w.prototype, vp);
  HapticTick tick(model, visual);
  tick.extras = w.extras;
  if (render) {
    if (!visual.start()) {
      bs.SkipWithError(visual.error().c_str());
      return;
    }
    // Warm up: first frames and the C-arm background (computed on the worker).
    render::RenderSnapshot& s = visual.write_snapshot();
    trainer::fill_render_snapshot(model, tick.state, Output{}, w.extras, s);
    s.wall.clear();
    visual.publish();
    sleep(3);
  }
  const trainer::VisualStats v0 = visual.stats();
  haptics::LoopConfig lc;
  lc.rate_hz = 1000.0;
  lc.cpu = 1;
  lc.max_steps = 8000;
  haptics::MonotonicClock clock;
  haptics::FixedRateLoop<haptics::MonotonicClock> loop(tick, clock, lc);
  for (auto _ : bs) {
    loop.start();
    while (loop.running()) usleep(20'000);
    loop.stop();
  }
  const trainer::VisualStats v1 = visual.stats();
  visual.stop();
  const haptics::LoopReport rep = loop.report();
  const auto st = haptics::summarize(tick.step_ns), tk = haptics::summarize(tick.tick_ns);
  bs.counters["step_p50_us"] = st.p50_ns * 1e-3;
  bs.counters["step_p99_us"] = st.p99_ns * 1e-3;
  bs.counters["step_max_us"] = st.max_ns * 1e-3;
  bs.counters["tick_p99_us"] = tk.p99_ns * 1e-3;
  bs.counters["late"] = static_cast<double>(rep.late);
  bs.counters["contacts_per_step"] = static_cast<double>(tick.contacts) / static_cast<double>(st.count ? st.count : 1);
  bs.counters["visual_fps"] =
      static_cast<double>(v1.frames_rendered - v0.frames_rendered) / (static_cast<double>(rep.steps) * 1e-3);
  if (render) {
    bs.counters["frame_p50_ms"] = v1.render.p50_ns * 1e-6;
    bs.counters["frame_p99_ms"] = v1.render.p99_ns * 1e-6;
    if (baseline_p99_us > 0) bs.counters["p99_ratio"] = st.p99_ns * 1e-3 / baseline_p99_us;
  } else {
    baseline_p99_us = st.p99_ns * 1e-3;
  }
  const auto& status = loop.status();
  if (status.warnings[0]) std::fprintf(stderr, "loop: %s\n", status.warnings);
}

BENCHMARK(BM_HapticStepIsolation)
    ->Arg(0)->Arg(3)->Arg(0)->Arg(1)->Arg(0)->Arg(2)
    ->Arg(0)->Arg(3)->Arg(0)->Arg(3)->Arg(0)->Arg(3)->Arg(0)->Arg(3)
    ->Iterations(1)
    ->Unit(benchmark::kSecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
