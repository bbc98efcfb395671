// condense_wall and make_model on the full-size anatomy of
// scenarios/renal_artery_cannulation.yaml (issue 4: the wall condensation
// must not block sessions on real anatomy; target ≤ 20 s and ≤ 4 GB).
//
// The anatomy is baked with the scenario's phantom and bake parameters
// (written out here, so the benchmark needs no trainer code) and cached in
// <build>/bake_cache (ENDO_BAKE_CACHE overrides), so reruns start in seconds.
// One iteration each: these take seconds. Counters: wall time of each part,
// the factor's size, and the peak resident set of the process during the
// measured call (VmHWM reset through /proc/self/clear_refs; getrusage's
// ru_maxrss, the peak since the process started, as well).
#include <sys/resource.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>

#include <benchmark/benchmark.h>

#include "engine/anatomy/bake.h"
#include "engine/anatomy/springs.h"
#include "engine/anatomy/wall.h"
#include "engine/contact/broad_phase.h"
#include "engine/contact/selected_inverse.h"
#include "engine/contact/wall_response.h"
#include "engine/error.h"
#include "engine/guidewire/device.h"
#include "engine/model.h"
#include "engine/model_cache.h"
#include "tests/step/step_fixtures.h"

namespace {

using namespace endo;

std::string cache_dir() {
  if (const char* env = std::getenv("ENDO_BAKE_CACHE")) return env;
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return "bake_cache";
  return (exe.parent_path().parent_path() / "bake_cache").string();  // build/<dir>/bench/x → build/<dir>/bake_cache
}

// scenarios/renal_artery_cannulation.yaml, anatomy + bake + grading sections.
anatomy::BakeResult bake_renal_scenario() {
  anatomy::AnatomySource source;
  source.kind = anatomy::AnatomySourceKind::Phantom;
  anatomy::PhantomParams p;
  p.kind = anatomy::PhantomKind::Renal;
  p.spacing = Eigen::Vector3d(0.683e-3, 0.683e-3, 0.7e-3);
  p.noise_sigma_hu = 15.0;
  p.seed = 1;
  p.tortuosity = 1.0;
  p.supersampling = 3;
  source.phantom = anatomy::cropped_phantom_params(p, 4e-3);  // margin_mm: 4
  anatomy::BakeParams b;
  b.smoothing_iterations = 10;
  b.wall_thickness_fraction = 0.1;
  b.wall_thickness_min = 0.3e-3;
  b.wall_thickness_max = 2.0e-3;
  b.wall.layers = 1;
  b.wall.youngs_modulus_pa = 1.0e6;
  b.wall.tether_stiffness_n_per_m = 1.0;
  b.grading = {1e-3, 1e-3};
  anatomy::BakeOptions o;
  o.cache_dir = cache_dir();
  std::filesystem::create_directories(o.cache_dir);
  return anatomy::bake_anatomy(source, b, o);
}

const std::shared_ptr<const anatomy::AnatomyModel>& renal() {
  static const std::shared_ptr<const anatomy::AnatomyModel> model = [] {
    const auto t0 = std::chrono::steady_clock::now();
    anatomy::BakeResult r = bake_renal_scenario();
    std::fprintf(stderr, "renal scenario anatomy %s in %.1f s (%s): %zu lumen vertices, %zu facets, %zu wall nodes, %zu tets, %zu springs\n",
                 r.from_cache ? "loaded" : "baked",
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), r.cache_path.c_str(),
                 r.model->lumen.vertices.size(), r.model->lumen.facets.size(), r.model->wall.nodes.size(),
                 r.model->wall.tets.size(), r.model->wall.springs.size());
    return r.model;
  }();
  return model;
}

// Peak RSS since the last reset (VmHWM, kB), or −1 when /proc is unavailable.
bool reset_peak_rss() {
  std::ofstream f("/proc/self/clear_refs");
  f << "5";
  return static_cast<bool>(f);
}
double peak_rss_mb() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return -1.0;
}
double maxrss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;
}

void BM_CondenseWallRenalScenario(benchmark::State& state) {
  const auto& a = renal();
  for (auto _ : state) {
    const bool reset = reset_peak_rss();
    const contact::CondensedWall w = contact::condense_wall(a->wall, a->topology);
    benchmark::DoNotOptimize(w.vertex_compliance.data());
    state.counters["peak RSS during [MB]"] = reset ? peak_rss_mb() : -1.0;
  }
  state.counters["ru_maxrss [MB]"] = maxrss_mb();
  state.counters["lumen vertices"] = static_cast<double>(a->wall.lumen_vertex_count);
  state.counters["wall DOF"] = 3.0 * static_cast<double>(a->wall.nodes.size());
}
BENCHMARK(BM_CondenseWallRenalScenario)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

// The parts of condense_wall: network + tangent assembly, then the selected
// inverse (analysis, factorisation, block recurrence, read-back), with the
// factor's statistics.
void BM_SelectedInverseRenalWall(benchmark::State& state) {
  const auto& a = renal();
  for (auto _ : state) {
    auto t0 = std::chrono::steady_clock::now();
    const anatomy::SpringNetwork net = anatomy::wall_network(a->wall);
    const Eigen::SparseMatrix<double> K = anatomy::tangent_stiffness(net, net.rest_positions);
    auto t1 = std::chrono::steady_clock::now();
    contact::SelectedInverseInfo info;
    const Eigen::SparseMatrix<double> Z = contact::selected_inverse(K, [] { contact::SelectedInverseOptions o; o.block_size = 3; return o; }(), &info);
    auto t2 = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(Z.valuePtr());
    state.counters["assembly [s]"] = std::chrono::duration<double>(t1 - t0).count();
    state.counters["selected inverse [s]"] = std::chrono::duration<double>(t2 - t1).count();
    state.counters["nnz(K)"] = static_cast<double>(K.nonZeros());
    state.counters["nnz(L) supernodal"] = static_cast<double>(info.factor_nonzeros);
    state.counters["nnz(L) exact"] = static_cast<double>(info.simplicial_nonzeros);
    state.counters["factor flops"] = info.factor_flops;
    state.counters["supernodes"] = info.supernodes;
    state.counters["largest front"] = info.largest_front;
    state.counters["min pivot/diag"] = info.min_relative_pivot;
    state.SetLabel("ordering " + info.ordering);
  }
}
BENCHMARK(BM_SelectedInverseRenalWall)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

// All of make_model, and its other parts on their own.
void BM_MakeModelRenalScenario(benchmark::State& state) {
  const auto& a = renal();
  const guidewire::DeviceParams device =
      guidewire::load_device_preset_by_name(std::string(ENDO_SOURCE_DIR) + "/assets/devices", "standard_035_angled");
  for (auto _ : state) {
    const bool reset = reset_peak_rss();
    const Model m = make_model(a, device, ModelParams{});
    benchmark::DoNotOptimize(m.boxes);
    state.counters["peak RSS during [MB]"] = reset ? peak_rss_mb() : -1.0;
  }
  // The broad-phase parts of make_model (engine/model.cpp), timed alone.
  const anatomy::TriangleMesh& lumen = a->lumen;
  auto t0 = std::chrono::steady_clock::now();
  std::vector<int> branch(lumen.facets.size());
  for (size_t f = 0; f < lumen.facets.size(); ++f) {
    const auto& F = lumen.facets[f];
    const Eigen::Vector3d c = (lumen.vertices[F[0]] + lumen.vertices[F[1]] + lumen.vertices[F[2]]) / 3.0;
    branch[f] = std::max(0, a->centerline_lookup->nearest(c).branch);
  }
  auto t1 = std::chrono::steady_clock::now();
  const contact::SpaceBoxes boxes = contact::build_space_boxes(lumen.vertices, lumen.facets, branch, ModelParams{}.box_leaf_size);
  auto t2 = std::chrono::steady_clock::now();
  benchmark::DoNotOptimize(boxes);
  state.counters["facet_branch [s]"] = std::chrono::duration<double>(t1 - t0).count();
  state.counters["build_space_boxes [s]"] = std::chrono::duration<double>(t2 - t1).count();
  state.counters["ru_maxrss [MB]"] = maxrss_mb();
}
BENCHMARK(BM_MakeModelRenalScenario)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

// make_model through the contact cache (engine/model_cache.h) on the same
// anatomy, the entry warm (written first, outside the timing, when absent):
// key (content digest of the anatomy), load and check, rod. Counters: each
// phase's CPU time, peak RSS during the call.
void BM_MakeModelFromContactCacheRenalScenario(benchmark::State& state) {
  const auto& a = renal();
  const guidewire::DeviceParams device =
      guidewire::load_device_preset_by_name(std::string(ENDO_SOURCE_DIR) + "/assets/devices", "standard_035_angled");
  ModelCacheInfo warmup;
  make_model_cached(a, device, ModelParams{}, cache_dir(), &warmup);
  for (auto _ : state) {
    const bool reset = reset_peak_rss();
    ModelCacheInfo info;
    const Model m = make_model_cached(a, device, ModelParams{}, cache_dir(), &info);
    benchmark::DoNotOptimize(m.boxes);
    state.counters["peak RSS during [MB]"] = reset ? peak_rss_mb() : -1.0;
    if (!info.from_cache) state.SkipWithError(("contact cache not used: " + info.warning).c_str());
    for (const ModelPhase& p : info.phases) state.counters[p.name + " CPU [s]"] = p.cpu_seconds;
  }
}
BENCHMARK(BM_MakeModelFromContactCacheRenalScenario)->Iterations(3)->Unit(benchmark::kMillisecond)->UseRealTime();

// The step tests' phantom (tests/step/step_fixtures.h: cropped renal, 0.8 mm)
// decimated to range(0) lumen facets (0: undecimated), as the step fixtures
// could use it: the bake (cached) and condense_wall.
void BM_CondenseStepPhantom(benchmark::State& state) {
  anatomy::BakeParams p;
  p.grading = {1e-3, 1e-3};
  p.decimate_to_facets = static_cast<int>(state.range(0));
  anatomy::BakeOptions o;
  o.cache_dir = cache_dir();
  std::filesystem::create_directories(o.cache_dir);
  anatomy::BakeResult r;
  try {
    r = anatomy::bake_anatomy(step_testing::small_renal(), p, o);
  } catch (const InputError& e) {
    state.SkipWithError(e.what());
    return;
  }
  for (auto _ : state) {
    const contact::CondensedWall w = contact::condense_wall(r.model->wall, r.model->topology);
    benchmark::DoNotOptimize(w.vertex_compliance.data());
  }
  state.counters["lumen facets"] = static_cast<double>(r.model->lumen.facets.size());
  state.counters["wall DOF"] = 3.0 * static_cast<double>(r.model->wall.nodes.size());
}
BENCHMARK(BM_CondenseStepPhantom)->Arg(3000)->Arg(0)->Iterations(1)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
