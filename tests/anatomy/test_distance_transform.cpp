// Exact Euclidean distance transform (Felzenszwalb & Huttenlocher 2012) against
// brute force on random anisotropic masks.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "engine/anatomy/distance_transform.h"
#include "engine/error.h"

namespace endo::anatomy {
namespace {

Mask random_mask(std::mt19937_64& rng, double fill) {
  std::uniform_int_distribution<int> dim(1, 9);
  std::uniform_real_distribution<double> sp(0.2e-3, 1.5e-3), u(0.0, 1.0);
  Mask m;
  m.geometry.size = {dim(rng), dim(rng), dim(rng)};
  m.geometry.spacing = Eigen::Vector3d(sp(rng), sp(rng), sp(rng));
  m.geometry.origin = Eigen::Vector3d(u(rng), u(rng), u(rng)) * 1e-2;
  m.voxels.resize(m.geometry.voxel_count());
  for (auto& v : m.voxels) v = u(rng) < fill ? 1 : 0;
  return m;
}

// Brute force: squared distance from each voxel on `side` to every voxel on the other side.
std::vector<double> brute(const Mask& m, DistanceSide side) {
  const auto& g = m.geometry;
  std::vector<double> out(g.voxel_count(), 0.0);
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const bool in = m.at(i, j, k) != 0;
        const bool on_side = side == DistanceSide::Inside ? in : !in;
        if (!on_side) continue;
        double best = std::numeric_limits<double>::infinity();
        for (int c = 0; c < g.size[2]; ++c)
          for (int b = 0; b < g.size[1]; ++b)
            for (int a = 0; a < g.size[0]; ++a) {
              const bool in2 = m.at(a, b, c) != 0;
              if (in2 == in) continue;
              const double dx = (i - a) * g.spacing[0], dy = (j - b) * g.spacing[1], dz = (k - c) * g.spacing[2];
              best = std::min(best, dx * dx + dy * dy + dz * dz);
            }
        out[g.linear_index(i, j, k)] = best;
      }
  return out;
}

TEST(DistanceTransform, EqualsBruteForceOnRandomAnisotropicMasks) {
  std::mt19937_64 rng(20261212);
  int compared = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const double fill = 0.05 + 0.9 * (trial % 10) / 9.0;
    const Mask m = random_mask(rng, fill);
    for (DistanceSide side : {DistanceSide::Inside, DistanceSide::Outside}) {
      const FeatureTransform ft = feature_transform(m, side);
      const Image<double> dist = distance_transform(m, side);
      const std::vector<double> ref = brute(m, side);
      const auto& g = m.geometry;
      for (std::size_t i = 0; i < ref.size(); ++i) {
        const double got = ft.squared_distance.voxels[i];
        if (std::isinf(ref[i])) {
          EXPECT_TRUE(std::isinf(got)) << "trial " << trial << " voxel " << i;
          EXPECT_EQ(ft.nearest[i], -1);
          continue;
        }
        ASSERT_NEAR(std::sqrt(got), std::sqrt(ref[i]), 1e-12) << "trial " << trial << " voxel " << i;
        ASSERT_NEAR(dist.voxels[i], std::sqrt(ref[i]), 1e-12);
        // The feature is a voxel on the other side at exactly that distance.
        const std::int64_t f = ft.nearest[i];
        ASSERT_GE(f, 0);
        const bool in_i = m.voxels[i] != 0, in_f = m.voxels[static_cast<std::size_t>(f)] != 0;
        if (ref[i] > 0.0) {
          EXPECT_NE(in_i, in_f);
        } else {
          EXPECT_EQ(f, static_cast<std::int64_t>(i));
        }
        const std::int64_t nxy = static_cast<std::int64_t>(g.size[0]) * g.size[1];
        const auto ii = static_cast<std::int64_t>(i);
        const double dx = static_cast<double>(ii % g.size[0] - f % g.size[0]) * g.spacing[0];
        const double dy = static_cast<double>((ii / g.size[0]) % g.size[1] - (f / g.size[0]) % g.size[1]) * g.spacing[1];
        const double dz = static_cast<double>(ii / nxy - f / nxy) * g.spacing[2];
        EXPECT_NEAR(std::sqrt(dx * dx + dy * dy + dz * dz), std::sqrt(ref[i]), 1e-12);
        ++compared;
      }
    }
  }
  EXPECT_GT(compared, 10000);
}

// A single outside voxel in the middle of a box: the distance is the
// anisotropic Euclidean norm of the index offset, everywhere.
TEST(DistanceTransform, SingleSeedGivesAnisotropicNorm) {
  Mask m;
  m.geometry.size = {7, 5, 9};
  m.geometry.spacing = Eigen::Vector3d(0.3e-3, 0.7e-3, 1.1e-3);
  m.voxels.assign(m.geometry.voxel_count(), 1);
  m.at(2, 3, 4) = 0;
  const Image<double> d = distance_transform(m);
  for (int k = 0; k < 9; ++k)
    for (int j = 0; j < 5; ++j)
      for (int i = 0; i < 7; ++i) {
        const double e = std::sqrt(std::pow((i - 2) * 0.3e-3, 2) + std::pow((j - 3) * 0.7e-3, 2) +
                                   std::pow((k - 4) * 1.1e-3, 2));
        EXPECT_NEAR(d.at(i, j, k), e, 1e-15);
      }
}

TEST(DistanceTransform, AllInsideIsInfiniteAndBadGeometryThrows) {
  Mask m;
  m.geometry.size = {3, 3, 3};
  m.voxels.assign(27, 1);
  const Image<double> d = distance_transform(m);
  for (double v : d.voxels) EXPECT_TRUE(std::isinf(v));
  const Image<double> o = distance_transform(m, DistanceSide::Outside);
  for (double v : o.voxels) EXPECT_EQ(v, 0.0);
  m.geometry.spacing[1] = 0.0;
  EXPECT_THROW(distance_transform(m), InputError);
  m.geometry.spacing[1] = 1.0;
  m.voxels.resize(26);
  EXPECT_THROW(distance_transform(m), InputError);
}

}  // namespace
}  // namespace endo::anatomy
