// Shared scenes for the renderer tests and the bench: a marching-cubes sphere
// and the renal phantom (lumen from the truth mask, Taubin-smoothed).
#pragma once

#include <cmath>
#include <memory>

#include <Eigen/Geometry>

#include "engine/anatomy/marching_cubes.h"
#include "engine/anatomy/phantom.h"
#include "engine/anatomy/surface_ops.h"
#include "engine/render/render.h"

namespace endo::render::testing {

// Closed sphere of radius r (m) at c, marching cubes of the field r − |x − c|
// on a grid of spacing h (outward CCW facets, mesh.h convention).
inline anatomy::TriangleMesh sphere_mesh(const Vec3& c, double r, double h) {
  anatomy::Image<float> field;
  const int n = static_cast<int>(std::ceil(2.0 * r / h)) + 5;
  field.geometry.size = {n, n, n};
  field.geometry.spacing = Vec3::Constant(h);
  field.geometry.origin = c - Vec3::Constant(0.5 * (n - 1) * h);
  field.voxels.resize(field.geometry.voxel_count());
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i)
        field.at(i, j, k) = static_cast<float>(
            r - (field.geometry.index_to_physical(Vec3(i, j, k)) - c).norm());
  return anatomy::marching_cubes(field, 0.0f);
}

inline std::shared_ptr<const Scene> sphere_scene(const Vec3& c, double r, double h) {
  return std::make_shared<const Scene>(
      make_scene(sphere_mesh(c, r, h), anatomy::Volume{}, anatomy::Mask{}, anatomy::CenterlineGraph{}, {}));
}

struct PhantomScene {
  anatomy::Phantom phantom;
  std::shared_ptr<const Scene> scene;
};

// The renal phantom at `spacing` (m) — cropped (small, for tests) or full
// size (the bench) — with its lumen surface and CT.
inline PhantomScene renal_scene(double spacing, bool cropped, int supersampling = 1) {
  anatomy::PhantomParams p;
  p.kind = anatomy::PhantomKind::Renal;
  p.spacing = Vec3::Constant(spacing);
  p.supersampling = supersampling;
  if (cropped) {
    p = anatomy::cropped_phantom_params(p, 20e-3);
  } else {
    // The default 512×512×400 field of view at the default spacing, scaled to `spacing`.
    const Vec3 fov(512 * 0.683e-3, 512 * 0.683e-3, 400 * 0.7e-3);
    for (int a = 0; a < 3; ++a) p.size[static_cast<std::size_t>(a)] = static_cast<int>(std::round(fov[a] / spacing));
  }
  PhantomScene out;
  out.phantom = anatomy::make_phantom(p);
  anatomy::TriangleMesh mesh = anatomy::marching_cubes(out.phantom.truth_mask);
  anatomy::taubin_smooth(mesh, 10);
  out.scene = std::make_shared<const Scene>(make_scene(std::move(mesh), out.phantom.volume, out.phantom.truth_mask,
                                                       out.phantom.truth_centerline, anatomy::GradingWeights{}));
  return out;
}

// The wire along the root branch and up the aorta: every `stride`-th truth
// centerline point up to `length` (m) of arclength.
// Over the last `drift` (m) the nodes move off the centerline towards the wall,
// up to drift_fraction of the local radius at the tip (through the grades).
inline std::vector<Vec3> wire_along_centerline(const anatomy::Phantom& ph, double length, int stride = 8,
                                               double drift = 0.0, double drift_fraction = 0.0) {
  std::vector<anatomy::CenterlinePoint> pts_used;
  std::vector<double> s_used;
  double s0 = 0.0;
  for (int b : {0, 1}) {
    const auto& pts = ph.truth_centerline.branches[static_cast<std::size_t>(b)].points;
    for (std::size_t i = 0; i < pts.size(); i += static_cast<std::size_t>(stride)) {
      if (s0 + pts[i].arclength > length) break;
      pts_used.push_back(pts[i]);
      s_used.push_back(s0 + pts[i].arclength);
    }
    s0 += pts.back().arclength;
  }
  std::vector<Vec3> nodes;
  for (std::size_t i = 0; i < pts_used.size(); ++i) {
    Vec3 p = pts_used[i].position;
    const double into = drift > 0 ? (s_used[i] - (s_used.back() - drift)) / drift : -1.0;
    if (into > 0 && i > 0) {
      const Vec3 t = (pts_used[i].position - pts_used[i - 1].position).normalized();
      const Vec3 side = t.cross(Vec3::UnitY()).normalized();
      p += side * (drift_fraction * into * pts_used[i].radius);
    }
    nodes.push_back(p);
  }
  return nodes;
}

}  // namespace endo::render::testing
