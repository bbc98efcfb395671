#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <numbers>
#include <random>
#include <set>
#include <vector>

#include "engine/anatomy/marching_cubes.h"
#include "engine/anatomy/mesh_check.h"
#include "engine/anatomy/surface_ops.h"
#include "engine/error.h"

namespace endo::anatomy {
namespace {

const Vec3 kCentre(0.3, 0.2, 0.1);
constexpr double kRadius = 10.0;

// Marching-cubes surface of a signed distance (positive inside) on a unit grid.
TriangleMesh surface_of(const std::function<double(const Vec3&)>& sdf, const Eigen::Vector3i& lo,
                        const Eigen::Vector3i& hi) {
  Image<float> img;
  for (int a = 0; a < 3; ++a) img.geometry.size[static_cast<size_t>(a)] = hi[a] - lo[a] + 1;
  img.geometry.origin = lo.cast<double>();
  img.voxels.resize(img.geometry.voxel_count());
  for (int k = 0; k < img.geometry.size[2]; ++k)
    for (int j = 0; j < img.geometry.size[1]; ++j)
      for (int i = 0; i < img.geometry.size[0]; ++i)
        img.at(i, j, k) = static_cast<float>(sdf(img.geometry.index_to_physical(Vec3(i, j, k))));
  return marching_cubes(img, 0.0f);
}

TriangleMesh sphere_mesh() {
  return surface_of([](const Vec3& p) { return kRadius - (p - kCentre).norm(); }, {-12, -12, -12}, {12, 12, 12});
}

TriangleMesh torus_mesh() {
  return surface_of(
      [](const Vec3& p) { return 3.0 - std::hypot(std::hypot(p.x(), p.y()) - 8.0, p.z()); }, {-12, -12, -5},
      {12, 12, 5});
}

double rms_radial_error(const TriangleMesh& m) {
  double s = 0.0;
  for (const Vec3& p : m.vertices) s += std::pow((p - kCentre).norm() - kRadius, 2);
  return std::sqrt(s / static_cast<double>(m.vertices.size()));
}

double max_radial_error(const TriangleMesh& m) {
  double e = 0.0;
  for (const Vec3& p : m.vertices) e = std::max(e, std::abs((p - kCentre).norm() - kRadius));
  return e;
}

// Radial noise of standard deviation sigma on every vertex.
void add_radial_noise(TriangleMesh& m, double sigma, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma);
  for (Vec3& p : m.vertices) {
    const Vec3 u = (p - kCentre).normalized();
    p += noise(rng) * u;
  }
}

// The sphere's upper part (facets with centroid z > 2): an open disk-like patch.
TriangleMesh open_cap(const TriangleMesh& m) {
  TriangleMesh cap;
  std::vector<int> remap(m.vertices.size(), -1);
  for (const Facet& t : m.facets) {
    const Vec3 mid = (m.vertices[static_cast<size_t>(t[0])] + m.vertices[static_cast<size_t>(t[1])] +
                      m.vertices[static_cast<size_t>(t[2])]) / 3.0;
    if (mid.z() <= 2.0) continue;
    Facet n{};
    for (size_t k = 0; k < 3; ++k) {
      int& r = remap[static_cast<size_t>(t[k])];
      if (r < 0) {
        r = static_cast<int>(cap.vertices.size());
        cap.vertices.push_back(m.vertices[static_cast<size_t>(t[k])]);
      }
      n[k] = r;
    }
    cap.facets.push_back(n);
  }
  return cap;
}

std::set<std::array<double, 3>> boundary_points(const TriangleMesh& m) {
  std::set<std::array<double, 3>> out;
  for (const auto& loop : check_mesh(m).boundary_loops) {
    for (int v : loop) {
      const Vec3& p = m.vertices[static_cast<size_t>(v)];
      out.insert({p.x(), p.y(), p.z()});
    }
  }
  return out;
}

// Planar grid of (n+1)² vertices in z = 0, jittered in-plane by up to ±jitter.
TriangleMesh planar_grid(int n, double jitter, unsigned seed) {
  TriangleMesh grid;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-jitter, jitter);
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) grid.vertices.emplace_back(i + u(rng), j + u(rng), 0.0);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int a = j * (n + 1) + i;
      grid.facets.push_back({a, a + 1, a + n + 2});
      grid.facets.push_back({a, a + n + 2, a + n + 1});
    }
  return grid;
}

// No two facets on the same three vertices (a collapse next to a valence-3
// vertex would leave such a folded pair, invisible to the edge counts) and, on a
// closed mesh, every referenced vertex on at least three facets.
void expect_no_folded_pairs(const TriangleMesh& m, bool closed) {
  std::set<std::array<int, 3>> seen;
  std::vector<int> valence(m.vertices.size(), 0);
  for (const Facet& t : m.facets) {
    std::array<int, 3> s{t[0], t[1], t[2]};
    std::sort(s.begin(), s.end());
    EXPECT_TRUE(seen.insert(s).second) << "two facets on vertices " << s[0] << " " << s[1] << " " << s[2];
    for (int v : t) ++valence[static_cast<size_t>(v)];
  }
  if (closed) {
    for (int d : valence) EXPECT_TRUE(d == 0 || d >= 3);
  }
}

// ---- Taubin / Laplacian ----

// Noisy sphere (radial noise σ = 0.15 voxel on the marching-cubes sphere r = 10):
// 20 Taubin iterations (λ = 0.5, μ = −0.53) change the volume by < 1 % and cut the
// rms radial error at least in half; 20 Laplacian passes (λ = 0.5) shrink the
// volume by > 5 % (Taubin 1995: the umbrella operator's low frequencies are only
// preserved by the λ|μ pair).
TEST(SurfaceOps, TaubinPreservesVolumeWhereLaplacianShrinks) {
  TriangleMesh noisy = sphere_mesh();
  add_radial_noise(noisy, 0.15, 1);
  const double v0 = enclosed_volume(noisy);
  const double rms0 = rms_radial_error(noisy);

  TriangleMesh taubin = noisy;
  taubin_smooth(taubin, 20);
  const double v_taubin = enclosed_volume(taubin);
  EXPECT_LT(std::abs(v_taubin - v0) / v0, 0.01);
  EXPECT_LT(rms_radial_error(taubin), 0.5 * rms0);
  EXPECT_TRUE(check_mesh(taubin).watertight());

  TriangleMesh laplace = noisy;
  laplacian_smooth(laplace, 20, 0.5);
  const double v_laplace = enclosed_volume(laplace);
  EXPECT_LT(v_laplace, 0.95 * v0);
  EXPECT_GT(std::abs(v_laplace - v0), 5.0 * std::abs(v_taubin - v0));

  // The clean sphere too: Taubin keeps it within 1 % of the true volume.
  TriangleMesh clean = sphere_mesh();
  taubin_smooth(clean, 20);
  const double v_true = 4.0 / 3.0 * std::numbers::pi * std::pow(kRadius, 3);
  EXPECT_NEAR(enclosed_volume(clean), v_true, 0.01 * v_true);
}

// Open mesh: vertices on the rim stay exactly where they were; the rest move.
TEST(SurfaceOps, TaubinKeepsBoundaryVerticesFixed) {
  TriangleMesh cap = open_cap(sphere_mesh());
  add_radial_noise(cap, 0.1, 2);
  const auto rim = boundary_points(cap);
  ASSERT_GT(rim.size(), 20u);
  const TriangleMesh before = cap;
  taubin_smooth(cap, 10);
  EXPECT_EQ(boundary_points(cap), rim);
  int moved = 0;
  for (size_t v = 0; v < cap.vertices.size(); ++v) moved += cap.vertices[v] != before.vertices[v];
  EXPECT_EQ(moved, static_cast<int>(cap.vertices.size() - rim.size()));
}

// A plane is a fixed point of the umbrella operator up to in-plane motion: a
// jittered planar grid stays exactly planar (z = 0) under Taubin smoothing.
TEST(SurfaceOps, TaubinKeepsPlanarPatchPlanar) {
  TriangleMesh grid = planar_grid(12, 0.2, 3);
  taubin_smooth(grid, 15);
  for (const Vec3& p : grid.vertices) EXPECT_EQ(p.z(), 0.0);
  EXPECT_TRUE(check_mesh(grid).boundary_loops.size() == 1);
}

TEST(SurfaceOps, SmoothingRejectsBadParameters) {
  TriangleMesh m = sphere_mesh();
  EXPECT_THROW(taubin_smooth(m, -1), InputError);
  EXPECT_THROW(taubin_smooth(m, 5, 0.5, -0.4), InputError);  // |μ| < λ
  EXPECT_THROW(taubin_smooth(m, 5, 0.0, -0.53), InputError);
  EXPECT_THROW(laplacian_smooth(m, 5, 1.5), InputError);
  m.facets.push_back({0, 1, static_cast<int>(m.vertices.size())});
  EXPECT_THROW(taubin_smooth(m, 1), InputError);
  EXPECT_THROW(decimate(m, 10), InputError);
  TriangleMesh ok = sphere_mesh();
  EXPECT_THROW(decimate(ok, -1), InputError);
}

// ---- decimation ----

// Sphere r = 10 (marching cubes, h = 1: 4636 facets, mean edge 0.82) decimated
// to a quarter of its facets: stays watertight, χ = 2, one component, every facet
// facing outward; volume within 1 %. Hausdorff-like bounds:
// - vertices: a vertex minimising the plane quadric of its neighbourhood sits
//   about where the tangent planes of the merged patch meet, ≈ ℓ²/(8r) off the
//   sphere for edges ℓ ≈ 1.6 (mean after decimation) plus the input's 0.0125:
//   we assert ≤ 0.05 (measured 0.031);
// - facet centroids: for x = Σwᵢpᵢ with the pᵢ within e of the sphere,
//   r − |x| ≲ e + Σwᵢ|pᵢ − x|²/(2r), and for the centroid Σwᵢ|pᵢ − x|² =
//   (ℓ₁² + ℓ₂² + ℓ₃²)/9 ≤ ℓ_max²/3: bound e + ℓ_max²/(6r) (measured 0.060 against 0.14).
TEST(SurfaceOps, DecimatedSphereStaysWatertightAndClose) {
  TriangleMesh m = sphere_mesh();
  const int f0 = static_cast<int>(m.facets.size());
  const double v0 = enclosed_volume(m);
  const int target = f0 / 4;
  decimate(m, target);
  EXPECT_LE(static_cast<int>(m.facets.size()), target);
  EXPECT_GE(static_cast<int>(m.facets.size()), target - 1);
  const MeshCheck c = check_mesh(m);
  EXPECT_TRUE(c.watertight());
  EXPECT_EQ(c.euler_characteristic, 2);
  EXPECT_EQ(c.component_count, 1);
  EXPECT_EQ(c.unreferenced_vertex_count, 0);
  expect_no_folded_pairs(m, true);
  EXPECT_NEAR(enclosed_volume(m), v0, 0.01 * v0);
  double max_centroid = 0.0, max_edge = 0.0;
  for (size_t f = 0; f < m.facets.size(); ++f) {
    const Facet& t = m.facets[f];
    const Vec3 mid = (m.vertices[static_cast<size_t>(t[0])] + m.vertices[static_cast<size_t>(t[1])] +
                      m.vertices[static_cast<size_t>(t[2])]) / 3.0;
    ASSERT_GT(facet_normal(m, static_cast<int>(f)).dot((mid - kCentre).normalized()), 0.0) << "facet " << f;
    max_centroid = std::max(max_centroid, std::abs((mid - kCentre).norm() - kRadius));
    for (size_t k = 0; k < 3; ++k) {
      max_edge = std::max(max_edge, (m.vertices[static_cast<size_t>(t[k])] - m.vertices[static_cast<size_t>(t[(k + 1) % 3])]).norm());
    }
  }
  const double e = max_radial_error(m);
  EXPECT_LE(e, 0.05);
  EXPECT_LE(max_centroid, e + max_edge * max_edge / (6 * kRadius));
  RecordProperty("max_vertex_error", std::to_string(max_radial_error(m)));
  RecordProperty("max_centroid_error", std::to_string(max_centroid));
}

// Genus is kept: a torus decimated to a quarter still has χ = 0.
TEST(SurfaceOps, DecimatedTorusKeepsGenus) {
  TriangleMesh m = torus_mesh();
  const int target = static_cast<int>(m.facets.size()) / 4;
  decimate(m, target);
  EXPECT_LE(static_cast<int>(m.facets.size()), target);
  const MeshCheck c = check_mesh(m);
  EXPECT_TRUE(c.watertight());
  EXPECT_EQ(c.euler_characteristic, 0);
  EXPECT_EQ(c.component_count, 1);
}

// Aggressive decimation cannot break topology: asked for 0 facets, a sphere goes
// down to a tetrahedron (4 facets, the smallest closed surface) and stops there.
TEST(SurfaceOps, DecimationToFewFacetsKeepsSphereTopology) {
  TriangleMesh m = sphere_mesh();
  decimate(m, 0);
  const MeshCheck c = check_mesh(m);
  EXPECT_TRUE(c.watertight());
  EXPECT_EQ(c.euler_characteristic, 2);
  EXPECT_EQ(m.facets.size(), 4u);
  EXPECT_EQ(m.vertices.size(), 4u);
  EXPECT_GT(enclosed_volume(m), 0.0);
}

// Open mesh: the rim (boundary vertices and loop) is kept exactly.
TEST(SurfaceOps, DecimationKeepsBoundary) {
  TriangleMesh cap = open_cap(sphere_mesh());
  const auto rim = boundary_points(cap);
  const MeshCheck c0 = check_mesh(cap);
  decimate(cap, static_cast<int>(cap.facets.size()) / 4);
  const MeshCheck c = check_mesh(cap);
  EXPECT_EQ(boundary_points(cap), rim);
  EXPECT_EQ(c.boundary_loops.size(), c0.boundary_loops.size());
  EXPECT_EQ(c.boundary_edge_count, c0.boundary_edge_count);
  EXPECT_EQ(c.non_manifold_edge_count, 0);
  EXPECT_EQ(c.inconsistent_edge_count, 0);
  EXPECT_EQ(c.degenerate_facet_count, 0);
  EXPECT_EQ(c.euler_characteristic, c0.euler_characteristic);
}

// Planar, strongly jittered grids: every position in the plane has zero quadric
// error, so collapses go to edge midpoints, which next to thin facets would fold
// a neighbour over (normal −z). The flip test must keep every facet facing +z.
TEST(SurfaceOps, DecimationNeverFlipsFacets) {
  for (unsigned seed = 0; seed < 10; ++seed) {
    TriangleMesh grid = planar_grid(16, 0.3, seed);
    for (size_t f = 0; f < grid.facets.size(); ++f) {
      ASSERT_GT(facet_normal(grid, static_cast<int>(f)).z(), 0.99) << "input: seed " << seed << " facet " << f;
    }
    decimate(grid, static_cast<int>(grid.facets.size()) / 5);
    EXPECT_LT(grid.facets.size(), 2u * 16u * 16u / 2u);
    for (size_t f = 0; f < grid.facets.size(); ++f) {
      ASSERT_GT(facet_normal(grid, static_cast<int>(f)).z(), 0.99) << "seed " << seed << " facet " << f;
    }
    expect_no_folded_pairs(grid, false);
    EXPECT_EQ(check_mesh(grid).degenerate_facet_count, 0);
  }
}

// Unreferenced input vertices are dropped and indices compacted, also when no
// collapse is needed.
TEST(SurfaceOps, DecimationCompactsVertices) {
  TriangleMesh m = sphere_mesh();
  const size_t nv = m.vertices.size();
  const size_t nf = m.facets.size();
  m.vertices.insert(m.vertices.begin(), Vec3(100, 100, 100));  // unreferenced, shifts all indices
  for (Facet& t : m.facets)
    for (int& v : t) ++v;
  m.vertices.emplace_back(-100, 0, 0);
  const double a0 = surface_area(m);
  decimate(m, static_cast<int>(nf));
  EXPECT_EQ(m.vertices.size(), nv);
  EXPECT_EQ(m.facets.size(), nf);
  EXPECT_DOUBLE_EQ(surface_area(m), a0);
  EXPECT_EQ(check_mesh(m).unreferenced_vertex_count, 0);
}

// Invariant over random surfaces (marching cubes of random fields: many small
// components, handles, slivers): halving the facet count keeps every mesh
// watertight with the same Euler characteristic and component count, and the
// volume positive.
TEST(SurfaceOps, DecimatingRandomSurfacesKeepsTopology) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> uniform(-1.0f, 1.0f);
  int decimated = 0;
  for (int trial = 0; trial < 60; ++trial) {
    Image<float> img;
    img.geometry.size = {8, 8, 8};
    img.voxels.resize(img.geometry.voxel_count());
    for (float& v : img.voxels) v = uniform(rng) + 0.3f;
    TriangleMesh m = marching_cubes(img, 0.0f);
    const MeshCheck c0 = check_mesh(m);
    ASSERT_TRUE(c0.watertight());
    decimate(m, static_cast<int>(m.facets.size()) / 2);
    const MeshCheck c = check_mesh(m);
    ASSERT_TRUE(c.watertight()) << "trial " << trial << ": boundary " << c.boundary_edge_count << " non-manifold "
                                << c.non_manifold_edge_count << " inconsistent " << c.inconsistent_edge_count
                                << " degenerate " << c.degenerate_facet_count;
    EXPECT_EQ(c.euler_characteristic, c0.euler_characteristic) << "trial " << trial;
    EXPECT_EQ(c.component_count, c0.component_count) << "trial " << trial;
    EXPECT_GT(enclosed_volume(m), 0.0);
    expect_no_folded_pairs(m, true);
    decimated += c.facet_count < c0.facet_count * 3 / 4;
  }
  EXPECT_GT(decimated, 50);
}

}  // namespace
}  // namespace endo::anatomy
