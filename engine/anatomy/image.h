// Image volumes on a regular grid, NRRD/ITK conventions.
//
// Voxel (i, j, k) has its centre at  origin + direction * (spacing ⊙ (i, j, k))
// in LPS patient space. Units: metres inside the engine (NRRD and MetaImage
// files are millimetres; the readers and writers convert). Storage is i-fastest:
// linear index = i + size[0] * (j + size[1] * k).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <Eigen/LU>

namespace endo::anatomy {

struct ImageGeometry {
  std::array<int, 3> size{0, 0, 0};                       // voxels along i, j, k
  Eigen::Vector3d spacing{1.0, 1.0, 1.0};                 // m, > 0
  Eigen::Vector3d origin{0.0, 0.0, 0.0};                  // m, LPS, centre of voxel (0,0,0)
  Eigen::Matrix3d direction = Eigen::Matrix3d::Identity();  // columns: unit i, j, k axes in LPS

  std::size_t voxel_count() const {
    return static_cast<std::size_t>(size[0]) * static_cast<std::size_t>(size[1]) *
           static_cast<std::size_t>(size[2]);
  }
  std::size_t linear_index(int i, int j, int k) const {
    return static_cast<std::size_t>(i) +
           static_cast<std::size_t>(size[0]) *
               (static_cast<std::size_t>(j) + static_cast<std::size_t>(size[1]) * static_cast<std::size_t>(k));
  }
  bool contains(int i, int j, int k) const {
    return i >= 0 && j >= 0 && k >= 0 && i < size[0] && j < size[1] && k < size[2];
  }
  // Continuous index (i, j, k) → physical point (m, LPS).
  Eigen::Vector3d index_to_physical(const Eigen::Vector3d& ijk) const {
    return origin + direction * spacing.cwiseProduct(ijk);
  }
  // Physical point → continuous index (inverse of index_to_physical).
  Eigen::Vector3d physical_to_index(const Eigen::Vector3d& p) const {
    return (direction.inverse() * (p - origin)).cwiseQuotient(spacing);
  }
};

template <class T>
struct Image {
  ImageGeometry geometry;
  std::vector<T> voxels;  // geometry.voxel_count() values, i fastest

  T& at(int i, int j, int k) { return voxels[geometry.linear_index(i, j, k)]; }
  const T& at(int i, int j, int k) const { return voxels[geometry.linear_index(i, j, k)]; }
};

using Volume = Image<float>;        // intensities (Hounsfield units for CT)
using Mask = Image<std::uint8_t>;   // 1 inside the lumen, 0 outside

}  // namespace endo::anatomy
