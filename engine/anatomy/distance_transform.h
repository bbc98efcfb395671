// Exact Euclidean distance transform of a lumen mask (anisotropic spacing).
//
// Felzenszwalb & Huttenlocher, "Distance Transforms of Sampled Functions",
// Theory of Computing 8 (2012) 415–428: the squared distance transform is
// separable, D(p) = min_q Σ_a s_a² (p_a − q_a)² + f(q), computed by one pass
// per axis of the 1-D lower envelope of parabolas s_a²(p − q)² + f(q)
// (their Algorithm 1, with the intersection of two parabolas divided by s_a²).
// Linear time in the voxel count, exact up to floating-point rounding.
//
// Distances are between voxel CENTRES, in metres: for a voxel on `side`, the
// distance to the nearest voxel centre on the other side. Voxels on the other
// side get 0. Voxels outside the image are not considered (a vessel cut by the
// volume border is open there). The direction matrix must be orthonormal (it
// is for NRRD/ITK images), so physical distance = |spacing ⊙ Δindex|.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/anatomy/image.h"

namespace endo::anatomy {

enum class DistanceSide {
  Inside,   // distance of each lumen voxel (mask != 0) to the nearest outside voxel
  Outside,  // distance of each outside voxel (mask == 0) to the nearest lumen voxel
};

// Squared distances, m². +infinity where the other side has no voxel at all.
Image<double> squared_distance_transform(const Mask& mask, DistanceSide side = DistanceSide::Inside);

// Distances, m (square root of the above).
Image<double> distance_transform(const Mask& mask, DistanceSide side = DistanceSide::Inside);

// Squared distance plus the feature transform: for every voxel, the linear
// index of the nearest voxel centre on the other side (its own index for a
// voxel on the other side; -1 where the other side is empty). Among equally
// near voxels the one kept is deterministic (the lower envelope's first).
struct FeatureTransform {
  Image<double> squared_distance;    // m²
  std::vector<std::int64_t> nearest;  // linear voxel index, -1 if none
};
FeatureTransform feature_transform(const Mask& mask, DistanceSide side = DistanceSide::Inside);

}  // namespace endo::anatomy
