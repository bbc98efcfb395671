#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <numbers>
#include <random>
#include <vector>

#include <Eigen/Geometry>

#include "engine/anatomy/marching_cubes.h"
#include "engine/anatomy/mesh_check.h"
#include "engine/error.h"

namespace endo::anatomy {
namespace {

using Field = std::function<double(const Vec3&)>;

// Samples f at every voxel centre (physical coordinates).
Image<float> sample(const ImageGeometry& g, const Field& f) {
  Image<float> img;
  img.geometry = g;
  img.voxels.resize(g.voxel_count());
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i)
        img.at(i, j, k) = static_cast<float>(f(g.index_to_physical(Vec3(i, j, k))));
  return img;
}

// Unit grid with integer node coordinates lo..hi along each axis.
ImageGeometry unit_grid(const Eigen::Vector3i& lo, const Eigen::Vector3i& hi) {
  ImageGeometry g;
  for (int a = 0; a < 3; ++a) g.size[static_cast<size_t>(a)] = hi[a] - lo[a] + 1;
  g.origin = lo.cast<double>();
  return g;
}

// Generalised winding number of a closed mesh around p: Σ solid angles / 4π, the
// solid angle of each facet by Van Oosterom & Strackee (1983). 1 inside an
// outward-oriented closed surface, 0 outside.
double winding_number(const TriangleMesh& m, const Vec3& p) {
  double total = 0.0;
  for (const Facet& t : m.facets) {
    const Vec3 a = m.vertices[static_cast<size_t>(t[0])] - p;
    const Vec3 b = m.vertices[static_cast<size_t>(t[1])] - p;
    const Vec3 c = m.vertices[static_cast<size_t>(t[2])] - p;
    const double la = a.norm(), lb = b.norm(), lc = c.norm();
    const double num = a.dot(b.cross(c));
    const double den = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
    total += 2.0 * std::atan2(num, den);
  }
  return total / (4.0 * std::numbers::pi);
}

double min_facet_area(const TriangleMesh& m) {
  double a = std::numeric_limits<double>::infinity();
  for (size_t f = 0; f < m.facets.size(); ++f) a = std::min(a, facet_area(m, static_cast<int>(f)));
  return a;
}

// No two vertices at the same position (the output is welded) and none unused.
void expect_welded(const TriangleMesh& m) {
  std::vector<Vec3> p = m.vertices;
  std::sort(p.begin(), p.end(), [](const Vec3& a, const Vec3& b) {
    return std::lexicographical_compare(a.data(), a.data() + 3, b.data(), b.data() + 3);
  });
  for (size_t v = 1; v < p.size(); ++v) EXPECT_NE(p[v], p[v - 1]) << "duplicate vertex " << p[v].transpose();
  EXPECT_EQ(check_mesh(m).unreferenced_vertex_count, 0);
}

// ---- asymptotic decider (VERIFICATION.md H) ----

TEST(MarchingCubes, FaceSaddleValueKnownAnswers) {
  EXPECT_DOUBLE_EQ(face_saddle_value(1, -2, -2, 1), -0.5);
  EXPECT_DOUBLE_EQ(face_saddle_value(2, -1, -1, 2), 0.5);
  // Bilinear interpolant evaluated at the saddle s* = (v00−v01)/D, t* = (v00−v10)/D.
  const double v00 = 0.7, v10 = -1.3, v01 = -0.4, v11 = 2.1;
  const double d = v00 + v11 - v10 - v01;
  const double s = (v00 - v01) / d, t = (v00 - v10) / d;
  const double b = v00 * (1 - s) * (1 - t) + v10 * s * (1 - t) + v01 * (1 - s) * t + v11 * s * t;
  EXPECT_NEAR(face_saddle_value(v00, v10, v01, v11), b, 1e-14);
  EXPECT_TRUE(std::isnan(face_saddle_value(1, 2, 3, 4)));  // D = 0: linear, no saddle
}

// Two voxels on a diagonal of a 2×2×1 image: the shared face (z = 0 plane, seen by
// the two padding cubes above and below) is ambiguous. Saddle −0.5: the negative
// corners connect, the positive ones stay apart (two closed blobs); +0.5: one blob.
TEST(MarchingCubes, DeciderChoosesTopologyOnAmbiguousFace) {
  for (const auto& [corners, components] :
       std::vector<std::pair<std::array<float, 4>, int>>{{{1, -2, -2, 1}, 2}, {{2, -1, -1, 2}, 1}}) {
    Image<float> img;
    img.geometry.size = {2, 2, 1};
    img.voxels = {corners[0], corners[1], corners[2], corners[3]};  // (0,0) (1,0) (0,1) (1,1)
    const TriangleMesh m = marching_cubes(img, 0.0f);
    const MeshCheck c = check_mesh(m);
    EXPECT_TRUE(c.watertight());
    EXPECT_EQ(c.component_count, components);
    EXPECT_EQ(c.euler_characteristic, 2 * components);
    EXPECT_GT(enclosed_volume(m), 0.0);
  }
}

// ---- known answers (VERIFICATION.md H) ----

// Ellipsoid level set (x/6)² + (y/10)² + (z/16)² − 1 on a unit grid (the
// scikit-image test). Inside is value > iso here, so the field is negated.
// - Vertices: f = Σ(x_a/a_a)² is convex with f'' = 2/a_a² along axis a, so linear
//   interpolation along an edge overestimates it by at most h²/8·2/a_a² ≤ 1/144:
//   every vertex satisfies 1 − 1/144 ≤ f ≤ 1 (inside the ellipsoid, near it).
// - Hence the enclosed region lies in the convex hull of the vertices, inside the
//   ellipsoid: A < S (scikit-image's bound: (0.99 S, S)) and V < 4021.239.
// - Volume: measured 3979.14 (−1.05 %); 23 of the 42 missing come from the vertex
//   offsets above (mean 0.017 voxel), the rest from the chords. A fan from a loop
//   vertex instead of the centroid gives 3979.13, so this is linear-interpolation
//   marching cubes on this level set, not the triangulation: a 1 % band is not
//   attainable; we assert (0.985 V, V).
TEST(MarchingCubes, EllipsoidAreaAndVolume) {
  const ImageGeometry g = unit_grid({-8, -12, -18}, {8, 12, 18});
  auto f = [](const Vec3& p) { return std::pow(p.x() / 6, 2) + std::pow(p.y() / 10, 2) + std::pow(p.z() / 16, 2); };
  const Image<float> img = sample(g, [&](const Vec3& p) { return 1.0 - f(p); });
  const TriangleMesh m = marching_cubes(img, 0.0f);
  const double s = 1383.283, v = 4021.239;
  const double area = surface_area(m), volume = enclosed_volume(m);
  EXPECT_LT(area, s);
  EXPECT_GT(area, 0.99 * s);
  EXPECT_LT(volume, v);
  EXPECT_GT(volume, 0.985 * v);
  const MeshCheck c = check_mesh(m);
  EXPECT_TRUE(c.watertight());
  EXPECT_EQ(c.euler_characteristic, 2);
  EXPECT_EQ(c.component_count, 1);
  expect_welded(m);
  // Edge vertices (two integral coordinates) in the shell; float sampling adds ~1e-7.
  int edge_vertices = 0;
  for (const Vec3& p : m.vertices) {
    int integral = 0;
    for (int a = 0; a < 3; ++a) integral += p[a] == std::round(p[a]) ? 1 : 0;
    if (integral != 2) continue;
    ++edge_vertices;
    EXPECT_LE(f(p), 1.0 + 1e-6);
    EXPECT_GE(f(p), 1.0 - 1.0 / 144.0 - 1e-6);
  }
  EXPECT_GT(edge_vertices, 1500);
}

// Sphere r = 10, centre (0.3, 0.2, 0.1), signed distance (positive inside), h = 1.
// Distance error of a vertex ≤ h²/(8r) (VERIFICATION.md: max 0.0123, rms 0.0053).
// The edge clamp (0.01 voxel) can only move a vertex that is within 0.01 of a
// node, where the interpolation error is ≤ 0.01·h²/(2r): total ≤ 0.0105 < h²/(8r).
// The signed distance r − |p − c| is concave, so vertices lie inside the sphere and,
// as for the ellipsoid, A and V are approached from below.
TEST(MarchingCubes, SphereSignedDistanceKnownAnswers) {
  const Vec3 centre(0.3, 0.2, 0.1);
  const double r = 10.0;
  const ImageGeometry g = unit_grid({-12, -12, -12}, {12, 12, 12});
  const Image<float> img = sample(g, [&](const Vec3& p) { return r - (p - centre).norm(); });
  const TriangleMesh m = marching_cubes(img, 0.0f);

  const MeshCheck c = check_mesh(m);
  EXPECT_TRUE(c.watertight());
  EXPECT_EQ(c.euler_characteristic, 2);
  EXPECT_EQ(c.component_count, 1);
  expect_welded(m);

  double max_err = 0.0, sum2 = 0.0;
  int count = 0;
  // Edge vertices only: the centroid vertices of loops with > 4 vertices are not
  // on grid edges (they are checked against the chord bound below).
  std::vector<char> on_edge(m.vertices.size(), 0);
  for (size_t v = 0; v < m.vertices.size(); ++v) {
    const Vec3& p = m.vertices[v];
    int integral = 0;
    for (int a = 0; a < 3; ++a) integral += (p[a] == std::round(p[a])) ? 1 : 0;
    on_edge[v] = integral == 2 ? 1 : 0;
  }
  double max_centroid_err = 0.0;
  for (size_t v = 0; v < m.vertices.size(); ++v) {
    const double err = std::abs((m.vertices[v] - centre).norm() - r);
    if (on_edge[v]) {
      max_err = std::max(max_err, err);
      sum2 += err * err;
      ++count;
    } else {
      max_centroid_err = std::max(max_centroid_err, err);
    }
  }
  const double rms = std::sqrt(sum2 / count);
  EXPECT_LE(max_err, 1.0 / (8.0 * r));
  EXPECT_NEAR(max_err, 0.0123, 0.0005);
  EXPECT_NEAR(rms, 0.0053, 0.0008);
  // A loop centroid is an average of points within 0.0125 of the sphere spread over
  // one cube (diameter √3): its distance from the sphere is below the sagitta
  // (√3/2)²/(2(r − 1)) plus the vertex error.
  EXPECT_LE(max_centroid_err, 0.75 / (2 * (r - 1)) + 0.0125);

  const double a = 4 * std::numbers::pi * r * r, vol = 4.0 / 3.0 * std::numbers::pi * r * r * r;
  EXPECT_LT(surface_area(m), a);
  EXPECT_GT(surface_area(m), 0.99 * a);
  EXPECT_LT(enclosed_volume(m), vol);
  EXPECT_GT(enclosed_volume(m), 0.99 * vol);
  // Outward orientation: every facet normal points away from the centre.
  for (size_t f = 0; f < m.facets.size(); ++f) {
    const Facet& t = m.facets[f];
    const Vec3 mid = (m.vertices[static_cast<size_t>(t[0])] + m.vertices[static_cast<size_t>(t[1])] +
                      m.vertices[static_cast<size_t>(t[2])]) / 3.0;
    ASSERT_GT(facet_normal(m, static_cast<int>(f)).dot((mid - centre).normalized()), 0.0) << "facet " << f;
  }
}

// Torus R = 8, r = 3 (signed distance, positive inside): watertight, genus 1 (χ = 0).
// Vertex error: the distance D to the core circle has Hessian eigenvalues 0, 1/D and
// (∂D/∂ρ)/ρ, so along any line |D''| ≤ max(1/D, 1/ρ) ≤ 1/(r − h) = 1/2 on a crossed
// edge (D ≥ r − h, ρ ≥ R − r − h): error ≤ h²/8 · 1/2 plus the clamp's 0.01 h.
// Volume 2π²Rr² is approached from below; the thin tube (r = 3 h) loses 2.1 %
// (measured) to vertex offsets and chords: we assert a 3 % band.
TEST(MarchingCubes, TorusIsWatertightGenusOne) {
  const double big = 8.0, small = 3.0;
  const ImageGeometry g = unit_grid({-12, -12, -5}, {12, 12, 5});
  auto sdf = [&](const Vec3& p) {
    const double q = std::hypot(p.x(), p.y()) - big;
    return small - std::hypot(q, p.z());
  };
  const Image<float> img = sample(g, sdf);
  const TriangleMesh m = marching_cubes(img, 0.0f);
  const MeshCheck c = check_mesh(m);
  EXPECT_TRUE(c.watertight());
  EXPECT_EQ(c.euler_characteristic, 0);
  EXPECT_EQ(c.component_count, 1);
  for (const Vec3& p : m.vertices) {
    int integral = 0;
    for (int a = 0; a < 3; ++a) integral += p[a] == std::round(p[a]) ? 1 : 0;
    if (integral == 2) {
      EXPECT_LE(std::abs(sdf(p)), 1.0 / 16.0 + 0.01);
    }
  }
  const double v = 2 * std::numbers::pi * std::numbers::pi * big * small * small;
  EXPECT_LT(enclosed_volume(m), v);
  EXPECT_GT(enclosed_volume(m), 0.97 * v);
}

// ---- invariants over many random cases ----

// Checks a random image's surface: watertight, consistently oriented, no
// degenerate facet, welded, positive volume, and every node classified right by
// the winding number (1 for value > iso, 0 otherwise) — the surface separates
// inside from outside nodes exactly, which a wrong face pairing or a flipped
// loop would break.
template <class T>
void check_random_surface(const Image<T>& img, const TriangleMesh& m, const std::function<bool(T)>& inside,
                          int trial) {
  const MeshCheck c = check_mesh(m);
  const bool any_inside = std::any_of(img.voxels.begin(), img.voxels.end(), inside);
  if (!any_inside) {
    EXPECT_TRUE(m.facets.empty());
    return;
  }
  ASSERT_TRUE(c.watertight()) << "trial " << trial << ": boundary " << c.boundary_edge_count << " non-manifold "
                              << c.non_manifold_edge_count << " inconsistent " << c.inconsistent_edge_count
                              << " degenerate " << c.degenerate_facet_count;
  EXPECT_EQ(c.unreferenced_vertex_count, 0);
  EXPECT_GT(enclosed_volume(m), 0.0) << "trial " << trial;
  // Clamped edge parameter: the smallest possible facet is a corner cut with all
  // three vertices at 0.01 of a voxel from the node, area (√3/2)·0.01².
  EXPECT_GE(min_facet_area(m), 0.5 * std::sqrt(3.0) * 1e-4 * (1 - 1e-9)) << "trial " << trial;
  const ImageGeometry& g = img.geometry;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const double w = winding_number(m, g.index_to_physical(Vec3(i, j, k)));
        ASSERT_NEAR(w, inside(img.at(i, j, k)) ? 1.0 : 0.0, 1e-6)
            << "trial " << trial << " node " << i << "," << j << "," << k;
      }
}

TEST(MarchingCubes, RandomFieldsAreWatertightOrientedAndSeparateNodes) {
  std::mt19937 rng(20261212);
  std::uniform_real_distribution<float> uniform(-1.0f, 1.0f);
  std::uniform_int_distribution<int> small_int(-2, 2);
  std::uniform_int_distribution<int> extent(2, 6);
  for (int trial = 0; trial < 200; ++trial) {
    Image<float> img;
    img.geometry.size = {extent(rng), extent(rng), extent(rng)};
    img.voxels.resize(img.geometry.voxel_count());
    // Continuous noise (every kind of ambiguous face), or integer noise with iso 0
    // (values equal to the iso value: the clamp and the ties of the decider).
    const bool integer = trial % 2 == 1;
    for (float& v : img.voxels) v = integer ? static_cast<float>(small_int(rng)) : uniform(rng);
    const TriangleMesh m = marching_cubes(img, 0.0f);
    check_random_surface<float>(img, m, [](float v) { return v > 0.0f; }, trial);
  }
}

TEST(MarchingCubes, RandomMasksAreWatertightOrientedAndSeparateNodes) {
  std::mt19937 rng(7);
  std::bernoulli_distribution coin(0.5);
  std::uniform_int_distribution<int> extent(2, 6);
  for (int trial = 0; trial < 100; ++trial) {
    Mask mask;
    mask.geometry.size = {extent(rng), extent(rng), extent(rng)};
    mask.voxels.resize(mask.geometry.voxel_count());
    for (auto& v : mask.voxels) v = coin(rng) ? 1 : 0;
    const TriangleMesh m = marching_cubes(mask);
    check_random_surface<std::uint8_t>(mask, m, [](std::uint8_t v) { return v != 0; }, trial);
  }
}

// ---- geometry: physical coordinates, reflections, the border ----

// Anisotropic spacing (metres), a rotation and an origin: the surface of a sphere
// given in physical space is found in physical space. Vertex distance error
// ≤ h²/(8(r − h)) with h the largest spacing (the second derivative of r − |p − c|
// along any line is ≥ −1/|p − c|, and |p − c| ≥ r − h on a crossed edge), plus the
// clamp's 0.01·h.
TEST(MarchingCubes, PhysicalCoordinatesFollowImageGeometry) {
  ImageGeometry g;
  g.size = {40, 30, 24};
  g.spacing = Vec3(0.5e-3, 0.7e-3, 0.9e-3);
  g.origin = Vec3(0.01, -0.02, 0.03);
  g.direction = Eigen::AngleAxisd(0.4, Vec3(1, 2, 3).normalized()).toRotationMatrix();
  const Vec3 centre = g.index_to_physical(Vec3(19.3, 14.6, 11.2));
  const double r = 8e-3;
  const Image<float> img = sample(g, [&](const Vec3& p) { return r - (p - centre).norm(); });
  const TriangleMesh m = marching_cubes(img, 0.0f);
  const MeshCheck c = check_mesh(m);
  EXPECT_TRUE(c.watertight());
  EXPECT_EQ(c.euler_characteristic, 2);
  const double h = g.spacing.maxCoeff();
  const double bound = h * h / (8 * (r - h)) + 0.01 * h;
  std::vector<char> is_edge_vertex(m.vertices.size(), 0);
  for (size_t v = 0; v < m.vertices.size(); ++v) {
    const Vec3 ijk = g.physical_to_index(m.vertices[v]);
    int integral = 0;
    for (int a = 0; a < 3; ++a) integral += std::abs(ijk[a] - std::round(ijk[a])) < 1e-9 ? 1 : 0;
    if (integral == 2) {
      EXPECT_LE(std::abs((m.vertices[v] - centre).norm() - r), bound);
    }
    is_edge_vertex[v] = integral == 2;
  }
  EXPECT_GT(std::count(is_edge_vertex.begin(), is_edge_vertex.end(), 1), 1000);
  const double vol = 4.0 / 3.0 * std::numbers::pi * r * r * r;
  EXPECT_NEAR(enclosed_volume(m), vol, 0.01 * vol);
}

// A reflection in the direction matrix (det = −1, e.g. an RAS ↔ LPS flip of one
// axis) must still give outward normals and a positive volume.
TEST(MarchingCubes, ReflectedDirectionStillOrientsOutward) {
  for (const double sign : {1.0, -1.0}) {
    ImageGeometry g;
    g.size = {22, 22, 22};
    g.spacing = Vec3(1.0, 1.0, 1.0);
    g.direction = Eigen::Matrix3d::Identity();
    g.direction(2, 2) = sign;
    g.direction = Eigen::AngleAxisd(0.3, Vec3::UnitY()).toRotationMatrix() * g.direction;
    g.origin = -g.direction * Vec3(10.5, 10.5, 10.5);  // grid centred on (0, 0, 0)
    const Vec3 centre(0.2, -0.1, 0.3);
    const Image<float> img = sample(g, [&](const Vec3& p) { return 8.0 - (p - centre).norm(); });
    const TriangleMesh m = marching_cubes(img, 0.0f);
    ASSERT_TRUE(check_mesh(m).watertight());
    const double v = 4.0 / 3.0 * std::numbers::pi * 512.0;
    EXPECT_LT(enclosed_volume(m), v);
    EXPECT_GT(enclosed_volume(m), 0.985 * v);
    for (size_t f = 0; f < m.facets.size(); ++f) {
      const Facet& t = m.facets[f];
      const Vec3 mid = (m.vertices[static_cast<size_t>(t[0])] + m.vertices[static_cast<size_t>(t[1])] +
                        m.vertices[static_cast<size_t>(t[2])]) / 3.0;
      ASSERT_GT(facet_normal(m, static_cast<int>(f)).dot(mid - centre), 0.0) << "det " << sign << " facet " << f;
    }
  }
}

// A region touching the border is closed half a voxel out, on the boundary of the
// image extent [-0.5, n - 0.5]: a completely inside image gives a closed box with
// chamfered edges, every vertex on the extent's boundary.
TEST(MarchingCubes, RegionTouchingTheBorderIsClosed) {
  Image<float> img;
  img.geometry.size = {4, 3, 5};
  img.voxels.assign(img.geometry.voxel_count(), 1.0f);
  const TriangleMesh m = marching_cubes(img, 0.0f);
  const MeshCheck c = check_mesh(m);
  EXPECT_TRUE(c.watertight());
  EXPECT_EQ(c.euler_characteristic, 2);
  const Vec3 hi(3.5, 2.5, 4.5), lo(-0.5, -0.5, -0.5);
  for (const Vec3& p : m.vertices) {
    EXPECT_TRUE((p - lo).cwiseAbs().minCoeff() < 1e-12 || (p - hi).cwiseAbs().minCoeff() < 1e-12) << p.transpose();
    EXPECT_TRUE((p.array() >= lo.array() - 1e-12).all() && (p.array() <= hi.array() + 1e-12).all());
  }
  // Exact: the box of voxel centres 3×2×4 = 24, slabs of depth 1/2 on the faces
  // (2·(6 + 12 + 8)·1/2 = 26), chamfer prisms of cross-section 1/8 along the 12 edges
  // (total length 4·(3 + 2 + 4) = 36: 4.5), corner tetrahedra 8·(1/2)³/6 = 1/6.
  EXPECT_NEAR(enclosed_volume(m), 24.0 + 26.0 + 4.5 + 1.0 / 6.0, 1e-12);

  // A tube running through the whole image along x is capped at both ends.
  Image<float> tube;
  tube.geometry.size = {12, 9, 9};
  tube.voxels.resize(tube.geometry.voxel_count());
  for (int k = 0; k < 9; ++k)
    for (int j = 0; j < 9; ++j)
      for (int i = 0; i < 12; ++i) tube.at(i, j, k) = static_cast<float>(3.0 - std::hypot(j - 4.1, k - 3.9));
  const TriangleMesh t = marching_cubes(tube, 0.0f);
  const MeshCheck tc = check_mesh(t);
  EXPECT_TRUE(tc.watertight());
  EXPECT_EQ(tc.euler_characteristic, 2);
  // Caps on the extent's faces x = −0.5 and 11.5: length 12. All vertices inside
  // the (convex) cylinder, so V < πr²L; the 3-voxel radius loses 4.1 % (measured,
  // vertex offsets and chords, cf. the torus): band 6 %.
  const double len = 12.0, v = std::numbers::pi * 9.0 * len;
  EXPECT_LT(enclosed_volume(t), v);
  EXPECT_GT(enclosed_volume(t), 0.94 * v);
  for (const Vec3& p : t.vertices) EXPECT_TRUE(p.x() >= -0.5 && p.x() <= 11.5);
}

// Mask overload: a voxelised ball; vertices on edge midpoints (the loop centroids
// aside), volume close to the voxel count.
TEST(MarchingCubes, MaskGivesClosedSurfaceThroughEdgeMidpoints) {
  Mask mask;
  mask.geometry.size = {20, 20, 20};
  mask.voxels.resize(mask.geometry.voxel_count());
  int count = 0;
  for (int k = 0; k < 20; ++k)
    for (int j = 0; j < 20; ++j)
      for (int i = 0; i < 20; ++i) {
        const bool in = Vec3(i - 9.4, j - 9.6, k - 9.5).norm() < 7.0;
        mask.at(i, j, k) = in ? 1 : 0;
        count += in;
      }
  const TriangleMesh m = marching_cubes(mask);
  const MeshCheck c = check_mesh(m);
  EXPECT_TRUE(c.watertight());
  EXPECT_EQ(c.euler_characteristic, 2);
  expect_welded(m);
  int midpoints = 0;
  for (const Vec3& p : m.vertices) {
    int integral = 0, half = 0;
    for (int a = 0; a < 3; ++a) {
      integral += p[a] == std::round(p[a]);
      half += std::abs(p[a] - std::floor(p[a]) - 0.5) < 1e-12;
    }
    midpoints += integral == 2 && half == 1;
  }
  EXPECT_GT(midpoints, static_cast<int>(m.vertices.size()) * 2 / 3);
  EXPECT_NEAR(enclosed_volume(m), count, 0.05 * count);
}

TEST(MarchingCubes, RejectsMismatchedVoxelCount) {
  Image<float> img;
  img.geometry.size = {3, 3, 3};
  img.voxels.resize(26);
  EXPECT_THROW(marching_cubes(img, 0.0f), InputError);
  img.voxels.resize(27);
  img.geometry.spacing = Vec3(1, 0, 1);
  EXPECT_THROW(marching_cubes(img, 0.0f), InputError);
  Mask empty;
  EXPECT_TRUE(marching_cubes(empty).facets.empty());
}

}  // namespace
}  // namespace endo::anatomy
