// Contact costs per node per 1 ms step: the proxy update (topology walk, safe
// ball, first-contact segment query) and the wall response (condensed
// compliance + bisection), on an icosphere lumen of 5120 facets (r = 5 mm) with
// a 1 mm single-layer wall.
#include <cmath>
#include <random>

#include <benchmark/benchmark.h>

#include "engine/anatomy/topology.h"
#include "engine/anatomy/wall.h"
#include "engine/contact/broad_phase.h"
#include "engine/contact/proxy.h"
#include "engine/contact/wall_response.h"
#include "tests/anatomy/mesh_fixtures.h"

namespace {

using endo::contact::Vec3;
namespace c = endo::contact;
namespace a = endo::anatomy;

constexpr double kR = 5e-3;

struct Scene {
  a::TriangleMesh lumen = a::fixtures::icosphere(4, kR);
  a::Topology topology = a::build_topology(lumen);
  c::SpaceBoxes boxes = c::build_space_boxes(lumen.vertices, lumen.facets, std::vector<int>(lumen.facets.size(), 0));
  a::WallMesh wall = a::build_wall(lumen, std::vector<double>(lumen.vertices.size(), 1e-3));
  c::CondensedWall condensed = c::condense_wall(wall, topology);
};

const Scene& scene() {
  static const Scene s;
  return s;
}

// A HIP sliding 0.3 mm inside the wall at 50 mm/s (50 µm per 1 ms step).
Vec3 sliding_hip(long i) {
  const double angle = 0.01 * static_cast<double>(i % 628);
  return (kR + 3e-4) * Vec3(std::cos(angle), std::sin(angle) * 0.8, std::sin(angle) * 0.6);
}

void BM_ProxySlidingContact(benchmark::State& state) {
  const Scene& s = scene();
  c::Proxy p = c::make_free_proxy(Vec3::Zero());
  long i = 0;
  c::update_proxy(s.topology, s.lumen.vertices, s.boxes, p, sliding_hip(i));
  for (auto _ : state) {
    const c::ProxyStatus st = c::update_proxy(s.topology, s.lumen.vertices, s.boxes, p, sliding_hip(++i));
    benchmark::DoNotOptimize(st);
    benchmark::DoNotOptimize(p.ssp);
  }
}
BENCHMARK(BM_ProxySlidingContact);

void BM_ProxyFreeInsideSafeBall(benchmark::State& state) {
  const Scene& s = scene();
  c::Proxy p = c::make_free_proxy(Vec3::Zero());
  c::update_proxy(s.topology, s.lumen.vertices, s.boxes, p, Vec3::Zero());
  long i = 0;
  for (auto _ : state) {
    const Vec3 h = 1e-3 * Vec3(std::sin(0.01 * static_cast<double>(++i)), 0.0, 0.0);
    benchmark::DoNotOptimize(c::update_proxy(s.topology, s.lumen.vertices, s.boxes, p, h));
  }
}
BENCHMARK(BM_ProxyFreeInsideSafeBall);

// Worst case of free motion: a HIP skimming the wall from inside, alternating
// contact and release every step, so every step runs a segment query (and a
// safe-ball distance query).
void BM_ProxyReleaseAndRecontact(benchmark::State& state) {
  const Scene& s = scene();
  c::Proxy p = c::make_free_proxy(Vec3::Zero());
  long i = 0;
  for (auto _ : state) {
    ++i;
    const Vec3 h = sliding_hip(i) * ((i & 1) ? 1.0 : (kR - 2e-4) / (kR + 3e-4));
    benchmark::DoNotOptimize(c::update_proxy(s.topology, s.lumen.vertices, s.boxes, p, h));
  }
}
BENCHMARK(BM_ProxyReleaseAndRecontact);

// Bisection alone: range(0) = β, range(1) = −log10(tolerance).
void BM_Bisection(benchmark::State& state) {
  const c::WallLaw law{static_cast<double>(state.range(0))};
  const c::BisectionParams params{std::pow(10.0, -static_cast<double>(state.range(1))), 64};
  double p = 3e-4;
  for (auto _ : state) {
    p = p * 1.0000001;
    benchmark::DoNotOptimize(c::bisect_contact(1000.0, p, 400.0, 1e-3, law, params));
  }
}
BENCHMARK(BM_Bisection)->Args({0, 6})->Args({6, 6})->Args({6, 12});

// One contact per node per step: proxy update + wall response (compliance,
// bisection at the default 1e-6, conservative tangential term, vertex displacements).
void BM_ProxyAndWallResponse(benchmark::State& state) {
  const Scene& s = scene();
  c::Proxy p = c::make_free_proxy(Vec3::Zero());
  c::WallContact out;
  const c::WallLaw law{6.0};
  long i = 0;
  c::update_proxy(s.topology, s.lumen.vertices, s.boxes, p, sliding_hip(i));
  for (auto _ : state) {
    c::update_proxy(s.topology, s.lumen.vertices, s.boxes, p, sliding_hip(++i));
    benchmark::DoNotOptimize(c::contact_response(s.condensed, s.topology, p, 1000.0, law, c::BisectionParams{}, out));
  }
}
BENCHMARK(BM_ProxyAndWallResponse);

void BM_NearestFacetRelocalisation(benchmark::State& state) {
  const Scene& s = scene();
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-1.5 * kR, 1.5 * kR);
  for (auto _ : state) {
    const Vec3 q(u(rng), u(rng), u(rng));
    benchmark::DoNotOptimize(c::nearest_facet(s.boxes, s.topology, s.lumen.vertices, q));
  }
}
BENCHMARK(BM_NearestFacetRelocalisation);

}  // namespace

BENCHMARK_MAIN();
