#include "engine/anatomy/distance_transform.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>

#include "engine/error.h"

namespace endo::anatomy {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// 1-D squared distance transform of f along a line of n samples with squared
// spacing w (Felzenszwalb & Huttenlocher 2012, Algorithm 1): d[q] = min_r
// w (q − r)² + f[r]; arg[q] = the minimising r (−1 if every f is infinite).
// v (n ints) and z (n + 1 doubles) are scratch.
void envelope_1d(const double* f, int n, double w, double* d, int* arg, int* v, double* z) {
  int k = -1;
  for (int q = 0; q < n; ++q) {
    if (!(f[q] < kInf)) continue;
    if (k < 0) {
      k = 0;
      v[0] = q;
      z[0] = -kInf;
      z[1] = kInf;
      continue;
    }
    const double fq = f[q] + w * static_cast<double>(q) * static_cast<double>(q);
    double s = 0.0;
    for (;;) {
      const int r = v[k];
      // Intersection of the parabolas rooted at r and q (FH eq. (2.4) with the w factor).
      s = (fq - (f[r] + w * static_cast<double>(r) * static_cast<double>(r))) /
          (2.0 * w * static_cast<double>(q - r));
      if (s <= z[k] && k > 0) {
        --k;
        continue;
      }
      break;
    }
    if (s <= z[k]) {
      // k == 0 and the new parabola is below the first one everywhere to its right.
      v[0] = q;
      z[0] = -kInf;
      z[1] = kInf;
      continue;
    }
    ++k;
    v[k] = q;
    z[k] = s;
    z[k + 1] = kInf;
  }
  if (k < 0) {
    for (int q = 0; q < n; ++q) {
      d[q] = kInf;
      arg[q] = -1;
    }
    return;
  }
  int j = 0;
  for (int q = 0; q < n; ++q) {
    while (z[j + 1] < static_cast<double>(q)) ++j;
    const double dq = static_cast<double>(q - v[j]);
    d[q] = w * dq * dq + f[v[j]];
    arg[q] = v[j];
  }
}

void check_geometry(const Mask& mask) {
  const auto& g = mask.geometry;
  for (int a = 0; a < 3; ++a) {
    if (g.size[a] <= 0)
      throw InputError("distance_transform: mask size", "size[" + std::to_string(a) + "] = " + std::to_string(g.size[a]),
                       "a positive voxel count on every axis");
    if (!(g.spacing[a] > 0.0) || !std::isfinite(g.spacing[a]))
      throw InputError("distance_transform: mask spacing", "spacing[" + std::to_string(a) + "] = " + std::to_string(g.spacing[a]),
                       "a finite positive spacing");
  }
  if (mask.voxels.size() != g.voxel_count())
    throw InputError("distance_transform: mask voxels", std::to_string(mask.voxels.size()) + " values",
                     std::to_string(g.voxel_count()) + " (size[0]·size[1]·size[2])");
}

}  // namespace

FeatureTransform feature_transform(const Mask& mask, DistanceSide side) {
  check_geometry(mask);
  const auto& g = mask.geometry;
  const int nx = g.size[0], ny = g.size[1], nz = g.size[2];
  const std::size_t n = g.voxel_count();
  FeatureTransform out;
  out.squared_distance.geometry = g;
  out.squared_distance.voxels.assign(n, kInf);
  out.nearest.assign(n, -1);
  auto& D = out.squared_distance.voxels;
  auto& F = out.nearest;
  // Sources: voxels on the other side (distance 0, feature = themselves).
  for (std::size_t i = 0; i < n; ++i) {
    const bool inside = mask.voxels[i] != 0;
    const bool source = (side == DistanceSide::Inside) ? !inside : inside;
    if (source) {
      D[i] = 0.0;
      F[i] = static_cast<std::int64_t>(i);
    }
  }
  const int nmax = std::max(nx, std::max(ny, nz));
  std::vector<double> f(nmax), d(nmax), z(nmax + 1);
  std::vector<int> arg(nmax), v(nmax);
  std::vector<std::int64_t> feat(nmax);
  const std::array<std::size_t, 3> stride{1, static_cast<std::size_t>(nx),
                                          static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny)};
  const std::array<int, 3> len{nx, ny, nz};
  for (int axis = 0; axis < 3; ++axis) {
    const double w = g.spacing[axis] * g.spacing[axis];
    const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
    const int n_line = len[axis];
    for (int u = 0; u < len[a2]; ++u) {
      for (int t = 0; t < len[a1]; ++t) {
        const std::size_t base = static_cast<std::size_t>(t) * stride[a1] + static_cast<std::size_t>(u) * stride[a2];
        const std::size_t st = stride[axis];
        for (int q = 0; q < n_line; ++q) {
          f[q] = D[base + static_cast<std::size_t>(q) * st];
          feat[q] = F[base + static_cast<std::size_t>(q) * st];
        }
        envelope_1d(f.data(), n_line, w, d.data(), arg.data(), v.data(), z.data());
        for (int q = 0; q < n_line; ++q) {
          const std::size_t idx = base + static_cast<std::size_t>(q) * st;
          D[idx] = d[q];
          F[idx] = arg[q] >= 0 ? feat[arg[q]] : -1;
        }
      }
    }
  }
  return out;
}

Image<double> squared_distance_transform(const Mask& mask, DistanceSide side) {
  return feature_transform(mask, side).squared_distance;
}

Image<double> distance_transform(const Mask& mask, DistanceSide side) {
  Image<double> out = squared_distance_transform(mask, side);
  for (double& x : out.voxels) x = std::sqrt(x);
  return out;
}

}  // namespace endo::anatomy
