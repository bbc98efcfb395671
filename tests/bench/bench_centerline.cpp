// Nearest-centerline lookup (the 1 ms step's query) and centerline extraction.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "engine/anatomy/centerline.h"
#include "engine/anatomy/centerline_lookup.h"

namespace {

using endo::anatomy::CenterlineBranch;
using endo::anatomy::CenterlineGraph;
using endo::anatomy::CenterlineLookup;
using endo::anatomy::CenterlinePoint;
using V = Eigen::Vector3d;

// Phantom-sized: 5 branches, 2000 points at 0.25 mm, radii 3–12 mm.
CenterlineGraph phantom_like_graph() {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  CenterlineGraph g;
  for (int b = 0; b < 5; ++b) {
    CenterlineBranch br;
    V p = b == 0 ? V::Zero() : g.branches[0].points[static_cast<std::size_t>(100 * b)].position;
    V dir = b == 0 ? V(0, 0, 1) : V(u(rng), u(rng), 0.2).normalized();
    for (int i = 0; i < 400; ++i) {
      CenterlinePoint cp;
      cp.position = p;
      cp.radius = b == 0 ? 12e-3 : 3e-3;
      br.points.push_back(cp);
      dir = (dir + 0.02 * V(u(rng), u(rng), u(rng))).normalized();
      p += 0.25e-3 * dir;
    }
    br.parent = b == 0 ? -1 : 0;
    g.branches.push_back(br);
  }
  return g;
}

// Queries inside the lumen (within each branch's radius), like wire nodes.
std::vector<V> lumen_queries(const CenterlineGraph& g, int n) {
  std::mt19937_64 rng(6);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<V> q;
  for (int i = 0; i < n; ++i) {
    const auto& b = g.branches[static_cast<std::size_t>(i % 5)];
    const auto& p = b.points[static_cast<std::size_t>((i * 7919) % 400)];
    q.push_back(p.position + p.radius * V(u(rng), u(rng), u(rng)) / std::sqrt(3.0));
  }
  return q;
}

void BM_CenterlineLookupNearest(benchmark::State& state) {
  const CenterlineGraph g = phantom_like_graph();
  const CenterlineLookup lookup(g);
  const std::vector<V> q = lumen_queries(g, 4096);
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(lookup.nearest(q[i++ & 4095]));
  }
  state.counters["candidates_per_cell"] = lookup.mean_candidates();
}
BENCHMARK(BM_CenterlineLookupNearest);

void BM_CenterlineLookupBruteForce(benchmark::State& state) {
  const CenterlineGraph g = phantom_like_graph();
  const CenterlineLookup lookup(g);
  const std::vector<V> q = lumen_queries(g, 4096);
  std::size_t i = 0;
  for (auto _ : state) benchmark::DoNotOptimize(lookup.nearest_brute_force(q[i++ & 4095]));
}
BENCHMARK(BM_CenterlineLookupBruteForce);

void BM_CenterlineLookupBuild(benchmark::State& state) {
  const CenterlineGraph g = phantom_like_graph();
  for (auto _ : state) benchmark::DoNotOptimize(CenterlineLookup(g));
}
BENCHMARK(BM_CenterlineLookupBuild)->Unit(benchmark::kMillisecond);

// Extraction from a voxelised 270° torus tube (R = 20 mm, r = 4 mm, h = 0.5 mm; 276k voxels).
void BM_ExtractCenterlineTorus(benchmark::State& state) {
  const double R = 20e-3, r = 4e-3, h = 0.5e-3, arc = 1.5 * M_PI, m = r + 2e-3;
  endo::anatomy::Mask mask;
  mask.geometry.spacing = V::Constant(h);
  mask.geometry.origin = V(-R - m, -R - m, -m);
  for (int a = 0; a < 3; ++a) mask.geometry.size[a] = static_cast<int>(std::ceil(2 * (a < 2 ? R + m : m) / h)) + 1;
  mask.voxels.assign(mask.geometry.voxel_count(), 0);
  for (int k = 0; k < mask.geometry.size[2]; ++k)
    for (int j = 0; j < mask.geometry.size[1]; ++j)
      for (int i = 0; i < mask.geometry.size[0]; ++i) {
        const V p = mask.geometry.index_to_physical(V(i, j, k));
        double th = std::atan2(p.y(), p.x());
        if (th < 0) th += 2 * M_PI;
        if (th > arc) th = (th - arc < 2 * M_PI - th) ? arc : 0.0;
        mask.at(i, j, k) = (p - V(R * std::cos(th), R * std::sin(th), 0)).norm() < r;
      }
  for (auto _ : state) benchmark::DoNotOptimize(endo::anatomy::extract_centerline(mask, V(R, 0, 0)));
  state.counters["voxels"] = static_cast<double>(mask.voxels.size());
}
BENCHMARK(BM_ExtractCenterlineTorus)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
