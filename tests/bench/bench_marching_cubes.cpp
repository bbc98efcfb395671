// Marching cubes, Taubin smoothing and decimation on a 512×512×400 synthetic
// vessel volume (issue 2 acceptance: ≥ 50 Mvoxel/s for marching cubes).
//
// The field is a signed distance (positive inside) to the union of straight tubes
// of radius 10 and 3 voxels in seeded random directions, clamped to ±4 voxels
// away from the walls, on a unit grid.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include <Eigen/Geometry>

#include "engine/anatomy/marching_cubes.h"
#include "engine/anatomy/surface_ops.h"

namespace {

using endo::anatomy::Image;
using endo::anatomy::TriangleMesh;
using endo::anatomy::Vec3;

struct Tube {
  Vec3 point;
  Vec3 direction;  // unit
  double radius;
};

Image<float> tubular_volume() {
  Image<float> img;
  img.geometry.size = {512, 512, 400};
  const int nx = 512, ny = 512, nz = 400;
  constexpr float kFar = -4.0f;
  img.voxels.assign(img.geometry.voxel_count(), kFar);

  std::mt19937 rng(42);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<Tube> tubes;
  for (int t = 0; t < 24; ++t) {
    const double radius = t < 12 ? 10.0 : 3.0;
    const Vec3 point(40 + 432 * unit(rng), 40 + 432 * unit(rng), 40 + 320 * unit(rng));
    // Directions biased towards z (like vessels along the body axis), some oblique.
    Vec3 d(unit(rng) - 0.5, unit(rng) - 0.5, t % 3 == 0 ? 0.2 : 1.0);
    tubes.push_back({point, d.normalized(), radius});
  }

  // Per row (j, k) and tube: the i-interval where the distance to the tube axis is
  // below radius + 4 solves a quadratic in i; only that interval is evaluated.
  for (const Tube& tube : tubes) {
    const double reach = tube.radius - kFar;
    const Vec3 ex(1, 0, 0);
    const Vec3 c = ex.cross(tube.direction);  // d(i)/di of (p − a) × d
    const double cc = c.squaredNorm();
    for (int k = 0; k < nz; ++k) {
      for (int j = 0; j < ny; ++j) {
        const Vec3 w = (Vec3(0, j, k) - tube.point).cross(tube.direction);
        // |w + i c|² ≤ reach²  →  cc i² + 2 (w·c) i + |w|² − reach² ≤ 0
        int lo = 0, hi = nx - 1;
        if (cc > 1e-12) {
          const double b = w.dot(c), disc = b * b - cc * (w.squaredNorm() - reach * reach);
          if (disc < 0) continue;
          lo = std::max(0, static_cast<int>(std::floor((-b - std::sqrt(disc)) / cc)));
          hi = std::min(nx - 1, static_cast<int>(std::ceil((-b + std::sqrt(disc)) / cc)));
        } else if (w.norm() > reach) {
          continue;
        }
        float* row = &img.voxels[img.geometry.linear_index(0, j, k)];
        for (int i = lo; i <= hi; ++i) {
          const double dist = (w + i * c).norm();
          row[i] = std::max(row[i], static_cast<float>(std::max(tube.radius - dist, static_cast<double>(kFar))));
        }
      }
    }
  }
  return img;
}

void BM_MarchingCubes(benchmark::State& state) {
  const Image<float> img = tubular_volume();
  const double voxels = static_cast<double>(img.geometry.voxel_count());
  size_t inside = 0;
  for (float v : img.voxels) inside += v > 0.0f;
  size_t facets = 0;
  for (auto _ : state) {
    TriangleMesh m = endo::anatomy::marching_cubes(img, 0.0f);
    facets = m.facets.size();
    benchmark::DoNotOptimize(m.vertices.data());
  }
  state.counters["Mvoxel/s"] = benchmark::Counter(voxels * 1e-6 * static_cast<double>(state.iterations()),
                                                  benchmark::Counter::kIsRate);
  state.counters["facets"] = static_cast<double>(facets);
  state.counters["inside_%"] = 100.0 * static_cast<double>(inside) / voxels;
}
BENCHMARK(BM_MarchingCubes)->Unit(benchmark::kMillisecond)->Iterations(5);

void BM_TaubinSmooth(benchmark::State& state) {
  const TriangleMesh surface = endo::anatomy::marching_cubes(tubular_volume(), 0.0f);
  for (auto _ : state) {
    state.PauseTiming();
    TriangleMesh m = surface;
    state.ResumeTiming();
    endo::anatomy::taubin_smooth(m, static_cast<int>(state.range(0)));
    benchmark::DoNotOptimize(m.vertices.data());
  }
  state.counters["vertices"] = static_cast<double>(surface.vertices.size());
}
BENCHMARK(BM_TaubinSmooth)->Arg(10)->Unit(benchmark::kMillisecond)->Iterations(3);

void BM_Decimate(benchmark::State& state) {
  const TriangleMesh surface = endo::anatomy::marching_cubes(tubular_volume(), 0.0f);
  size_t facets = 0;
  for (auto _ : state) {
    state.PauseTiming();
    TriangleMesh m = surface;
    state.ResumeTiming();
    endo::anatomy::decimate(m, static_cast<int>(surface.facets.size() / 4));
    facets = m.facets.size();
    benchmark::DoNotOptimize(m.vertices.data());
  }
  state.counters["facets_in"] = static_cast<double>(surface.facets.size());
  state.counters["facets_out"] = static_cast<double>(facets);
}
BENCHMARK(BM_Decimate)->Unit(benchmark::kMillisecond)->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
