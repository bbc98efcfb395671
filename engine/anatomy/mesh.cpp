#include "engine/anatomy/mesh.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>

namespace endo::anatomy {

namespace {
Vec3 facet_cross(const TriangleMesh& mesh, int f) {
  const Facet& t = mesh.facets[static_cast<size_t>(f)];
  const Vec3& a = mesh.vertices[static_cast<size_t>(t[0])];
  const Vec3& b = mesh.vertices[static_cast<size_t>(t[1])];
  const Vec3& c = mesh.vertices[static_cast<size_t>(t[2])];
  return (b - a).cross(c - a);
}
}  // namespace

Vec3 facet_normal(const TriangleMesh& mesh, int f) {
  const Vec3 n = facet_cross(mesh, f);
  const double len = n.norm();
  return len > 0.0 ? Vec3(n / len) : Vec3::Zero();
}

double facet_area(const TriangleMesh& mesh, int f) { return 0.5 * facet_cross(mesh, f).norm(); }

double surface_area(const TriangleMesh& mesh) {
  double area = 0.0;
  for (size_t f = 0; f < mesh.facets.size(); ++f) area += facet_area(mesh, static_cast<int>(f));
  return area;
}

double enclosed_volume(const TriangleMesh& mesh) {
  double six_v = 0.0;
  for (const Facet& t : mesh.facets) {
    const Vec3& a = mesh.vertices[static_cast<size_t>(t[0])];
    const Vec3& b = mesh.vertices[static_cast<size_t>(t[1])];
    const Vec3& c = mesh.vertices[static_cast<size_t>(t[2])];
    six_v += a.dot(b.cross(c));
  }
  return six_v / 6.0;
}

std::vector<Vec3> vertex_normals(const TriangleMesh& mesh) {
  std::vector<Vec3> normals(mesh.vertices.size(), Vec3::Zero());
  for (size_t f = 0; f < mesh.facets.size(); ++f) {
    const Vec3 n = facet_normal(mesh, static_cast<int>(f));
    const Facet& t = mesh.facets[f];
    for (int k = 0; k < 3; ++k) {
      const Vec3& p = mesh.vertices[static_cast<size_t>(t[static_cast<size_t>(k)])];
      const Vec3& q = mesh.vertices[static_cast<size_t>(t[static_cast<size_t>((k + 1) % 3)])];
      const Vec3& r = mesh.vertices[static_cast<size_t>(t[static_cast<size_t>((k + 2) % 3)])];
      const Vec3 u = q - p;
      const Vec3 v = r - p;
      const double denom = u.norm() * v.norm();
      if (denom <= 0.0) continue;
      const double angle = std::acos(std::clamp(u.dot(v) / denom, -1.0, 1.0));
      normals[static_cast<size_t>(t[static_cast<size_t>(k)])] += angle * n;
    }
  }
  for (Vec3& n : normals) {
    const double len = n.norm();
    if (len > 0.0) n /= len;
  }
  return normals;
}

std::array<Vec3, 2> bounds(const TriangleMesh& mesh) {
  if (mesh.vertices.empty()) return {Vec3::Zero(), Vec3::Zero()};
  Vec3 lo = mesh.vertices.front();
  Vec3 hi = lo;
  for (const Vec3& p : mesh.vertices) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  return {lo, hi};
}

}  // namespace endo::anatomy
