// Wall build and spring-network assembly on a ~100k-facet tube.
#include <benchmark/benchmark.h>

#include <cmath>

#include "engine/anatomy/springs.h"
#include "engine/anatomy/wall.h"

namespace endo::anatomy {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Open tube, radius 3 mm, n_theta × n_z quads (2 facets each), outward.
TriangleMesh tube(int n_theta, int n_z) {
  const double r = 3e-3, len = n_z * 2 * kPi * r / n_theta;
  TriangleMesh m;
  for (int k = 0; k <= n_z; ++k)
    for (int i = 0; i < n_theta; ++i) {
      const double th = 2 * kPi * i / n_theta;
      m.vertices.emplace_back(r * std::cos(th), r * std::sin(th), len * k / n_z);
    }
  auto id = [&](int i, int k) { return (i % n_theta) + n_theta * k; };
  for (int k = 0; k < n_z; ++k)
    for (int i = 0; i < n_theta; ++i) {
      m.facets.push_back({id(i, k), id(i + 1, k), id(i + 1, k + 1)});
      m.facets.push_back({id(i, k), id(i + 1, k + 1), id(i, k + 1)});
    }
  return m;
}

const TriangleMesh& big_tube() {
  static const TriangleMesh m = tube(256, 196);  // 100 352 facets
  return m;
}

void BM_BuildWall(benchmark::State& state) {
  const TriangleMesh& m = big_tube();
  const std::vector<double> t(m.vertices.size(), 0.5e-3);
  WallParams p;
  p.layers = static_cast<int>(state.range(0));
  for (auto _ : state) {
    WallMesh w = build_wall(m, t, p);
    benchmark::DoNotOptimize(w.springs.data());
  }
  state.counters["facets"] = static_cast<double>(m.facets.size());
}
BENCHMARK(BM_BuildWall)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

void BM_SpringsFromTets(benchmark::State& state) {
  const TriangleMesh& m = big_tube();
  const WallMesh w = build_wall(m, std::vector<double>(m.vertices.size(), 0.5e-3), {});
  for (auto _ : state) {
    SpringNetwork net = springs_from_tets(w.nodes, w.tets, 1e6);
    benchmark::DoNotOptimize(net.springs.data());
  }
  state.counters["tets"] = static_cast<double>(w.tets.size());
  state.counters["springs"] = static_cast<double>(w.springs.size());
}
BENCHMARK(BM_SpringsFromTets)->Unit(benchmark::kMillisecond);

void BM_CheckWall(benchmark::State& state) {
  const TriangleMesh& m = big_tube();
  const WallMesh w = build_wall(m, std::vector<double>(m.vertices.size(), 0.5e-3), {});
  for (auto _ : state) benchmark::DoNotOptimize(check_wall(w).total_volume);
}
BENCHMARK(BM_CheckWall)->Unit(benchmark::kMillisecond);

void BM_TangentPattern(benchmark::State& state) {
  const TriangleMesh& m = big_tube();
  const SpringNetwork net = wall_network(build_wall(m, std::vector<double>(m.vertices.size(), 0.5e-3), {}));
  for (auto _ : state) {
    TangentStiffness k(net);
    benchmark::DoNotOptimize(k.matrix().valuePtr());
  }
}
BENCHMARK(BM_TangentPattern)->Unit(benchmark::kMillisecond);

void BM_TangentAssemble(benchmark::State& state) {
  const TriangleMesh& m = big_tube();
  const SpringNetwork net = wall_network(build_wall(m, std::vector<double>(m.vertices.size(), 0.5e-3), {}));
  std::vector<Vec3> x = net.rest_positions;
  for (size_t v = 0; v < x.size(); ++v) x[v] *= 1.0 + 1e-3 * std::sin(static_cast<double>(v));
  TangentStiffness k(net);
  for (auto _ : state) {
    k.assemble(net, x);
    benchmark::DoNotOptimize(k.matrix().valuePtr());
  }
  state.counters["nnz"] = static_cast<double>(k.matrix().nonZeros());
}
BENCHMARK(BM_TangentAssemble)->Unit(benchmark::kMillisecond);

void BM_SpringForces(benchmark::State& state) {
  const TriangleMesh& m = big_tube();
  const SpringNetwork net = wall_network(build_wall(m, std::vector<double>(m.vertices.size(), 0.5e-3), {}));
  std::vector<Vec3> x = net.rest_positions;
  for (size_t v = 0; v < x.size(); ++v) x[v] *= 1.0 + 1e-3 * std::sin(static_cast<double>(v));
  std::vector<Vec3> f;
  for (auto _ : state) {
    spring_forces(net, x, f);
    benchmark::DoNotOptimize(f.data());
  }
}
BENCHMARK(BM_SpringForces)->Unit(benchmark::kMillisecond);

// Linear static response of a tethered wall to lumen pressure (one Newton
// step: pattern, assembly, LDLᵀ analysis + factorisation, solve).
void BM_StaticSolvePressure(benchmark::State& state) {
  const int n_theta = static_cast<int>(state.range(0));
  const TriangleMesh m = tube(n_theta, n_theta / 2);
  const WallMesh w = build_wall(m, std::vector<double>(m.vertices.size(), 0.5e-3), {});
  const SpringNetwork net = wall_network(w);
  const std::vector<Vec3> load = lumen_pressure_forces(w, 16e3);
  StaticSolveOptions opt;
  opt.max_iterations = 1;
  for (auto _ : state) benchmark::DoNotOptimize(solve_static(net, load, {}, opt).residual_norm);
  state.counters["facets"] = static_cast<double>(m.facets.size());
  state.counters["dofs"] = 3.0 * static_cast<double>(w.nodes.size());
}
BENCHMARK(BM_StaticSolvePressure)->Arg(64)->Arg(128)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace endo::anatomy

BENCHMARK_MAIN();
