// Test surfaces with known topology, shared by the mesh_check / topology /
// mesh_repair tests. All outward-oriented (facets CCW seen from outside).
#pragma once

#include <cmath>
#include <map>
#include <numbers>
#include <utility>

#include "engine/anatomy/mesh.h"

namespace endo::anatomy::fixtures {

// Unit cube [0,1]³: 8 vertices, 12 facets, volume 1.
inline TriangleMesh unit_cube() {
  TriangleMesh m;
  for (int k = 0; k < 8; ++k) m.vertices.emplace_back(k & 1, (k >> 1) & 1, (k >> 2) & 1);
  m.facets = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
              {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}

// Icosahedron subdivided `levels` times, projected on a sphere:
// V = 10·4^n + 2, F = 20·4^n, E = 30·4^n.
inline TriangleMesh icosphere(int levels, double radius = 1.0, const Vec3& centre = Vec3::Zero()) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  TriangleMesh m;
  m.vertices = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  m.facets = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
              {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
              {3, 8, 9},  {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (Vec3& p : m.vertices) p.normalize();
  for (int level = 0; level < levels; ++level) {
    std::map<std::pair<int, int>, int> midpoint;
    auto mid = [&](int a, int b) {
      const std::pair<int, int> key(std::min(a, b), std::max(a, b));
      const auto it = midpoint.find(key);
      if (it != midpoint.end()) return it->second;
      const int id = static_cast<int>(m.vertices.size());
      m.vertices.push_back((m.vertices[static_cast<size_t>(a)] + m.vertices[static_cast<size_t>(b)]).normalized());
      midpoint.emplace(key, id);
      return id;
    };
    std::vector<Facet> next;
    for (const Facet& f : m.facets) {
      const int ab = mid(f[0], f[1]);
      const int bc = mid(f[1], f[2]);
      const int ca = mid(f[2], f[0]);
      next.push_back({f[0], ab, ca});
      next.push_back({f[1], bc, ab});
      next.push_back({f[2], ca, bc});
      next.push_back({ab, bc, ca});
    }
    m.facets = std::move(next);
  }
  for (Vec3& p : m.vertices) p = centre + radius * p;
  return m;
}

// An open cylinder along +z from z0 to z0 + length: `rings` rings of `segments`
// vertices, no caps, normals pointing radially out.
inline TriangleMesh open_tube(int rings, int segments, double radius, double length, double z0 = 0.0) {
  TriangleMesh m;
  for (int i = 0; i < rings; ++i) {
    const double z = z0 + length * i / (rings - 1);
    for (int j = 0; j < segments; ++j) {
      const double a = 2.0 * std::numbers::pi * j / segments;
      m.vertices.emplace_back(radius * std::cos(a), radius * std::sin(a), z);
    }
  }
  auto id = [&](int i, int j) { return i * segments + (j % segments); };
  for (int i = 0; i + 1 < rings; ++i) {
    for (int j = 0; j < segments; ++j) {
      m.facets.push_back({id(i, j), id(i, j + 1), id(i + 1, j + 1)});
      m.facets.push_back({id(i, j), id(i + 1, j + 1), id(i + 1, j)});
    }
  }
  return m;
}

// Every facet gets its own three vertices (as an STL file stores them).
inline TriangleMesh triangle_soup(const TriangleMesh& m) {
  TriangleMesh s;
  for (const Facet& f : m.facets) {
    const int base = static_cast<int>(s.vertices.size());
    for (int v : f) s.vertices.push_back(m.vertices[static_cast<size_t>(v)]);
    s.facets.push_back({base, base + 1, base + 2});
  }
  return s;
}

// Both meshes in one (indices of b shifted).
inline TriangleMesh merged(const TriangleMesh& a, const TriangleMesh& b) {
  TriangleMesh m = a;
  const int offset = static_cast<int>(a.vertices.size());
  m.vertices.insert(m.vertices.end(), b.vertices.begin(), b.vertices.end());
  for (const Facet& f : b.facets) m.facets.push_back({f[0] + offset, f[1] + offset, f[2] + offset});
  return m;
}

}  // namespace endo::anatomy::fixtures
