#include "engine/contact/geometry.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace endo::contact {

namespace {

// Six times the signed volume of tet (a, b, c, d): (b − a)·((c − a) × (d − a)).
double six_volume(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  return (b - a).dot((c - a).cross(d - a));
}

}  // namespace

std::array<double, 4> tet_barycentric(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d,
                                      const Vec3& p) {
  // Ratios of signed sub-volumes (Möbius; Ericson §3.4).
  const double v = six_volume(a, b, c, d);
  if (!(std::abs(v) > 0.0) || !std::isfinite(v)) return {0.0, 0.0, 0.0, 0.0};
  const double inv = 1.0 / v;
  const double l1 = six_volume(a, p, c, d) * inv;
  const double l2 = six_volume(a, b, p, d) * inv;
  const double l3 = six_volume(a, b, c, p) * inv;
  return {1.0 - l1 - l2 - l3, l1, l2, l3};
}

bool inside_tet(const std::array<double, 4>& lambda, double tolerance) {
  // A degenerate tet gives all zeros: Σλ ≠ 1, never inside.
  const double sum = lambda[0] + lambda[1] + lambda[2] + lambda[3];
  if (!(std::abs(sum - 1.0) <= 1e-9)) return false;
  for (double l : lambda) {
    if (!(l >= -tolerance)) return false;
  }
  return true;
}

std::array<double, 3> triangle_barycentric(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& p) {
  // Normal equations of p − a = v (b − a) + w (c − a) (Ericson §3.4, Cramer's rule).
  const Vec3 v0 = b - a;
  const Vec3 v1 = c - a;
  const Vec3 v2 = p - a;
  const double d00 = v0.dot(v0);
  const double d01 = v0.dot(v1);
  const double d11 = v1.dot(v1);
  const double d20 = v2.dot(v0);
  const double d21 = v2.dot(v1);
  const double denom = d00 * d11 - d01 * d01;
  if (!(denom > 0.0) || !std::isfinite(denom)) return {0.0, 0.0, 0.0};
  const double v = (d11 * d20 - d01 * d21) / denom;
  const double w = (d00 * d21 - d01 * d20) / denom;
  return {1.0 - v - w, v, w};
}

TriangleClosest closest_point_on_triangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  // Ericson, Real-Time Collision Detection §5.1.5 (ClosestPtPointTriangle).
  TriangleClosest r;
  const Vec3 ab = b - a;
  const Vec3 ac = c - a;
  const Vec3 ap = p - a;
  const double d1 = ab.dot(ap);
  const double d2 = ac.dot(ap);
  if (d1 <= 0.0 && d2 <= 0.0) {
    r.point = a;
    r.weights = {1.0, 0.0, 0.0};
    r.region = TriangleRegion::Vertex0;
    return r;
  }
  const Vec3 bp = p - b;
  const double d3 = ab.dot(bp);
  const double d4 = ac.dot(bp);
  if (d3 >= 0.0 && d4 <= d3) {
    r.point = b;
    r.weights = {0.0, 1.0, 0.0};
    r.region = TriangleRegion::Vertex1;
    return r;
  }
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
    const double den = d1 - d3;
    const double v = den > 0.0 ? d1 / den : 0.0;
    r.point = a + v * ab;
    r.weights = {1.0 - v, v, 0.0};
    r.region = TriangleRegion::Edge0;
    return r;
  }
  const Vec3 cp = p - c;
  const double d5 = ab.dot(cp);
  const double d6 = ac.dot(cp);
  if (d6 >= 0.0 && d5 <= d6) {
    r.point = c;
    r.weights = {0.0, 0.0, 1.0};
    r.region = TriangleRegion::Vertex2;
    return r;
  }
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
    const double den = d2 - d6;
    const double w = den > 0.0 ? d2 / den : 0.0;
    r.point = a + w * ac;
    r.weights = {1.0 - w, 0.0, w};
    r.region = TriangleRegion::Edge2;
    return r;
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
    const double den = (d4 - d3) + (d5 - d6);
    const double w = den > 0.0 ? (d4 - d3) / den : 0.0;
    r.point = b + w * (c - b);
    r.weights = {0.0, 1.0 - w, w};
    r.region = TriangleRegion::Edge1;
    return r;
  }
  const double sum = va + vb + vc;
  const double denom = sum > 0.0 ? 1.0 / sum : 0.0;
  const double v = vb * denom;
  const double w = vc * denom;
  r.point = a + v * ab + w * ac;
  r.weights = {1.0 - v - w, v, w};
  r.region = TriangleRegion::Interior;
  return r;
}

Vec3 closest_point_on_segment(const Vec3& p, const Vec3& a, const Vec3& b, double* t) {
  // Ericson §5.1.2: project, clamp to [0, 1].
  const Vec3 ab = b - a;
  const double len2 = ab.squaredNorm();
  double s = len2 > 0.0 ? (p - a).dot(ab) / len2 : 0.0;
  if (!(s > 0.0)) s = 0.0;
  if (s > 1.0) s = 1.0;
  if (t != nullptr) *t = s;
  return a + s * ab;
}

bool segment_triangle(const Vec3& s0, const Vec3& s1, const Vec3& a, const Vec3& b, const Vec3& c,
                      double edge_tolerance, double* t, std::array<double, 3>* weights) {
  // Möller & Trumbore 1997.
  const Vec3 d = s1 - s0;
  const Vec3 e1 = b - a;
  const Vec3 e2 = c - a;
  const Vec3 pvec = d.cross(e2);
  const double det = e1.dot(pvec);
  if (det == 0.0 || !std::isfinite(det)) return false;
  const double inv = 1.0 / det;
  const Vec3 tvec = s0 - a;
  const double u = tvec.dot(pvec) * inv;
  if (u < -edge_tolerance || u > 1.0 + edge_tolerance) return false;
  const Vec3 qvec = tvec.cross(e1);
  const double v = d.dot(qvec) * inv;
  if (v < -edge_tolerance || u + v > 1.0 + edge_tolerance) return false;
  const double tt = e2.dot(qvec) * inv;
  if (!(tt >= 0.0 && tt <= 1.0)) return false;
  if (t != nullptr) *t = tt;
  if (weights != nullptr) *weights = {1.0 - u - v, u, v};
  return true;
}

bool obb_overlap(const Obb& a, const Obb& b) {
  // Gottschalk, Lin & Manocha 1996; Ericson §4.4.1 (TestOBBOBB).
  const Mat3 R = a.axes.transpose() * b.axes;           // b's axes in a's frame
  const Vec3 t = a.axes.transpose() * (b.center - a.center);
  const double scale = std::max(a.half_extents.maxCoeff(), b.half_extents.maxCoeff());
  const double eps = 1e-12;
  Mat3 absR;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) absR(i, j) = std::abs(R(i, j)) + eps;
  const Vec3& ea = a.half_extents;
  const Vec3& eb = b.half_extents;
  const double slack = 1e-12 * scale;
  // a's face normals
  for (int i = 0; i < 3; ++i) {
    const double ra = ea[i];
    const double rb = eb[0] * absR(i, 0) + eb[1] * absR(i, 1) + eb[2] * absR(i, 2);
    if (std::abs(t[i]) > ra + rb + slack) return false;
  }
  // b's face normals
  for (int j = 0; j < 3; ++j) {
    const double ra = ea[0] * absR(0, j) + ea[1] * absR(1, j) + ea[2] * absR(2, j);
    const double rb = eb[j];
    const double tj = t[0] * R(0, j) + t[1] * R(1, j) + t[2] * R(2, j);
    if (std::abs(tj) > ra + rb + slack) return false;
  }
  // the nine cross products a_i × b_j
  for (int i = 0; i < 3; ++i) {
    const int i1 = (i + 1) % 3;
    const int i2 = (i + 2) % 3;
    for (int j = 0; j < 3; ++j) {
      const int j1 = (j + 1) % 3;
      const int j2 = (j + 2) % 3;
      const double ra = ea[i1] * absR(i2, j) + ea[i2] * absR(i1, j);
      const double rb = eb[j1] * absR(i, j2) + eb[j2] * absR(i, j1);
      const double tl = t[i2] * R(i1, j) - t[i1] * R(i2, j);
      if (std::abs(tl) > ra + rb + slack) return false;
    }
  }
  return true;
}

double obb_squared_distance(const Obb& box, const Vec3& p) {
  const Vec3 local = box.axes.transpose() * (p - box.center);
  double d2 = 0.0;
  for (int i = 0; i < 3; ++i) {
    const double excess = std::abs(local[i]) - box.half_extents[i];
    if (excess > 0.0) d2 += excess * excess;
  }
  return d2;
}

bool obb_segment_overlap(const Obb& box, const Vec3& s0, const Vec3& s1) {
  // Slab test in the box frame (Kay & Kajiya 1986; Ericson §5.3.3).
  const Vec3 p = box.axes.transpose() * (s0 - box.center);
  const Vec3 d = box.axes.transpose() * (s1 - s0);
  double tmin = 0.0;
  double tmax = 1.0;
  for (int i = 0; i < 3; ++i) {
    const double e = box.half_extents[i];
    if (std::abs(d[i]) <= std::numeric_limits<double>::min()) {
      if (std::abs(p[i]) > e) return false;
      continue;
    }
    const double inv = 1.0 / d[i];
    double t1 = (-e - p[i]) * inv;
    double t2 = (e - p[i]) * inv;
    if (t1 > t2) std::swap(t1, t2);
    if (t1 > tmin) tmin = t1;
    if (t2 < tmax) tmax = t2;
    if (tmin > tmax) return false;
  }
  return true;
}

}  // namespace endo::contact
