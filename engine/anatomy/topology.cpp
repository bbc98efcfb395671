#include "engine/anatomy/topology.h"

#include <algorithm>
#include <cstdint>

#include "engine/error.h"

namespace endo::anatomy {

namespace {

struct HalfEdge {
  std::uint64_t key;  // (min << 32) | max
  int facet;
  int local;  // facet edge k: vertex k → vertex k + 1
  int from;
};

std::uint64_t edge_key(int a, int b) {
  const auto lo = static_cast<std::uint64_t>(std::min(a, b));
  const auto hi = static_cast<std::uint64_t>(std::max(a, b));
  return (lo << 32) | hi;
}

size_t sz(int i) { return static_cast<size_t>(i); }

}  // namespace

int Topology::edge_between(int a, int b) const {
  if (a < 0 || a >= vertex_count || b < 0 || b >= vertex_count) return -1;
  for (int s = vertex_edge_start[sz(a)]; s < vertex_edge_start[sz(a) + 1]; ++s) {
    if (vertex_neighbor_list[sz(s)] == b) return vertex_edge_list[sz(s)];
  }
  return -1;
}

int Topology::edge_of_facet(int f, int a, int b) const {
  const Facet& t = facet_vertices[sz(f)];
  for (int k = 0; k < 3; ++k) {
    const int p = t[sz(k)];
    const int q = t[sz((k + 1) % 3)];
    if ((p == a && q == b) || (p == b && q == a)) return facet_edges[sz(f)][sz(k)];
  }
  return -1;
}

int Topology::local_vertex(int f, int v) const {
  const Facet& t = facet_vertices[sz(f)];
  for (int k = 0; k < 3; ++k) {
    if (t[sz(k)] == v) return k;
  }
  return -1;
}

int Topology::local_edge(int f, int e) const {
  for (int k = 0; k < 3; ++k) {
    if (facet_edges[sz(f)][sz(k)] == e) return k;
  }
  return -1;
}

int Topology::facet_across(int f, int e) const {
  const int k = local_edge(f, e);
  return k < 0 ? -1 : facet_neighbors[sz(f)][sz(k)];
}

int Topology::opposite_vertex(int f, int e) const {
  const int k = local_edge(f, e);
  return k < 0 ? -1 : facet_vertices[sz(f)][sz((k + 2) % 3)];
}

Topology build_topology(const TriangleMesh& mesh, const std::string& source_name) {
  Topology topo;
  const int nv = static_cast<int>(mesh.vertices.size());
  const int nf = static_cast<int>(mesh.facets.size());
  topo.vertex_count = nv;
  topo.facet_vertices = mesh.facets;

  std::vector<HalfEdge> half_edges;
  half_edges.reserve(sz(nf) * 3);
  for (int f = 0; f < nf; ++f) {
    const Facet& t = mesh.facets[sz(f)];
    for (int k = 0; k < 3; ++k) {
      if (t[sz(k)] < 0 || t[sz(k)] >= nv) {
        throw InputError(source_name + ": facet " + std::to_string(f),
                         "vertex index " + std::to_string(t[sz(k)]) + " with " + std::to_string(nv) + " vertices",
                         "indices in [0, vertex count)");
      }
    }
    if (t[0] == t[1] || t[1] == t[2] || t[2] == t[0]) {
      throw InputError(source_name + ": facet " + std::to_string(f),
                       "a repeated vertex (" + std::to_string(t[0]) + ", " + std::to_string(t[1]) + ", " +
                           std::to_string(t[2]) + ")",
                       "three distinct vertices (repair the surface first)");
    }
    for (int k = 0; k < 3; ++k) {
      const int a = t[sz(k)];
      const int b = t[sz((k + 1) % 3)];
      half_edges.push_back({edge_key(a, b), f, k, a});
    }
  }
  std::sort(half_edges.begin(), half_edges.end(), [](const HalfEdge& x, const HalfEdge& y) {
    return x.key != y.key ? x.key < y.key : x.facet < y.facet;
  });

  topo.facet_edges.assign(sz(nf), {-1, -1, -1});
  topo.facet_neighbors.assign(sz(nf), {-1, -1, -1});
  for (size_t i = 0; i < half_edges.size();) {
    size_t j = i + 1;
    while (j < half_edges.size() && half_edges[j].key == half_edges[i].key) ++j;
    const HalfEdge& h0 = half_edges[i];
    const int a = static_cast<int>(h0.key >> 32);
    const int b = static_cast<int>(h0.key & 0xffffffffu);
    const std::string where = source_name + ": edge (" + std::to_string(a) + ", " + std::to_string(b) + ")";
    if (j - i > 2) {
      throw InputError(where, "a non-manifold edge in " + std::to_string(j - i) + " facets",
                       "every edge in one or two facets");
    }
    const int e = static_cast<int>(topo.edge_vertices.size());
    topo.edge_vertices.push_back({a, b});
    topo.facet_edges[sz(h0.facet)][sz(h0.local)] = e;
    if (j - i == 1) {
      topo.edge_facets.push_back({h0.facet, -1});
      topo.is_boundary_edge.push_back(1);
    } else {
      const HalfEdge& h1 = half_edges[i + 1];
      if (h0.from == h1.from) {
        throw InputError(where,
                         "facets " + std::to_string(h0.facet) + " and " + std::to_string(h1.facet) +
                             " traverse it the same way (inconsistent orientation)",
                         "a consistently oriented surface (repair the surface first)");
      }
      topo.facet_edges[sz(h1.facet)][sz(h1.local)] = e;
      topo.facet_neighbors[sz(h0.facet)][sz(h0.local)] = h1.facet;
      topo.facet_neighbors[sz(h1.facet)][sz(h1.local)] = h0.facet;
      if (h0.from == a) {
        topo.edge_facets.push_back({h0.facet, h1.facet});
      } else {
        topo.edge_facets.push_back({h1.facet, h0.facet});
      }
      topo.is_boundary_edge.push_back(0);
    }
    i = j;
  }

  // Corners per vertex, then each vertex's fan. In facet (v, p, q) (v at local
  // index k), the first spoke v–p is facet edge k and the second spoke q–v is
  // edge (k + 2) % 3. Counter-clockwise around v the next facet is the one across
  // the second spoke; the previous one is across the first spoke.
  std::vector<int> corner_start(sz(nv) + 1, 0);
  for (const Facet& t : mesh.facets) {
    for (int v : t) ++corner_start[sz(v) + 1];
  }
  for (int v = 0; v < nv; ++v) corner_start[sz(v) + 1] += corner_start[sz(v)];
  std::vector<int> corner_facet(sz(corner_start.back()));
  {
    std::vector<int> fill(corner_start.begin(), corner_start.end() - 1);
    for (int f = 0; f < nf; ++f) {
      for (int v : mesh.facets[sz(f)]) corner_facet[sz(fill[sz(v)]++)] = f;
    }
  }

  topo.vertex_facet_start.assign(sz(nv) + 1, 0);
  topo.vertex_edge_start.assign(sz(nv) + 1, 0);
  topo.vertex_facet_list.reserve(corner_facet.size());
  topo.vertex_edge_list.reserve(corner_facet.size() + half_edges.size());
  topo.vertex_neighbor_list.reserve(corner_facet.size() + half_edges.size());
  topo.is_boundary_vertex.assign(sz(nv), 0);
  for (int v = 0; v < nv; ++v) {
    const int c0 = corner_start[sz(v)];
    const int c1 = corner_start[sz(v) + 1];
    topo.vertex_facet_start[sz(v)] = static_cast<int>(topo.vertex_facet_list.size());
    topo.vertex_edge_start[sz(v)] = static_cast<int>(topo.vertex_edge_list.size());
    if (c0 == c1) continue;  // an unreferenced vertex: empty fan
    // Start of the fan: a facet with no predecessor (first spoke on the boundary),
    // else the lowest-numbered incident facet. Two such facets mean a pinch.
    int start = -1;
    int open_starts = 0;
    for (int c = c0; c < c1; ++c) {
      const int f = corner_facet[sz(c)];
      const int k = topo.local_vertex(f, v);
      if (topo.facet_neighbors[sz(f)][sz(k)] < 0) {
        ++open_starts;
        if (start < 0) start = f;
      }
    }
    const bool boundary = open_starts > 0;
    if (!boundary) start = corner_facet[sz(c0)];
    topo.is_boundary_vertex[sz(v)] = boundary ? 1 : 0;
    int f = start;
    int count = 0;
    while (true) {
      const int k = topo.local_vertex(f, v);
      const int spoke = topo.facet_edges[sz(f)][sz(k)];
      topo.vertex_facet_list.push_back(f);
      topo.vertex_edge_list.push_back(spoke);
      topo.vertex_neighbor_list.push_back(mesh.facets[sz(f)][sz((k + 1) % 3)]);
      ++count;
      const int next = topo.facet_neighbors[sz(f)][sz((k + 2) % 3)];
      if (next < 0) {
        // The closing boundary spoke q–v.
        topo.vertex_edge_list.push_back(topo.facet_edges[sz(f)][sz((k + 2) % 3)]);
        topo.vertex_neighbor_list.push_back(mesh.facets[sz(f)][sz((k + 2) % 3)]);
        break;
      }
      if (next == start || count > c1 - c0) break;
      f = next;
    }
    if (count != c1 - c0 || open_starts > 1) {
      throw InputError(source_name + ": vertex " + std::to_string(v),
                       "a pinch vertex: its " + std::to_string(c1 - c0) +
                           " facets do not form one fan (one fan holds " + std::to_string(count) + ")",
                       "the facets around each vertex joined edge to edge into one fan");
    }
  }
  topo.vertex_facet_start[sz(nv)] = static_cast<int>(topo.vertex_facet_list.size());
  topo.vertex_edge_start[sz(nv)] = static_cast<int>(topo.vertex_edge_list.size());
  return topo;
}

}  // namespace endo::anatomy
