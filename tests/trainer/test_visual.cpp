// The visual thread (trainer/visual.h): frames equal the renderer's own frames
// of the published snapshot, rendering only on change (new snapshot, camera
// command, key frame), the PNG and key-frame sinks, a clear error without EGL,
// and an allocation-free publish on the haptic side.
//
// Waits poll the thread's counters with a generous bound (no timing is
// asserted: the assertions are about what was rendered, not when).
#include "trainer/visual.h"

#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <functional>
#include <limits>
#include <mutex>
#include <string>
#include <vector>
#include <thread>

#include "engine/anatomy/marching_cubes.h"
#include "engine/anatomy/phantom.h"
#include "engine/error.h"
#include "trainer/snapshot.h"
#include "tests/render/render_fixtures.h"

#include "tests/allocation_counter.h"

using endo::test_support::heap_allocations;

namespace endo::trainer {
namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

// LP_NUM_THREADS before any thread exists (render.h): the visual threads below
// then only read it.
const bool kLlvmpipeThreadsSet = (render::set_llvmpipe_threads_env(1), true);

bool wait_for(const std::function<bool()>& done, int max_ms = 60'000) {
  for (int t = 0; t < max_ms; t += 5) {
    if (done()) return true;
    usleep(5'000);
  }
  return done();
}

struct World {
  std::shared_ptr<const render::Scene> scene = render::testing::sphere_scene(Eigen::Vector3d::Zero(), 8e-3, 1e-3);
  render::RenderSnapshot snapshot;
  World() {
    snapshot.wire_nodes = {{-6e-3, 0, 0}, {-2e-3, 0, 1e-3}, {2e-3, 0, 0}, {5e-3, 1e-3, 0}};
    snapshot.radiopaque_tip_nodes = 1;
    snapshot.contrast_on = true;
    snapshot.frame_index = 9;
    snapshot.carm.detector_width_m = 0.06;
    snapshot.carm.detector_height_m = 0.045;
    snapshot.contacts = {{{5e-3, 1e-3, 0}, {0, 0.3, 0}}};
    snapshot.wall = {{3, Eigen::Vector3d(0, 0, 5e-4)}};
  }
};

VisualParams small_params() {
  VisualParams p;
  p.rate_hz = 100.0;
  p.width = 64;
  p.height = 48;
  p.camera.distance_m = 0.05;
  p.fluoro_settings.photons_per_pixel = 500;
  return p;
}

render::RenderSnapshot prototype_like(const render::RenderSnapshot& s) {
  render::RenderSnapshot p;
  p.wire_nodes.reserve(s.wire_nodes.size());
  p.contacts.reserve(s.contacts.size());
  p.wall.reserve(s.wall.size());
  return p;
}

TEST(VisualThread, PulsedFluoroscopyHoldsTheLastImageBetweenPulsesAndWithThePedalUp) {
  // 8 pulses/s by the snapshots' simulated time (times exact in binary); the 3D view every rendered tick.
  World w;
  VisualParams params = small_params();
  params.fluoro_pulse_hz = 8.0;
  VisualThread v(w.scene, prototype_like(w.snapshot), params);
  ASSERT_TRUE(v.start()) << v.error();
  std::uint64_t expected = 0;
  // Publishes a snapshot at simulated time t with fluoroscopy time f and
  // returns (fluoroscopy images, 3D images) once the thread has rendered it
  // (`ticks` rendering ticks: the first snapshot's also shows its CT
  // background when that is ready, a forced fluoroscopy image).
  auto at = [&](double t, double f, int ticks = 1) {
    v.write_snapshot() = w.snapshot;
    v.write_snapshot().time_s = t;
    v.write_snapshot().fluoro_time_s = f;
    v.write_snapshot().frame_index = static_cast<std::uint64_t>(std::llround(t * 1000));
    v.publish();
    expected += static_cast<std::uint64_t>(ticks);
    EXPECT_TRUE(wait_for([&] { return v.stats().frames_rendered == expected; })) << v.stats().last_error;
    const VisualStats st = v.stats();
    return std::pair<std::uint64_t, std::uint64_t>(st.fluoro_frames, st.view3d_frames);
  };
  using P = std::pair<std::uint64_t, std::uint64_t>;
  EXPECT_EQ(at(0.0, 0.0, 2), P(2, 2));  // the first image, then with its background; next pulse due at 0.125 s
  const std::uint64_t first = v.latest(VisualView::Fluoro).sequence;
  EXPECT_EQ(at(0.0625, 0.0625), P(2, 3));  // pedal down, before the pulse: held
  EXPECT_EQ(v.latest(VisualView::Fluoro).sequence, first);
  EXPECT_EQ(at(0.125, 0.125), P(3, 4));  // the pulse; next at 0.25 s
  EXPECT_EQ(at(0.3125, 0.125), P(3, 5));  // past it, but the pedal is up: last-image hold
  EXPECT_EQ(at(0.375, 0.1875), P(4, 6));  // pedal down again: a pulse now, the train anew (next at 0.5 s)
  EXPECT_EQ(at(0.4375, 0.25), P(4, 7));
  EXPECT_EQ(at(0.5, 0.3125), P(5, 8));
  EXPECT_EQ(at(0.5625, 0.375), P(5, 9));  // the cadence: next at 0.625 s
  EXPECT_EQ(at(0.625, 0.4375), P(6, 10));
  // A key frame asked for gets a fluoroscopy image of the moment, pulse or not.
  ASSERT_TRUE(v.send(VisualCommand::key_frame(5)));
  ++expected;
  ASSERT_TRUE(wait_for([&] { return v.stats().frames_rendered == expected; }));
  EXPECT_EQ(v.stats().fluoro_frames, 7u);
  v.stop();
  const VisualStats st = v.stats();
  EXPECT_EQ(st.ticks, st.frames_rendered + st.frames_skipped);
  EXPECT_NE(visual_stats_json(st).find("\"fluoro_frames\": 7, \"view3d_frames\": 11,"), std::string::npos)
      << visual_stats_json(st);
}

TEST(VisualThread, RejectsABadPulseRate) {
  World w;
  for (double hz : {-1.0, 241.0, std::numeric_limits<double>::quiet_NaN()}) {
    VisualParams params = small_params();
    params.fluoro_pulse_hz = hz;
    EXPECT_THROW(VisualThread(w.scene, prototype_like(w.snapshot), params), InputError) << hz;
  }
}

TEST(VisualThread, FramesAreTheRenderersFramesOfThePublishedSnapshot) {
  World w;
  VisualParams params = small_params();
  VisualThread v(w.scene, prototype_like(w.snapshot), params);
  ASSERT_TRUE(v.start()) << v.error();
  EXPECT_NE(v.gl_renderer(), "");
  EXPECT_EQ(v.latest_png(VisualView::Fluoro), nullptr);
  EXPECT_EQ(v.latest(VisualView::Fluoro).sequence, 0u);
  w.snapshot.time_s = 2.5;
  w.snapshot.feedback_force_n = -0.75;
  w.snapshot.tip_grade = anatomy::Grade::Warning;
  w.snapshot.fluoro_time_s = 12.0;
  v.write_snapshot() = w.snapshot;
  v.publish();
  ASSERT_TRUE(wait_for([&] { return v.stats().frames_rendered >= 1; })) << v.stats().last_error;
  // The first frame starts the asynchronous background (none shown meanwhile: a new
  // size); the tick after the worker is done renders again with it.
  ASSERT_TRUE(wait_for([&] { return v.stats().frames_rendered >= 2; }));
  const auto fluoro = v.latest_png(VisualView::Fluoro);
  const auto view = v.latest_png(VisualView::View3d);
  ASSERT_NE(fluoro, nullptr);
  ASSERT_NE(view, nullptr);
  // latest(): the view's frames counted (one per rendered tick, ≥ the 2 above),
  // with the numbers of the snapshot they show.
  const VisualLatest info = v.latest(VisualView::Fluoro);
  ASSERT_NE(info.frame, nullptr);
  EXPECT_GE(info.sequence, 2u);
  EXPECT_EQ(info.time_s, 2.5);
  EXPECT_EQ(info.feedback_force_n, -0.75);
  EXPECT_EQ(info.tip_grade, anatomy::Grade::Warning);
  EXPECT_EQ(info.fluoro_time_s, 12.0);
  EXPECT_TRUE(info.contrast_on);
  EXPECT_GE(v.latest(VisualView::View3d).sequence, 2u);
  // The same frames from a renderer of our own.
  render::Renderer r(w.scene);
  render::RenderSnapshot s = w.snapshot;
  s.carm.pixels_u = params.width;
  s.carm.pixels_v = params.height;
  render::OrbitCamera cam = params.camera;
  cam.width = params.width;
  cam.height = params.height;
  // The raw latest frame and its on-demand PNG agree; asking again returns the same bytes.
  EXPECT_EQ(v.latest_frame(VisualView::Fluoro)->rgba, render::decode_png(*fluoro).rgba);
  EXPECT_EQ(v.latest_png(VisualView::Fluoro), fluoro);
  const render::Frame f = render::decode_png(*fluoro);
  EXPECT_EQ(f.width, 64);
  EXPECT_EQ(f.height, 48);
  EXPECT_EQ(f.rgba, r.render_fluoro(s, params.fluoro_settings).rgba);
  EXPECT_EQ(render::decode_png(*view).rgba, r.render_3d(s, cam, params.view3d_settings).rgba);
  v.stop();
  EXPECT_FALSE(v.running());
  const VisualStats st = v.stats();
  EXPECT_EQ(st.errors, 0u) << st.last_error;
  EXPECT_EQ(st.snapshots_taken, 1u);
  EXPECT_EQ(st.frames_rendered, 2u);  // the snapshot, then its background
  EXPECT_EQ(st.render.count, st.frames_rendered);
  EXPECT_EQ(st.ticks, st.frames_rendered + st.frames_skipped);
}

// The session's fluoroscopy background (VisualParams::background_ct): a coarse
// renal phantom whose scene has no CT; the CT arrives from the worker.
struct RenalWorld {
  anatomy::AnatomySource source;
  anatomy::Phantom phantom;  // the source's phantom at supersampling 1 (scenario_background_ct's)
  std::shared_ptr<const render::Scene> scene;  // lumen only, no CT
  render::RenderSnapshot snapshot;
  RenalWorld() {
    anatomy::PhantomParams p;
    p.spacing = Eigen::Vector3d::Constant(2e-3);
    p = anatomy::cropped_phantom_params(p, 10e-3);
    p.supersampling = 1;
    source.kind = anatomy::AnatomySourceKind::Phantom;
    source.phantom = p;
    phantom = anatomy::make_phantom(p);
    scene = std::make_shared<const render::Scene>(render::make_scene(
        anatomy::marching_cubes(phantom.truth_mask), anatomy::Volume{}, anatomy::Mask{}, anatomy::CenterlineGraph{}, {}));
    snapshot.wire_nodes = render::testing::wire_along_centerline(phantom, 0.12, 8);
    snapshot.radiopaque_tip_nodes = 3;
    snapshot.carm.detector_width_m = 0.40;
    snapshot.carm.detector_height_m = 0.30;
    const auto b = anatomy::bounds(scene->lumen);
    snapshot.carm.isocenter = 0.5 * (b[0] + b[1]);
  }
  // A point inside a vertebral body (cancellous bone) on the midline near the
  // isocentre's height, and one 60 mm to the patient's left of it (soft tissue).
  std::pair<Eigen::Vector3d, Eigen::Vector3d> spine_and_lateral() const {
    for (double dz = 0.0; dz < 0.05; dz += 1e-3)
      for (double y = -0.05; y < 0.15; y += 1e-3) {
        const Eigen::Vector3d q(0.0, y, snapshot.carm.isocenter.z() + dz);
        if (anatomy::phantom_background_tissue(anatomy::PhantomKind::Renal, q) == anatomy::Tissue::Cancellous)
          return {q, q + Eigen::Vector3d(0.06, 0, 0)};
      }
    ADD_FAILURE() << "no vertebral body found";
    return {};
  }
};

VisualParams fluoro_only_params() {
  VisualParams p;
  p.rate_hz = 100.0;
  p.width = 128;
  p.height = 96;
  p.view3d = false;
  p.fluoro_settings.photons_per_pixel = 0;  // noise off: grey levels are exact
  p.fluoro_settings.hud = false;
  return p;
}

int grey_at(const render::Frame& f, const render::CArm& c, const Eigen::Vector3d& p) {
  const auto px = render::project_to_pixel(c, p);
  EXPECT_TRUE(px.has_value());
  if (!px) return -1;
  const int col = static_cast<int>(std::lround(px->x())), row = static_cast<int>(std::lround(px->y()));
  return f.rgba[(static_cast<std::size_t>(row) * static_cast<std::size_t>(f.width) + static_cast<std::size_t>(col)) * 4];
}

TEST(VisualThread, BackgroundCtArrivesFromTheWorkerAndShowsTheSpine) {
  RenalWorld w;
  VisualParams params = fluoro_only_params();
  params.background_ct = [src = w.source](const std::atomic<bool>& c) { return scenario_background_ct(src, 40.0, &c); };
  VisualThread v(w.scene, prototype_like(w.snapshot), params);
  ASSERT_TRUE(v.start()) << v.error();
  v.write_snapshot() = w.snapshot;
  v.publish();
  ASSERT_TRUE(wait_for([&] { return v.stats().fluoro_frames_with_background >= 1; })) << v.stats().last_error;
  const VisualStats st = v.stats();
  EXPECT_TRUE(st.background_ct_done);
  EXPECT_EQ(st.background_ct_error, "");
  EXPECT_GT(st.background_ct_seconds, 0.0);
  const auto frame = v.latest_frame(VisualView::Fluoro);
  v.stop();
  ASSERT_NE(frame, nullptr);
  // Exactly the frame of a renderer whose scene holds that CT from the start.
  render::RenderSnapshot s = w.snapshot;
  s.carm.pixels_u = params.width;
  s.carm.pixels_v = params.height;
  render::Renderer r(std::make_shared<const render::Scene>(
      render::make_scene(w.scene->lumen, scenario_background_ct(w.source), anatomy::Mask{}, anatomy::CenterlineGraph{}, {})));
  render::FluoroSettings fs = params.fluoro_settings;
  fs.background_async = false;
  EXPECT_EQ(frame->rgba, r.render_fluoro(s, fs).rgba);
  // Bone attenuates more than soft tissue: the spine is darker (fluoroscopy: dark = attenuating).
  const auto [spine, lateral] = w.spine_and_lateral();
  const int g_spine = grey_at(*frame, s.carm, spine), g_lateral = grey_at(*frame, s.carm, lateral);
  EXPECT_LT(g_spine + 20, g_lateral) << "spine " << g_spine << ", soft tissue " << g_lateral;
}

TEST(VisualThread, WithoutCtTheFluoroscopyHasNoBackground) {
  // render.h: no CT → L_ct = 0 everywhere and the window [−0.025, 0.25] (span 0.5),
  // so away from wire and vessel every pixel is (0.25 − 0)/0.275 → 232 of 255.
  RenalWorld w;
  // 0: no background_ct; 1: it throws; 2: it returns an empty volume (a
  // Surface source's): no CT, neither done nor an error.
  for (int failing = 0; failing < 3; ++failing) {
    VisualParams params = fluoro_only_params();
    std::atomic<bool> called{false};
    if (failing == 1)
      params.background_ct = [](const std::atomic<bool>&) -> anatomy::Volume {
        throw InputError("ct.nrrd", "no such file", "a CT volume");
      };
    if (failing == 2)
      params.background_ct = [&called](const std::atomic<bool>&) {
        called = true;
        return anatomy::Volume{};
      };
    VisualThread v(w.scene, prototype_like(w.snapshot), params);
    ASSERT_TRUE(v.start()) << v.error();
    v.write_snapshot() = w.snapshot;
    v.publish();
    ASSERT_TRUE(wait_for([&] { return v.stats().frames_rendered >= 2 && (failing != 1 || !v.stats().background_ct_error.empty()); }));
    if (failing == 2) {
      // The worker's result is looked at by the tick after it finished: two more frames.
      ASSERT_TRUE(wait_for([&] { return called.load(); }));
      const std::uint64_t after = v.stats().ticks;
      ASSERT_TRUE(wait_for([&] { return v.stats().ticks >= after + 3; }));
      v.send(VisualCommand::key_frame(1));  // a key frame request: one more rendered frame after the result was seen
      const std::uint64_t rendered = v.stats().frames_rendered;
      ASSERT_TRUE(wait_for([&] { return v.stats().frames_rendered > rendered; }));
    }
    const auto frame = v.latest_frame(VisualView::Fluoro);
    v.stop();
    const VisualStats st = v.stats();
    EXPECT_EQ(st.fluoro_frames_with_background, 0u);
    EXPECT_FALSE(st.background_ct_done);
    EXPECT_EQ(st.background_ct_requested, failing != 0);
    if (failing == 1) {
      EXPECT_NE(st.background_ct_error.find("ct.nrrd"), std::string::npos) << st.background_ct_error;
    } else {
      EXPECT_EQ(st.background_ct_error, "");
    }
    render::CArm c = w.snapshot.carm;
    c.pixels_u = params.width;
    c.pixels_v = params.height;
    const auto [spine, lateral] = w.spine_and_lateral();
    EXPECT_EQ(grey_at(*frame, c, spine), 232);
    EXPECT_EQ(grey_at(*frame, c, lateral), 232);
  }
}

// stop() raises the worker's cancel flag: a background_ct that runs until it
// is cancelled ends, and what it returns then is not installed.
TEST(VisualThread, StopCancelsTheBackgroundCtWorker) {
  RenalWorld w;
  VisualParams params = fluoro_only_params();
  std::atomic<bool> entered{false}, saw_cancel{false};
  params.background_ct = [&](const std::atomic<bool>& cancelled) {
    entered = true;
    for (int i = 0; i < 60'000 && !cancelled.load(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    saw_cancel = cancelled.load();
    anatomy::Volume ct;  // a valid 2³ CT: it would be installed were it not cancelled
    ct.geometry.size = {2, 2, 2};
    ct.voxels.assign(8, 1000.0f);
    return ct;
  };
  VisualThread v(w.scene, prototype_like(w.snapshot), params);
  ASSERT_TRUE(v.start()) << v.error();
  v.write_snapshot() = w.snapshot;
  v.publish();
  ASSERT_TRUE(wait_for([&] { return entered.load() && v.stats().frames_rendered >= 1; }));
  v.stop();
  EXPECT_TRUE(saw_cancel.load());
  const VisualStats st = v.stats();
  EXPECT_TRUE(st.background_ct_requested);
  EXPECT_FALSE(st.background_ct_done);
  EXPECT_EQ(st.background_ct_error, "");
  EXPECT_EQ(st.fluoro_frames_with_background, 0u);
}

TEST(VisualThread, RendersOnlyWhenSomethingChanged) {
  World w;
  VisualParams params = small_params();
  params.fluoro = false;  // the 3D view only: no background worker involved
  std::mutex m;
  std::vector<std::int64_t> keys;
  params.on_key_frame = [&](VisualView view, std::int64_t id, const render::Frame& f) {
    std::lock_guard<std::mutex> lock(m);
    EXPECT_EQ(view, VisualView::View3d);
    EXPECT_EQ(f.width, 64);
    keys.push_back(id);
  };
  const std::string dir = ::testing::TempDir() + "/visual_pngs_" + std::to_string(getpid());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  params.png_dir = dir;
  VisualThread v(w.scene, prototype_like(w.snapshot), params);
  ASSERT_TRUE(v.start()) << v.error();
  // Nothing published: nothing rendered however many ticks pass.
  ASSERT_TRUE(wait_for([&] { return v.stats().ticks >= 5; }));
  EXPECT_EQ(v.stats().frames_rendered, 0u);
  v.write_snapshot() = w.snapshot;
  v.publish();
  ASSERT_TRUE(wait_for([&] { return v.stats().frames_rendered == 1; }));
  // No news for ten ticks: skipped, not rendered.
  const std::uint64_t t0 = v.stats().ticks;
  ASSERT_TRUE(wait_for([&] { return v.stats().ticks >= t0 + 10; }));
  EXPECT_EQ(v.stats().frames_rendered, 1u);
  const auto before = v.latest_png(VisualView::View3d);
  // A camera command re-renders the same snapshot from the new angle.
  ASSERT_TRUE(v.send(VisualCommand::orbit(90 * kDeg, 20 * kDeg)));
  ASSERT_TRUE(wait_for([&] { return v.stats().frames_rendered == 2; }));
  const auto after = v.latest_png(VisualView::View3d);
  ASSERT_NE(after, nullptr);
  EXPECT_NE(*before, *after);
  render::Renderer r(w.scene);
  render::OrbitCamera cam = params.camera;
  cam.width = 64;
  cam.height = 48;
  cam.azimuth_rad = 90 * kDeg;
  cam.elevation_rad = 20 * kDeg;
  render::RenderSnapshot s = w.snapshot;
  EXPECT_EQ(render::decode_png(*after).rgba, r.render_3d(s, cam, params.view3d_settings).rgba);
  // A key frame request renders once more and reaches the callback with its id.
  ASSERT_TRUE(v.send(VisualCommand::key_frame(77)));
  ASSERT_TRUE(wait_for([&] { return v.stats().frames_rendered == 3; }));
  // A new snapshot renders again.
  v.write_snapshot() = w.snapshot;
  v.write_snapshot().wire_nodes.back() += Eigen::Vector3d(0, 0, 1e-3);
  v.publish();
  ASSERT_TRUE(wait_for([&] { return v.stats().frames_rendered == 4; }));
  v.stop();
  {
    std::lock_guard<std::mutex> lock(m);
    EXPECT_EQ(keys, std::vector<std::int64_t>{77});
  }
  const VisualStats st = v.stats();
  EXPECT_EQ(st.frames_rendered, 4u);
  EXPECT_EQ(st.snapshots_taken, 2u);
  EXPECT_EQ(st.ticks, st.frames_rendered + st.frames_skipped);
  // One numbered PNG per rendered frame.
  for (int i = 1; i <= 4; ++i) {
    const std::string path = dir + "/view3d_00000" + std::to_string(i) + ".png";
    ASSERT_TRUE(std::filesystem::exists(path)) << path;
    EXPECT_EQ(render::read_png(path).width, 64);
  }
  EXPECT_FALSE(std::filesystem::exists(dir + "/view3d_000005.png"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/fluoro_000001.png"));
  std::filesystem::remove_all(dir);
}

// A tick that fails (here the PNG sink: its folder was removed after the
// thread was made) fails the key-frame requests pending in it: each gets
// on_key_frame_failed once with the error (not again in the ticks that retry
// the frame), none a frame; a later request gets its frame.
TEST(VisualThread, ARenderErrorFailsThePendingKeyFrames) {
  World w;
  VisualParams params = small_params();
  params.fluoro = false;
  std::mutex m;
  std::vector<std::int64_t> keys, failed;
  std::vector<std::string> errors;
  params.on_key_frame = [&](VisualView, std::int64_t id, const render::Frame&) {
    std::lock_guard<std::mutex> lock(m);
    keys.push_back(id);
  };
  params.on_key_frame_failed = [&](std::int64_t id, const std::string& error) {
    std::lock_guard<std::mutex> lock(m);
    failed.push_back(id);
    errors.push_back(error);
  };
  const std::string dir = ::testing::TempDir() + "/visual_keyfail_" + std::to_string(getpid());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  params.png_dir = dir;
  VisualThread v(w.scene, prototype_like(w.snapshot), params);
  ASSERT_TRUE(v.start()) << v.error();
  std::filesystem::remove_all(dir);  // the PNG sink will fail
  ASSERT_TRUE(v.send(VisualCommand::key_frame(5)));
  ASSERT_TRUE(v.send(VisualCommand::key_frame(6)));
  ASSERT_TRUE(wait_for([&] { return v.stats().ticks >= 3; }));  // the requests are pending (nothing to render yet)
  v.write_snapshot() = w.snapshot;
  v.publish();
  ASSERT_TRUE(wait_for([&] { return v.stats().errors >= 1; }));
  const std::uint64_t t0 = v.stats().ticks;
  ASSERT_TRUE(wait_for([&] { return v.stats().ticks >= t0 + 10; }));  // (the camera's first frame is retried)
  {
    std::lock_guard<std::mutex> lock(m);
    EXPECT_TRUE(keys.empty());
    EXPECT_EQ(failed, (std::vector<std::int64_t>{5, 6}));
    ASSERT_EQ(errors.size(), 2u);
    EXPECT_NE(errors[0].find(dir + "/view3d_000001.png"), std::string::npos) << errors[0];
    EXPECT_EQ(errors[1], errors[0]);
  }
  // The sink back: the next request is answered with its frame.
  std::filesystem::create_directories(dir);
  ASSERT_TRUE(v.send(VisualCommand::key_frame(7)));
  ASSERT_TRUE(wait_for([&] {
    std::lock_guard<std::mutex> lock(m);
    return !keys.empty();
  }));
  v.stop();
  {
    std::lock_guard<std::mutex> lock(m);
    EXPECT_EQ(keys, std::vector<std::int64_t>{7});
    EXPECT_EQ(failed.size(), 2u);
  }
  std::filesystem::remove_all(dir);
}

TEST(VisualThread, NoEglIsAClearErrorAndNoThread) {
  World w;
  VisualParams params = small_params();
  params.context.platform = render::EglPlatform::Device;
  params.context.device_index = 99;
  VisualThread v(w.scene, prototype_like(w.snapshot), params);
  EXPECT_FALSE(v.start());
  EXPECT_FALSE(v.running());
  EXPECT_NE(v.error().find("no rendering"), std::string::npos) << v.error();
  EXPECT_NE(v.error().find("EGL"), std::string::npos) << v.error();
  // The haptic side can keep publishing into it.
  v.write_snapshot() = w.snapshot;
  v.publish();
  v.stop();
}

TEST(VisualThread, BadParamsAreRejected) {
  World w;
  VisualParams p = small_params();
  p.rate_hz = 0;
  EXPECT_THROW({ VisualThread t(w.scene, w.snapshot, p); }, InputError);
  p = small_params();
  p.width = 0;
  EXPECT_THROW({ VisualThread t(w.scene, w.snapshot, p); }, InputError);
  p = small_params();
  p.fluoro = p.view3d = false;
  EXPECT_THROW({ VisualThread t(w.scene, w.snapshot, p); }, InputError);
  p = small_params();
  p.png_dir = "/nonexistent/visual/dir";
  EXPECT_THROW({ VisualThread t(w.scene, w.snapshot, p); }, InputError);
  EXPECT_THROW({ VisualThread t(nullptr, w.snapshot, small_params()); }, InputError);
}

TEST(VisualThread, HapticSidePublishAllocatesNothing) {
  World w;
  // A prepared prototype: empty, with room (what prepare_render_snapshot makes).
  render::RenderSnapshot proto;
  proto.wire_nodes.reserve(8);
  proto.contacts.reserve(4);
  proto.wall.reserve(12);
  VisualThread v(w.scene, proto, small_params());  // not started
  const long before = heap_allocations();
  for (int i = 0; i < 1000; ++i) {
    render::RenderSnapshot& s = v.write_snapshot();
    s.wire_nodes.assign(w.snapshot.wire_nodes.begin(), w.snapshot.wire_nodes.begin() + 1 + i % 4);  // within capacity
    s.wall.assign(w.snapshot.wall.begin(), w.snapshot.wall.end());
    s.contacts.assign(w.snapshot.contacts.begin(), w.snapshot.contacts.end());
    s.frame_index = static_cast<std::uint64_t>(i);
    v.publish();
  }
  EXPECT_EQ(heap_allocations() - before, 0);
}

}  // namespace
}  // namespace endo::trainer
