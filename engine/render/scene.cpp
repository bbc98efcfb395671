// The static scene (lumen, wall colouring, fluoroscopy background volume) and
// the CPU ray march of the CT background (see render.h).
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <vector>
#include <string>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include "engine/contact/geometry.h"
#include "engine/error.h"
#include "engine/render/render.h"

namespace endo::render {

namespace {

// Max over the vertices of `fine` of their distance to `coarse` (one-sided
// Hausdorff distance sampled at the vertices; Garland & Heckbert's error
// measure is the quadric, this is the geometric one). The coarse facets are
// binned by their bounding boxes (inflated by `reach`) in 2 mm cells; a vertex
// is tested against the facets of its cell (then of the 27 around it): a vertex
// farther than `reach` from every binned facet counts as infinitely far
// (conservative: the level of detail is then never used).
double surface_deviation(const anatomy::TriangleMesh& fine, const anatomy::TriangleMesh& coarse, double reach = 1e-3) {
  if (coarse.facets.empty()) return std::numeric_limits<double>::infinity();
  const auto b = anatomy::bounds(fine);
  const double cell = 2e-3;
  const Vec3 origin = b[0] - Vec3::Constant(reach + cell);
  std::array<int, 3> dims{};
  for (int a = 0; a < 3; ++a)
    dims[static_cast<std::size_t>(a)] = static_cast<int>((b[1][a] - origin[a] + reach + cell) / cell) + 1;
  auto cell_of = [&](const Vec3& p) {
    std::array<int, 3> c{};
    for (int a = 0; a < 3; ++a)
      c[static_cast<std::size_t>(a)] =
          std::clamp(static_cast<int>(std::floor((p[a] - origin[a]) / cell)), 0, dims[static_cast<std::size_t>(a)] - 1);
    return c;
  };
  auto index = [&](int i, int j, int k) { return static_cast<std::size_t>(i + dims[0] * (j + dims[1] * k)); };
  std::vector<std::vector<int>> bins(static_cast<std::size_t>(dims[0]) * dims[1] * dims[2]);
  for (std::size_t f = 0; f < coarse.facets.size(); ++f) {
    Eigen::AlignedBox3d box;
    for (int v : coarse.facets[f]) box.extend(coarse.vertices[static_cast<std::size_t>(v)]);
    const auto c0 = cell_of(box.min() - Vec3::Constant(reach)), c1 = cell_of(box.max() + Vec3::Constant(reach));
    for (int k = c0[2]; k <= c1[2]; ++k)
      for (int j = c0[1]; j <= c1[1]; ++j)
        for (int i = c0[0]; i <= c1[0]; ++i) bins[index(i, j, k)].push_back(static_cast<int>(f));
  }
  double worst = 0.0;
  for (const Vec3& p : fine.vertices) {
    const auto c = cell_of(p);
    double best = std::numeric_limits<double>::infinity();
    auto test = [&](std::size_t bin) {
      for (int f : bins[bin]) {
        const auto& t = coarse.facets[static_cast<std::size_t>(f)];
        const Vec3 q = contact::closest_point_on_triangle(p, coarse.vertices[static_cast<std::size_t>(t[0])],
                                                          coarse.vertices[static_cast<std::size_t>(t[1])],
                                                          coarse.vertices[static_cast<std::size_t>(t[2])])
                           .point;
        best = std::min(best, (q - p).squaredNorm());
      }
    };
    test(index(c[0], c[1], c[2]));
    if (!(best <= reach * reach))
      for (int k = std::max(0, c[2] - 1); k <= std::min(dims[2] - 1, c[2] + 1); ++k)
        for (int j = std::max(0, c[1] - 1); j <= std::min(dims[1] - 1, c[1] + 1); ++j)
          for (int i = std::max(0, c[0] - 1); i <= std::min(dims[0] - 1, c[0] + 1); ++i) test(index(i, j, k));
    worst = std::max(worst, best <= reach * reach ? std::sqrt(best) : std::numeric_limits<double>::infinity());
  }
  return worst;
}

double mean_edge(const anatomy::TriangleMesh& m) {
  double sum = 0.0;
  for (const auto& f : m.facets)
    for (std::size_t k = 0; k < 3; ++k)
      sum += (m.vertices[static_cast<std::size_t>(f[k])] - m.vertices[static_cast<std::size_t>(f[(k + 1) % 3])]).norm();
  return m.facets.empty() ? 0.0 : sum / (3.0 * static_cast<double>(m.facets.size()));
}

// Vertex clustering (Rossignac & Borrel 1993): the vertices in each cube of
// edge `cell` merge into their mean; a facet keeps its orientation with its
// vertices replaced by their clusters, and is dropped when two of them fall in
// one cluster or when it repeats a kept facet. Unlike quadric edge collapse,
// which on a straight tube collapses the axial edges until the facets span
// centimetres, the clusters sample the surface uniformly, so the per-vertex
// grade colours and dents keep a resolution of ~`cell`.
anatomy::TriangleMesh cluster_vertices(const anatomy::TriangleMesh& m, double cell) {
  anatomy::TriangleMesh out;
  const Vec3 origin = anatomy::bounds(m)[0];
  std::map<std::array<long, 3>, int> cluster_of_cell;
  std::vector<int> cluster(m.vertices.size());
  std::vector<int> members;
  for (std::size_t v = 0; v < m.vertices.size(); ++v) {
    std::array<long, 3> key{};
    for (int a = 0; a < 3; ++a)
      key[static_cast<std::size_t>(a)] = static_cast<long>(std::floor((m.vertices[v][a] - origin[a]) / cell));
    const auto [it, added] = cluster_of_cell.try_emplace(key, static_cast<int>(out.vertices.size()));
    if (added) {
      out.vertices.push_back(Vec3::Zero());
      members.push_back(0);
    }
    cluster[v] = it->second;
    out.vertices[static_cast<std::size_t>(it->second)] += m.vertices[v];
    ++members[static_cast<std::size_t>(it->second)];
  }
  for (std::size_t c = 0; c < out.vertices.size(); ++c) out.vertices[c] /= static_cast<double>(members[c]);
  std::map<std::array<int, 3>, int> seen;  // sorted cluster triple → kept
  for (const auto& f : m.facets) {
    const std::array<int, 3> t{cluster[static_cast<std::size_t>(f[0])], cluster[static_cast<std::size_t>(f[1])],
                               cluster[static_cast<std::size_t>(f[2])]};
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) continue;
    std::array<int, 3> key = t;
    std::sort(key.begin(), key.end());
    if (!seen.emplace(key, 1).second) continue;
    out.facets.push_back(t);
  }
  return out;
}

}  // namespace

Scene make_scene(anatomy::TriangleMesh lumen, anatomy::Volume ct, const anatomy::Mask& lumen_mask,
                 const anatomy::CenterlineGraph& centerline, const anatomy::GradingWeights& weights,
                 double blood_hu) {
  if (lumen.vertices.empty() || lumen.facets.empty())
    throw InputError("Scene.lumen", "an empty mesh", "a closed lumen surface with facets");
  for (std::size_t i = 0; i < lumen.vertices.size(); ++i)
    if (!lumen.vertices[i].allFinite())
      throw InputError("Scene.lumen.vertices[" + std::to_string(i) + "]", "a non-finite vertex", "finite metres");
  const int n = static_cast<int>(lumen.vertices.size());
  for (std::size_t f = 0; f < lumen.facets.size(); ++f)
    for (int v : lumen.facets[f])
      if (v < 0 || v >= n)
        throw InputError("Scene.lumen.facets[" + std::to_string(f) + "]", "vertex index " + std::to_string(v),
                         "an index in [0, " + std::to_string(n) + ")");
  ct = blood_filled_ct(std::move(ct), lumen_mask, blood_hu);
  Scene scene;
  scene.lumen_normals = anatomy::vertex_normals(lumen);
  scene.weights = weights;
  bool has_points = false;
  for (const auto& b : centerline.branches) has_points = has_points || !b.points.empty();
  if (has_points) {
    anatomy::validate_grading_weights(weights, centerline);
    scene.lookup = std::make_shared<anatomy::CenterlineLookup>(centerline);
  }
  if (lumen.facets.size() >= kLodMinFacets) {
    scene.lumen_lod = cluster_vertices(lumen, kLodCellEdges * mean_edge(lumen));
    scene.lumen_lod_error_m = surface_deviation(lumen, scene.lumen_lod);
    scene.lumen_lod_far = cluster_vertices(lumen, kLodFarCellEdges * mean_edge(lumen));
    scene.lumen_lod_far_error_m = surface_deviation(lumen, scene.lumen_lod_far);
  }
  scene.lumen = std::move(lumen);
  scene.ct = std::move(ct);
  return scene;
}

anatomy::Volume blood_filled_ct(anatomy::Volume ct, const anatomy::Mask& lumen_mask, double blood_hu) {
  if (ct.voxels.size() != ct.geometry.voxel_count())
    throw InputError("Scene.ct", std::to_string(ct.voxels.size()) + " voxels",
                     std::to_string(ct.geometry.voxel_count()) + " (the geometry's size)");
  if (!lumen_mask.voxels.empty()) {
    if (lumen_mask.geometry.size != ct.geometry.size || lumen_mask.voxels.size() != ct.voxels.size())
      throw InputError("Scene.lumen_mask", "a mask whose size differs from the CT's", "the CT volume's geometry");
    for (std::size_t i = 0; i < ct.voxels.size(); ++i)
      if (lumen_mask.voxels[i]) ct.voxels[i] = static_cast<float>(blood_hu);
  }
  return ct;
}

std::vector<float> ct_line_integrals(const anatomy::Volume& ct, const CArm& carm, double mu_water_per_m,
                                     const std::atomic<bool>* cancel) {
  validate_carm(carm);
  const int W = carm.pixels_u, H = carm.pixels_v;
  std::vector<float> out(static_cast<std::size_t>(W) * static_cast<std::size_t>(H), 0.0f);
  const auto& g = ct.geometry;
  if (ct.voxels.empty() || g.voxel_count() == 0) return out;
  const CArmAxes axes = carm_axes(carm.primary_rad, carm.secondary_rad);
  const Vec3 S = carm_source(carm), D = carm_detector_center(carm);
  const double pu = carm.detector_width_m / W, pv = carm.detector_height_m / H;
  const Eigen::Matrix3d to_index = g.direction.inverse();
  const double step = g.spacing.minCoeff();  // one sample per smallest voxel edge (midpoint rule)
  const Vec3 s_idx = g.physical_to_index(S);
  const int nx = g.size[0], ny = g.size[1], nz = g.size[2];
  auto sample = [&](const Vec3& q) {  // trilinear, clamped to the edge voxels
    const double x = std::clamp(q.x(), 0.0, nx - 1.0), y = std::clamp(q.y(), 0.0, ny - 1.0),
                 z = std::clamp(q.z(), 0.0, nz - 1.0);
    const int i = std::min(static_cast<int>(x), std::max(nx - 2, 0)), j = std::min(static_cast<int>(y), std::max(ny - 2, 0)),
              k = std::min(static_cast<int>(z), std::max(nz - 2, 0));
    const double fx = x - i, fy = y - j, fz = z - k;
    const int i1 = std::min(i + 1, nx - 1), j1 = std::min(j + 1, ny - 1), k1 = std::min(k + 1, nz - 1);
    auto v = [&](int a, int b, int c) { return static_cast<double>(ct.voxels[g.linear_index(a, b, c)]); };
    const double c00 = v(i, j, k) * (1 - fx) + v(i1, j, k) * fx, c10 = v(i, j1, k) * (1 - fx) + v(i1, j1, k) * fx;
    const double c01 = v(i, j, k1) * (1 - fx) + v(i1, j, k1) * fx, c11 = v(i, j1, k1) * (1 - fx) + v(i1, j1, k1) * fx;
    return (c00 * (1 - fy) + c10 * fy) * (1 - fz) + (c01 * (1 - fy) + c11 * fy) * fz;
  };
  for (int row = 0; row < H; ++row) {
    if (cancel && cancel->load(std::memory_order_relaxed)) break;
    for (int col = 0; col < W; ++col) {
      const Vec3 Q = D + axes.u * ((col - 0.5 * (W - 1)) * pu) + axes.v * ((row - 0.5 * (H - 1)) * pv);
      const double len = (Q - S).norm();
      const Vec3 dir = (Q - S) / len;
      const Vec3 d_idx = (to_index * dir).cwiseQuotient(g.spacing);  // index units per metre
      // Slab intersection with the voxel box [−0.5, size − 0.5] (Kay & Kajiya 1986).
      double t0 = 0.0, t1 = len;
      for (int a = 0; a < 3; ++a) {
        const double lo = -0.5, hi = g.size[static_cast<std::size_t>(a)] - 0.5;
        if (std::abs(d_idx[a]) < 1e-300) {
          if (s_idx[a] < lo || s_idx[a] > hi) t1 = -1.0;
          continue;
        }
        double ta = (lo - s_idx[a]) / d_idx[a], tb = (hi - s_idx[a]) / d_idx[a];
        if (ta > tb) std::swap(ta, tb);
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
      }
      if (!(t1 > t0)) continue;
      const int n = std::max(1, static_cast<int>(std::ceil((t1 - t0) / step)));
      const double dt = (t1 - t0) / n;
      double sum_hu_term = 0.0;
      for (int s = 0; s < n; ++s) {
        const double t = t0 + (s + 0.5) * dt;
        // μ = μ_water (1 + HU/1000), clamped at 0 (definition of the Hounsfield unit).
        sum_hu_term += std::max(0.0, 1.0 + sample(s_idx + d_idx * t) / 1000.0);
      }
      out[static_cast<std::size_t>(row) * static_cast<std::size_t>(W) + static_cast<std::size_t>(col)] =
          static_cast<float>(mu_water_per_m * sum_hu_term * dt);
    }
  }
  return out;
}

}  // namespace endo::render
