// Frames per second of each view at 1024 × 768 on the renal phantom's lumen
// surface (~100k triangles, truth-mask marching cubes + Taubin), llvmpipe
// limited to one thread (issue 5 acceptance: target ≥ 30 each).
//
// The background CT projection is computed once per C-arm angle (setup, and
// timed separately in BM_FluoroBackground); the per-frame work is the vessel
// pass, the wire pass, the composite with noise, read-back and the HUD.
// ENDO_BENCH_RENDER_DIR=<dir> also writes one frame of each view there.
#include <benchmark/benchmark.h>

#include <time.h>

#include <cmath>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "engine/file_util.h"
#include "engine/render/jpeg.h"
#include "engine/render/render.h"
#include "tests/render/render_fixtures.h"

namespace {

using namespace endo::render;

constexpr double kDeg = 3.14159265358979323846 / 180.0;

// CPU time of the whole process (this thread, llvmpipe's rasteriser and any
// worker), s: per frame it is what one core must supply, whatever the load.
double process_cpu_s() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// The wire up the right iliac and the aorta into the left renal artery,
// `into_renal` (m) along it: every `stride`-th truth centerline point.
std::vector<Eigen::Vector3d> wire_into_left_renal(const endo::anatomy::Phantom& ph, double into_renal, int stride = 4) {
  const auto& br = ph.truth_centerline.branches;
  std::vector<Eigen::Vector3d> nodes;
  for (std::size_t i = 0; i < br[0].points.size(); i += static_cast<std::size_t>(stride)) nodes.push_back(br[0].points[i].position);
  const std::size_t ostium = static_cast<std::size_t>(br[4].parent_point);
  for (std::size_t i = 0; i <= ostium; i += static_cast<std::size_t>(stride)) nodes.push_back(br[1].points[i].position);
  for (std::size_t i = 0; i < br[4].points.size() && br[4].points[i].arclength <= into_renal; i += static_cast<std::size_t>(stride))
    nodes.push_back(br[4].points[i].position);
  return nodes;
}

struct World {
  testing::PhantomScene ps;
  std::unique_ptr<Renderer> renderer;
  RenderSnapshot snapshot;
  OrbitCamera camera;
};

World& world() {
  static std::unique_ptr<World> w;
  if (w) return *w;
  w = std::make_unique<World>();
  ContextParams cp;
  cp.llvmpipe_threads = 1;
  setenv("LP_NUM_THREADS", "1", 1);  // the bench's condition, whatever the caller's environment says
  // 0.75 mm voxels: the whole renal lumen at ~100k facets.
  w->ps = testing::renal_scene(0.75e-3, true);
  w->renderer = std::make_unique<Renderer>(w->ps.scene, cp);
  RenderSnapshot& s = w->snapshot;
  s.wire_nodes = testing::wire_along_centerline(w->ps.phantom, 0.25, 4);
  s.radiopaque_tip_nodes = 6;
  s.contrast_on = true;
  s.time_s = 83.2;
  s.fluoro_time_s = 21.0;
  s.feedback_force_n = 0.42;
  s.carm.pixels_u = 1024;
  s.carm.pixels_v = 768;
  s.carm.detector_width_m = 0.40;
  s.carm.detector_height_m = 0.30;
  s.carm.primary_rad = 15 * kDeg;
  s.carm.secondary_rad = -10 * kDeg;
  const auto b = endo::anatomy::bounds(w->ps.scene->lumen);
  s.carm.isocenter = 0.5 * (b[0] + b[1]);
  s.target = w->ps.phantom.targets[0].second;
  s.target_radius_m = 4e-3;
  s.contacts = {{s.wire_nodes.back(), Eigen::Vector3d(0.0, 0.5, 0.1)}};
  {  // A dent in the aortic wall in the middle of the image: 0.5 mm along the normal, Gaussian over 2 mm.
    const auto& lumen = w->ps.scene->lumen;
    const Eigen::Vector3d at = s.wire_nodes[s.wire_nodes.size() * 3 / 5];
    std::size_t c = 0;
    for (std::size_t i = 0; i < lumen.vertices.size(); ++i)
      if ((lumen.vertices[i] - at).squaredNorm() < (lumen.vertices[c] - at).squaredNorm()) c = i;
    for (std::size_t i = 0; i < lumen.vertices.size(); ++i) {
      const double q = (lumen.vertices[i] - lumen.vertices[c]).norm() / 2e-3;
      if (q < 3.0) s.wall.push_back({static_cast<int>(i), w->ps.scene->lumen_normals[i] * (0.5e-3 * std::exp(-q * q))});
    }
  }
  w->camera.target = s.carm.isocenter;
  w->camera.azimuth_rad = 30 * kDeg;
  w->camera.elevation_rad = 15 * kDeg;
  w->camera.distance_m = 0.45;
  w->camera.width = 1024;
  w->camera.height = 768;
  if (const char* dir = std::getenv("ENDO_BENCH_RENDER_DIR")) {
    PngSequenceSink fluoro(dir, "bench_fluoro_"), view(dir, "bench_3d_");
    fluoro.write(w->renderer->render_fluoro(s, FluoroSettings{}));
    view.write(w->renderer->render_3d(s, w->camera, View3dSettings{}));
    View3dSettings full;
    full.lod_max_error_px = 0;  // the same frame from the full lumen (bench_3d_000002.png)
    view.write(w->renderer->render_3d(s, w->camera, full));
    // Small frames for docs/images: the wire drifting off the centerline into the
    // warning and dangerous zones near its tip, with contrast on and off.
    RenderSnapshot d = s;
    d.wire_nodes = testing::wire_along_centerline(w->ps.phantom, 0.25, 4, 0.05, 0.9);
    d.contacts = {{d.wire_nodes.back(), Eigen::Vector3d(0.6, 0.0, -0.2)}};
    d.tip_grade = endo::anatomy::Grade::Dangerous;
    d.feedback_force_n = 0.63;
    d.carm.pixels_u = 512;
    d.carm.pixels_v = 384;
    d.frame_index = 7;
    PngSequenceSink docs(dir, "docs_");
    docs.write(w->renderer->render_fluoro(d, FluoroSettings{}));
    d.contrast_on = false;
    docs.write(w->renderer->render_fluoro(d, FluoroSettings{}));
    OrbitCamera cam = w->camera;
    cam.width = 512;
    cam.height = 384;
    docs.write(w->renderer->render_3d(d, cam, View3dSettings{}));
    cam.target = d.wire_nodes.back();
    cam.distance_m = 0.12;
    docs.write(w->renderer->render_3d(d, cam, View3dSettings{}));
    // The wire in the left renal artery: fluoroscopy with contrast at the renal level
    // (AP, the image centred on the tip), and a 3D close-up with two contacts and a
    // prescribed dent (2 mm into the inferior wall along the rest normal, Gaussian
    // over 3 mm: an illustration of the lit deformed wall, not a simulated load).
    RenderSnapshot r = s;
    r.wire_nodes = wire_into_left_renal(w->ps.phantom, 0.035);
    r.radiopaque_tip_nodes = 5;
    r.tip_grade = endo::anatomy::Grade::Safe;
    r.carm.primary_rad = 0.0;
    r.carm.secondary_rad = 0.0;
    r.carm.pixels_u = 512;
    r.carm.pixels_v = 384;
    r.carm.detector_width_m = 0.20;
    r.carm.detector_height_m = 0.15;
    r.carm.isocenter = r.wire_nodes.back();
    r.target_radius_m = 0.0;
    const auto& lumen = w->ps.scene->lumen;
    const Eigen::Vector3d dent_at = r.wire_nodes[r.wire_nodes.size() - 3] - Eigen::Vector3d(0, 0, 0.02);  // the inferior wall
    std::size_t nearest = 0;
    for (std::size_t i = 0; i < lumen.vertices.size(); ++i)
      if ((lumen.vertices[i] - dent_at).squaredNorm() < (lumen.vertices[nearest] - dent_at).squaredNorm()) nearest = i;
    const Eigen::Vector3d wall_point = lumen.vertices[nearest];
    r.wall.clear();
    for (std::size_t i = 0; i < lumen.vertices.size(); ++i) {
      const double q = (lumen.vertices[i] - wall_point).norm() / 3e-3;
      if (q < 3.0)
        r.wall.push_back({static_cast<int>(i), w->ps.scene->lumen_normals[i] * (2e-3 * std::exp(-q * q))});
    }
    r.contacts = {{wall_point, -0.35 * w->ps.scene->lumen_normals[nearest]},
                  {r.wire_nodes.back(), Eigen::Vector3d(0.0, -0.1, -0.15)}};
    r.feedback_force_n = 0.21;
    PngSequenceSink renal(dir, "renal_");
    renal.write(w->renderer->render_fluoro(r, FluoroSettings{}));
    OrbitCamera close = cam;
    close.target = wall_point;
    close.azimuth_rad = 0.0;
    close.elevation_rad = 10 * kDeg;
    close.distance_m = 0.04;
    renal.write(w->renderer->render_3d(r, close, View3dSettings{}));
  }
  return *w;
}

// Arg 0: quantum noise on (1) or off (0); Arg 1: the dented wall moves every
// frame (1: the vessel chord layer is redrawn each frame, the case in wall
// contact) or stays (0: the layer is reused, navigation without contact).
// Args 2, 3 (optional): the image size (default 1024 × 768; the session's
// visual thread renders 640 × 480).
void BM_Fluoroscopy(benchmark::State& state) {
  World& w = world();
  FluoroSettings fs;
  if (state.range(0) == 0) fs.photons_per_pixel = 0;
  const bool moving_wall = state.range(1) != 0;
  RenderSnapshot s = w.snapshot;
  s.carm.pixels_u = static_cast<int>(state.range(2));
  s.carm.pixels_v = static_cast<int>(state.range(3));
  w.renderer->render_fluoro(s, fs);  // background cached
  const double cpu0 = process_cpu_s();
  for (auto _ : state) {
    ++s.frame_index;
    const double breathe = 1.0 + 0.1 * std::sin(0.1 * static_cast<double>(s.frame_index));
    if (moving_wall)
      for (std::size_t i = 0; i < s.wall.size(); ++i) s.wall[i].displacement = w.snapshot.wall[i].displacement * breathe;
    Frame f = w.renderer->render_fluoro(s, fs);
    benchmark::DoNotOptimize(f.rgba.data());
  }
  state.counters["cpu_ms_per_frame"] = 1e3 * (process_cpu_s() - cpu0) / static_cast<double>(state.iterations());
  state.counters["fps"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["facets"] = static_cast<double>(w.ps.scene->lumen.facets.size());
  state.counters["dent_vertices"] = static_cast<double>(s.wall.size());
}

// Arg 0: the level of detail on (1, the default settings) or off (0: the full
// lumen always); Args 1, 2: the image size.
void BM_View3d(benchmark::State& state) {
  World& w = world();
  View3dSettings vs;
  if (state.range(0) == 0) vs.lod_max_error_px = 0;
  OrbitCamera cam = w.camera;
  cam.width = static_cast<int>(state.range(1));
  cam.height = static_cast<int>(state.range(2));
  RenderSnapshot s = w.snapshot;
  const double cpu0 = process_cpu_s();
  for (auto _ : state) {
    // A live wire and wall: the nodes move every frame (a 0.1 mm wobble), so the grade
    // halo is repainted, and the dent breathes, so positions and normals are re-uploaded.
    cam.azimuth_rad += 0.01;
    ++s.frame_index;
    for (std::size_t i = 0; i < s.wire_nodes.size(); ++i)
      s.wire_nodes[i] = w.snapshot.wire_nodes[i] + Eigen::Vector3d(0, 0, 1e-4 * std::sin(0.1 * static_cast<double>(s.frame_index + i)));
    const double breathe = 1.0 + 0.1 * std::sin(0.1 * static_cast<double>(s.frame_index));
    for (std::size_t i = 0; i < s.wall.size(); ++i) s.wall[i].displacement = w.snapshot.wall[i].displacement * breathe;
    Frame f = w.renderer->render_3d(s, cam, vs);
    benchmark::DoNotOptimize(f.rgba.data());
  }
  state.counters["cpu_ms_per_frame"] = 1e3 * (process_cpu_s() - cpu0) / static_cast<double>(state.iterations());
  state.counters["fps"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["facets"] = static_cast<double>(w.ps.scene->lumen.facets.size());
  const int level = w.renderer->last_3d_lod_level();
  state.counters["lod_level"] = level;
  state.counters["lod_facets"] = level == 1   ? static_cast<double>(w.ps.scene->lumen_lod.facets.size())
                                 : level == 2 ? static_cast<double>(w.ps.scene->lumen_lod_far.facets.size())
                                              : 0.0;
  state.counters["lod_error_um"] = level == 2 ? 1e6 * w.ps.scene->lumen_lod_far_error_m : 1e6 * w.ps.scene->lumen_lod_error_m;
}

void BM_EncodePng1024x768(benchmark::State& state) {
  World& w = world();
  const Frame f = w.renderer->render_fluoro(w.snapshot, FluoroSettings{});
  for (auto _ : state) {
    auto png = encode_png(f);
    benchmark::DoNotOptimize(png.data());
  }
  state.counters["bytes"] = static_cast<double>(encode_png(f).size());
}

// The live view's encoding choice (trainer/live_view.h): one 640 × 480 frame
// (the size `endotrainer run --render` renders) of view range(0) (0 fluoroscopy,
// 1 3D) as PNG (range(1) = 0, encode_png) or JPEG at quality range(1) (4:2:0,
// islow DCT). CPU time per frame: one thread, nothing else runs.
void BM_Encode640x480(benchmark::State& state) {
  World& w = world();
  RenderSnapshot s = w.snapshot;
  s.carm.pixels_u = 640;
  s.carm.pixels_v = 480;
  OrbitCamera cam = w.camera;
  cam.width = 640;
  cam.height = 480;
  const Frame f = state.range(0) == 0 ? w.renderer->render_fluoro(s, FluoroSettings{}) : w.renderer->render_3d(s, cam, View3dSettings{});
  JpegParams jp;
  jp.quality = static_cast<int>(state.range(1));
  auto encode = [&] { return state.range(1) == 0 ? encode_png(f) : encode_jpeg(f, jp); };
  for (auto _ : state) {
    auto bytes = encode();
    benchmark::DoNotOptimize(bytes.data());
  }
  state.counters["bytes"] = static_cast<double>(encode().size());
  state.SetLabel(std::string(state.range(0) == 0 ? "fluoro " : "3d ") + (state.range(1) == 0 ? "png" : "jpeg"));
}

// Once per C-arm angle: the CPU ray march of the CT background at 1024 × 768.
void BM_FluoroBackground1024x768(benchmark::State& state) {
  World& w = world();
  CArm c = w.snapshot.carm;
  for (auto _ : state) {
    c.primary_rad += 1e-3;
    auto L = ct_line_integrals(w.ps.scene->ct, c, 20.0);
    benchmark::DoNotOptimize(L.data());
  }
  const auto& g = w.ps.scene->ct.geometry;
  state.counters["voxels"] = static_cast<double>(g.voxel_count());
}

// Real time: llvmpipe rasterises in its own thread, so the calling thread's CPU time
// undercounts the frame.
BENCHMARK(BM_Fluoroscopy)->ArgNames({"noise", "moving_wall", "w", "h"})->Args({1, 1, 1024, 768})->Args({1, 0, 1024, 768})
    ->Args({0, 1, 1024, 768})->Args({1, 1, 640, 480})->Args({1, 0, 640, 480})
    ->Unit(benchmark::kMillisecond)->MinTime(3.0)->UseRealTime();
BENCHMARK(BM_View3d)->ArgNames({"lod", "w", "h"})->Args({1, 1024, 768})->Args({0, 1024, 768})->Args({1, 640, 480})
    ->Unit(benchmark::kMillisecond)->MinTime(3.0)->UseRealTime();
BENCHMARK(BM_EncodePng1024x768)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Encode640x480)->ArgsProduct({{0, 1}, {0, 70, 80, 90}})->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FluoroBackground1024x768)->Unit(benchmark::kMillisecond)->Iterations(2);

}  // namespace

BENCHMARK_MAIN();
