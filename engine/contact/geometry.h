// Narrow-phase geometry for the contact module (seed 1 II.B / III: "gravity
// coordinate method"): barycentric coordinates in a tetrahedron and on a
// triangle, closest points on a triangle and a segment, segment–triangle
// crossing, and oriented bounding boxes with the separating-axis overlap test.
//
// All functions are pure, allocation-free, exception-free and deterministic
// (usable in the 1 ms step). Units: whatever the inputs are in (SI in the engine).
#pragma once

#include <array>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace endo::contact {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

// Barycentric ("gravity") coordinates (λ0..λ3) of p in tetrahedron (a, b, c, d):
// p = λ0 a + λ1 b + λ2 c + λ3 d, Σλ = 1, each λ the ratio of the signed volume of
// the sub-tetrahedron with p in place of that vertex to the whole (Möbius 1827;
// Ericson, Real-Time Collision Detection 2005, §3.4). All zero for a degenerate tet.
std::array<double, 4> tet_barycentric(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d,
                                      const Vec3& p);

// p is inside or on tetrahedron (a, b, c, d) when every coordinate ≥ −tolerance.
bool inside_tet(const std::array<double, 4>& lambda, double tolerance = 0.0);

// Barycentric coordinates (u, v, w) of the orthogonal projection of p on the
// plane of triangle (a, b, c): proj = u a + v b + w c, u + v + w = 1 (Ericson §3.4,
// the 2×2 normal-equation form). All zero for a degenerate triangle.
std::array<double, 3> triangle_barycentric(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& p);

// Where on a triangle its closest point lies (Voronoi region of the feature).
enum class TriangleRegion { Interior, Edge0, Edge1, Edge2, Vertex0, Vertex1, Vertex2 };

struct TriangleClosest {
  Vec3 point = Vec3::Zero();
  std::array<double, 3> weights{};  // barycentric coordinates of `point`
  TriangleRegion region = TriangleRegion::Interior;
};

// Closest point of triangle (a, b, c) to p, its barycentric weights and its
// feature: edge k joins vertex k and vertex (k + 1) % 3 (the Topology convention).
// Ericson §5.1.5 (Voronoi-region tests, no division except in the interior case).
TriangleClosest closest_point_on_triangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c);

// Closest point of segment [a, b] to p; `t` receives its parameter in [0, 1]
// (a + t (b − a)). Ericson §5.1.2.
Vec3 closest_point_on_segment(const Vec3& p, const Vec3& a, const Vec3& b, double* t = nullptr);

// Segment s0 + t (s1 − s0), t ∈ [0, 1], against triangle (a, b, c): Möller &
// Trumbore 1997 ("Fast, minimum storage ray/triangle intersection"). Returns
// true with t and the barycentric weights (u, v, w) of the hit when the segment
// meets the triangle, accepting weights ≥ −edge_tolerance so that a segment
// through a shared edge or vertex is reported by every facet there (no crack).
// A segment exactly parallel to the plane (determinant 0) is never reported.
bool segment_triangle(const Vec3& s0, const Vec3& s1, const Vec3& a, const Vec3& b, const Vec3& c,
                      double edge_tolerance, double* t, std::array<double, 3>* weights);

// Oriented bounding box: centre, orthonormal axes (columns of `axes`), half extents.
struct Obb {
  Vec3 center = Vec3::Zero();
  Mat3 axes = Mat3::Identity();
  Vec3 half_extents = Vec3::Zero();
};

// Separating-axis test for two OBBs, the 15 axes of Gottschalk, Lin & Manocha
// 1996 ("OBBTree", SIGGRAPH; Ericson §4.4.1): the boxes overlap (touching counts)
// iff no axis among the 3 + 3 face normals and the 9 edge cross products separates
// them. A small epsilon is added to the |R| entries against near-parallel cross
// products (Ericson's robustness term).
bool obb_overlap(const Obb& a, const Obb& b);

// Squared distance from p to the box (0 inside). Ericson §5.1.4.
double obb_squared_distance(const Obb& box, const Vec3& p);

// Does segment [s0, s1] meet the box? Slab test in the box frame (Kay & Kajiya 1986).
bool obb_segment_overlap(const Obb& box, const Vec3& s0, const Vec3& s1);

}  // namespace endo::contact
