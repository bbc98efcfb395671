#include "engine/anatomy/segmentation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "engine/error.h"

namespace endo::anatomy {

namespace {

constexpr const char* kWhere = "SegmentationParams";

struct Offset {
  int di, dj, dk;
};

// The 6-, 18- or 26-neighbourhood: offsets in {−1,0,1}³ \ {0} with at most 1, 2
// or 3 non-zero components (Kong & Rosenfeld 1989).
std::vector<Offset> neighbourhood(int connectivity) {
  const int max_nonzero = connectivity == 6 ? 1 : connectivity == 18 ? 2 : 3;
  std::vector<Offset> out;
  for (int dk = -1; dk <= 1; ++dk)
    for (int dj = -1; dj <= 1; ++dj)
      for (int di = -1; di <= 1; ++di) {
        const int nz = (di != 0) + (dj != 0) + (dk != 0);
        if (nz > 0 && nz <= max_nonzero) out.push_back({di, dj, dk});
      }
  return out;
}

std::string fmt(double v, const char* f = "%.4g") {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

std::string window_text(const SegmentationParams& p) {
  return "[" + fmt(p.lower_hu) + ", " + fmt(p.upper_hu) + "] HU";
}

}  // namespace

// Holes of `mask` inside [lo, hi] (the foreground's bounding box): the box is
// grown by one voxel and clipped to the volume; everything outside it is
// background connected to the border, and so is every background voxel on its faces.
static std::array<std::size_t, 2> fill_holes_in_box(Mask& mask, int background_connectivity, std::array<int, 3> lo,
                                             std::array<int, 3> hi) {
  const auto& g = mask.geometry;
  if (hi[0] < lo[0]) return {0, 0};
  for (int a = 0; a < 3; ++a) {
    lo[a] = std::max(0, lo[a] - 1);
    hi[a] = std::min(g.size[a] - 1, hi[a] + 1);
  }
  const int bx = hi[0] - lo[0] + 1, by = hi[1] - lo[1] + 1, bz = hi[2] - lo[2] + 1;
  // 0 unvisited background, 1 foreground, 2 background reached from outside
  std::vector<std::uint8_t> box(std::size_t(bx) * std::size_t(by) * std::size_t(bz));
  auto bidx = [&](int i, int j, int k) {
    return std::size_t(i - lo[0]) + std::size_t(bx) * (std::size_t(j - lo[1]) + std::size_t(by) * std::size_t(k - lo[2]));
  };
  std::vector<std::array<int, 3>> queue;
  for (int k = lo[2]; k <= hi[2]; ++k)
    for (int j = lo[1]; j <= hi[1]; ++j)
      for (int i = lo[0]; i <= hi[0]; ++i) {
        std::uint8_t& b = box[bidx(i, j, k)];
        b = mask.at(i, j, k) ? 1 : 0;
        const bool face = i == lo[0] || i == hi[0] || j == lo[1] || j == hi[1] || k == lo[2] || k == hi[2];
        if (face && b == 0) {
          b = 2;
          queue.push_back({i, j, k});
        }
      }
  const auto nbh = neighbourhood(background_connectivity);
  for (std::size_t head = 0; head < queue.size(); ++head) {
    const auto [i, j, k] = queue[head];
    for (const Offset& o : nbh) {
      const int a = i + o.di, b = j + o.dj, c = k + o.dk;
      if (a < lo[0] || b < lo[1] || c < lo[2] || a > hi[0] || b > hi[1] || c > hi[2]) continue;
      std::uint8_t& v = box[bidx(a, b, c)];
      if (v != 0) continue;
      v = 2;
      queue.push_back({a, b, c});
    }
  }
  // What is left at 0 are holes; count their components (same connectivity).
  std::size_t components = 0, voxels = 0;
  std::vector<std::array<int, 3>> hole;
  for (int k = lo[2]; k <= hi[2]; ++k)
    for (int j = lo[1]; j <= hi[1]; ++j)
      for (int i = lo[0]; i <= hi[0]; ++i) {
        if (box[bidx(i, j, k)] != 0) continue;
        ++components;
        hole.clear();
        hole.push_back({i, j, k});
        box[bidx(i, j, k)] = 1;
        for (std::size_t head = 0; head < hole.size(); ++head) {
          const auto [x, y, z] = hole[head];
          mask.at(x, y, z) = 1;
          ++voxels;
          for (const Offset& o : nbh) {
            const int a = x + o.di, b = y + o.dj, c = z + o.dk;
            if (a < lo[0] || b < lo[1] || c < lo[2] || a > hi[0] || b > hi[1] || c > hi[2]) continue;
            std::uint8_t& v = box[bidx(a, b, c)];
            if (v != 0) continue;
            v = 1;
            hole.push_back({a, b, c});
          }
        }
      }
  return {components, voxels};
}

std::array<std::size_t, 2> fill_mask_holes(Mask& mask, int background_connectivity) {
  if (background_connectivity != 6 && background_connectivity != 18 && background_connectivity != 26)
    throw InputError("fill_mask_holes: background_connectivity", std::to_string(background_connectivity), "6, 18 or 26");
  const auto& g = mask.geometry;
  if (mask.voxels.size() != g.voxel_count())
    throw InputError("fill_mask_holes: mask", std::to_string(mask.voxels.size()) + " voxels",
                     std::to_string(g.voxel_count()) + " voxels (its geometry)");
  std::array<int, 3> lo{g.size[0], g.size[1], g.size[2]}, hi{-1, -1, -1};
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j) {
      const std::uint8_t* row = &mask.voxels[g.linear_index(0, j, k)];
      for (int i = 0; i < g.size[0]; ++i)
        if (row[i]) {
          lo = {std::min(lo[0], i), std::min(lo[1], j), std::min(lo[2], k)};
          hi = {std::max(hi[0], i), std::max(hi[1], j), std::max(hi[2], k)};
        }
    }
  return fill_holes_in_box(mask, background_connectivity, lo, hi);
}

Mask segment_region_growing(const Volume& volume, const SegmentationParams& params, SegmentationReport* report) {
  const ImageGeometry& g = volume.geometry;
  if (volume.voxels.size() != g.voxel_count() || g.voxel_count() == 0)
    throw InputError("segment_region_growing: volume", std::to_string(volume.voxels.size()) + " voxels",
                     std::to_string(g.voxel_count()) + " voxels (its geometry), at least one");
  if (params.connectivity != 6 && params.connectivity != 18 && params.connectivity != 26)
    throw InputError(std::string(kWhere) + ".connectivity", std::to_string(params.connectivity), "6, 18 or 26");
  if (!std::isfinite(params.lower_hu) || !std::isfinite(params.upper_hu) || !(params.lower_hu < params.upper_hu))
    throw InputError(std::string(kWhere) + ".lower_hu/upper_hu", "window " + window_text(params),
                     "finite bounds with lower_hu < upper_hu");
  if (!std::isfinite(params.max_volume_fraction) || params.max_volume_fraction <= 0 || params.max_volume_fraction > 1)
    throw InputError(std::string(kWhere) + ".max_volume_fraction", fmt(params.max_volume_fraction), "a fraction in (0, 1]");
  if (params.seeds.empty()) throw InputError(std::string(kWhere) + ".seeds", "no seeds", "at least one seed point in the lumen");

  // Seeds → voxels, each checked.
  std::vector<std::array<int, 3>> seed_voxels;
  for (std::size_t s = 0; s < params.seeds.size(); ++s) {
    const Eigen::Vector3d& p = params.seeds[s];
    const std::string where = std::string(kWhere) + ".seeds[" + std::to_string(s) + "]";
    const std::string at = "seed " + std::to_string(s) + " at (" + fmt(p.x() * 1e3, "%.1f") + ", " + fmt(p.y() * 1e3, "%.1f") +
                           ", " + fmt(p.z() * 1e3, "%.1f") + ") mm";
    if (!p.allFinite()) throw InputError(where, "seed " + std::to_string(s) + " has a non-finite coordinate", "a finite point");
    const Eigen::Vector3d c = g.physical_to_index(p);
    const int i = int(std::lround(c.x())), j = int(std::lround(c.y())), k = int(std::lround(c.z()));
    if (!g.contains(i, j, k))
      throw InputError(where,
                       at + " lies outside the volume (voxel (" + std::to_string(i) + ", " + std::to_string(j) + ", " +
                           std::to_string(k) + ") of " + std::to_string(g.size[0]) + "×" + std::to_string(g.size[1]) + "×" +
                           std::to_string(g.size[2]) + ")",
                       "a seed inside the image");
    const float v = volume.at(i, j, k);
    if (!(v >= params.lower_hu && v <= params.upper_hu))
      throw InputError(where,
                       at + " has " + fmt(v, "%.0f") + " HU, outside the window " + window_text(params) +
                           ": it is not in a contrast-filled vessel",
                       "a seed in the lumen, whose intensity lies inside the window");
    seed_voxels.push_back({i, j, k});
  }

  Mask mask;
  mask.geometry = g;
  mask.voxels.assign(g.voxel_count(), 0);
  SegmentationReport rep;
  const std::size_t total = g.voxel_count();
  const std::size_t limit = static_cast<std::size_t>(params.max_volume_fraction * double(total));
  std::array<int, 3> lo{g.size[0], g.size[1], g.size[2]}, hi{-1, -1, -1};
  const auto nbh = neighbourhood(params.connectivity);
  const float lower = params.lower_hu, upper = params.upper_hu;
  std::vector<std::array<int, 3>> queue;  // explicit FIFO (no recursion)
  std::size_t grown = 0;

  auto fill_report = [&](std::size_t count) {
    rep.grown_voxels = grown;
    rep.voxel_count = count;
    rep.volume_fraction = double(count) / double(total);
    rep.volume_m3 = double(count) * g.spacing.prod() * std::abs(g.direction.determinant());
    rep.bbox_min = lo;
    rep.bbox_max = hi;
    if (report) *report = rep;
  };

  for (const auto& sv : seed_voxels) {
    if (mask.at(sv[0], sv[1], sv[2])) continue;  // already reached from an earlier seed
    ++rep.components_reached;
    queue.clear();
    queue.push_back(sv);
    mask.at(sv[0], sv[1], sv[2]) = 1;
    for (std::size_t head = 0; head < queue.size(); ++head) {
      const auto [i, j, k] = queue[head];
      ++grown;
      lo = {std::min(lo[0], i), std::min(lo[1], j), std::min(lo[2], k)};
      hi = {std::max(hi[0], i), std::max(hi[1], j), std::max(hi[2], k)};
      if (grown > limit) {
        fill_report(grown);
        throw InputError(std::string(kWhere) + ".lower_hu/upper_hu",
                         "region growing leaked: from seed " + std::to_string(&sv - seed_voxels.data()) + " it passed " +
                             fmt(100.0 * params.max_volume_fraction) + " % of the volume (" + std::to_string(grown) +
                             " voxels) with the window " + window_text(params),
                         "a window that separates the contrast-filled lumen from the surrounding tissue "
                         "(or a larger max_volume_fraction)");
      }
      for (const Offset& o : nbh) {
        const int a = i + o.di, b = j + o.dj, c = k + o.dk;
        if (!g.contains(a, b, c)) continue;
        const std::size_t v = g.linear_index(a, b, c);
        if (mask.voxels[v]) continue;
        const float x = volume.voxels[v];
        if (x < lower || x > upper) continue;
        mask.voxels[v] = 1;
        queue.push_back({a, b, c});
      }
    }
  }

  std::size_t count = grown;
  if (params.fill_holes) {
    // Background connectivity complementary to the foreground's (Kong & Rosenfeld 1989).
    const int bg_conn = params.connectivity == 6 ? 26 : 6;
    const auto [holes, voxels] = fill_holes_in_box(mask, bg_conn, lo, hi);
    rep.holes_filled = holes;
    rep.hole_voxels = voxels;
    count += voxels;
  }
  fill_report(count);
  return mask;
}

double dice(const Mask& a, const Mask& b) {
  if (a.geometry.size != b.geometry.size || a.voxels.size() != b.voxels.size())
    throw InputError("dice", "masks of " + std::to_string(a.voxels.size()) + " and " + std::to_string(b.voxels.size()) + " voxels",
                     "two masks on the same grid");
  std::size_t na = 0, nb = 0, both = 0;
  for (std::size_t v = 0; v < a.voxels.size(); ++v) {
    const bool x = a.voxels[v] != 0, y = b.voxels[v] != 0;
    na += x;
    nb += y;
    both += x && y;
  }
  if (na + nb == 0) return 1.0;
  return 2.0 * double(both) / double(na + nb);
}

}  // namespace endo::anatomy
