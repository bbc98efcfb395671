// Semi-automatic segmentation of the contrast-filled lumen (seed 0 II.A).
//
// Seeded region growing inside an intensity window: the user (or a scenario)
// places seeds in the vessels; every voxel connected to a seed through voxels
// whose intensity lies in [lower_hu, upper_hu] joins the mask. Then holes —
// background components not connected to the volume border — are filled, so
// the lumen is solid before marching cubes.
//
// Digital topology (Kong & Rosenfeld 1989, "Digital topology: introduction and
// survey"): the foreground grows with the chosen 6-, 18- or 26-connectivity and
// the background, for hole filling, uses the complementary one (6 ↔ 26, 18 ↔ 6),
// so a hole is exactly what a closed foreground surface encloses.
#pragma once

#include <array>
#include <cstddef>
#include <vector>

#include <Eigen/Core>
#include <Eigen/LU>  // image.h calls Matrix3d::inverse() but includes only <Eigen/Core>

#include "engine/anatomy/image.h"

namespace endo::anatomy {

struct SegmentationParams {
  std::vector<Eigen::Vector3d> seeds;  // physical points (m, LPS) inside the lumen; at least one
  float lower_hu = 150.0f;             // intensity window, inclusive, lower < upper
  float upper_hu = 700.0f;
  int connectivity = 6;                // 6, 18 or 26
  bool fill_holes = true;
  // A mask larger than this fraction of the volume is a leak (the window let the
  // growth escape into tissue): segment_region_growing throws instead of returning it.
  double max_volume_fraction = 0.25;
};

struct SegmentationReport {
  std::size_t voxel_count = 0;          // voxels in the returned mask (after hole filling)
  double volume_m3 = 0.0;               // voxel_count × voxel volume
  double volume_fraction = 0.0;         // voxel_count / all voxels
  int components_reached = 0;           // distinct connected components the seeds lie in
  std::array<int, 3> bbox_min{0, 0, 0};  // inclusive index bounds of the mask
  std::array<int, 3> bbox_max{-1, -1, -1};
  std::size_t grown_voxels = 0;         // voxels reached by region growing
  std::size_t holes_filled = 0;         // hole components filled
  std::size_t hole_voxels = 0;          // voxels added by hole filling
};

// Throws endo::InputError for an empty seed list, a seed outside the volume or
// whose voxel is outside the window (naming the seed index, its position in mm,
// its intensity and the window), a bad window or connectivity, or a leak
// (mask fraction above max_volume_fraction; growth stops as soon as it passes it).
// `report` (optional) is filled as far as the run got, also when it throws a leak.
Mask segment_region_growing(const Volume& volume, const SegmentationParams& params,
                            SegmentationReport* report = nullptr);

// Fills the background components of `mask` (connectivity `background_connectivity`,
// 6, 18 or 26) that do not reach the volume border. Returns {components, voxels} filled.
std::array<std::size_t, 2> fill_mask_holes(Mask& mask, int background_connectivity);

// Sørensen–Dice coefficient 2|A∩B| / (|A| + |B|); 1 for two empty masks.
// Throws InputError when the grids differ in size.
double dice(const Mask& a, const Mask& b);

}  // namespace endo::anatomy
