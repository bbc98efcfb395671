#include "engine/anatomy/mesh_check.h"

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <string>

#include <Eigen/Geometry>

#include "engine/error.h"

namespace endo::anatomy {

namespace {

// One directed edge a -> b of a facet, keyed by its undirected vertex pair.
struct HalfEdge {
  std::uint64_t key;  // (min << 32) | max
  int from;
  int to;
  int facet;
};

std::uint64_t edge_key(int a, int b) {
  const auto lo = static_cast<std::uint64_t>(std::min(a, b));
  const auto hi = static_cast<std::uint64_t>(std::max(a, b));
  return (lo << 32) | hi;
}

// Union–find with path halving (Tarjan 1975), for edge-connected facet components.
int find_root(std::vector<int>& parent, int x) {
  while (parent[static_cast<size_t>(x)] != x) {
    parent[static_cast<size_t>(x)] = parent[static_cast<size_t>(parent[static_cast<size_t>(x)])];
    x = parent[static_cast<size_t>(x)];
  }
  return x;
}

void unite(std::vector<int>& parent, int a, int b) {
  a = find_root(parent, a);
  b = find_root(parent, b);
  if (a == b) return;
  if (a < b) std::swap(a, b);
  parent[static_cast<size_t>(a)] = b;  // the lower index is the root: deterministic
}

}  // namespace

MeshCheck check_mesh(const TriangleMesh& mesh) {
  MeshCheck out;
  const int nv = static_cast<int>(mesh.vertices.size());
  const int nf = static_cast<int>(mesh.facets.size());
  out.vertex_count = nv;
  out.facet_count = nf;

  for (int f = 0; f < nf; ++f) {
    for (int k = 0; k < 3; ++k) {
      const int v = mesh.facets[static_cast<size_t>(f)][static_cast<size_t>(k)];
      if (v < 0 || v >= nv) {
        throw InputError("mesh facet " + std::to_string(f),
                         "vertex index " + std::to_string(v) + " with " + std::to_string(nv) + " vertices",
                         "indices in [0, vertex count)");
      }
    }
  }

  // Degenerate facets: a repeated vertex, or an area below 1e-12 × (bbox diagonal)²
  // (relative to the mesh's scale; NaN areas count as degenerate).
  const auto box = bounds(mesh);
  const double diag2 = (box[1] - box[0]).squaredNorm();
  const double area_floor = 1e-12 * diag2;
  std::vector<char> referenced(static_cast<size_t>(nv), 0);
  std::vector<HalfEdge> half_edges;
  half_edges.reserve(static_cast<size_t>(nf) * 3);
  for (int f = 0; f < nf; ++f) {
    const Facet& t = mesh.facets[static_cast<size_t>(f)];
    for (int v : t) referenced[static_cast<size_t>(v)] = 1;
    const bool repeated = t[0] == t[1] || t[1] == t[2] || t[2] == t[0];
    if (repeated || !(facet_area(mesh, f) >= area_floor)) ++out.degenerate_facet_count;
    for (int k = 0; k < 3; ++k) {
      const int a = t[static_cast<size_t>(k)];
      const int b = t[static_cast<size_t>((k + 1) % 3)];
      if (a == b) continue;  // a collapsed side is not an edge
      half_edges.push_back({edge_key(a, b), a, b, f});
    }
  }
  const int referenced_count = static_cast<int>(std::count(referenced.begin(), referenced.end(), 1));
  out.unreferenced_vertex_count = nv - referenced_count;

  std::sort(half_edges.begin(), half_edges.end(), [](const HalfEdge& x, const HalfEdge& y) {
    return x.key != y.key ? x.key < y.key : x.facet < y.facet;
  });

  std::vector<int> parent(static_cast<size_t>(nf));
  std::iota(parent.begin(), parent.end(), 0);
  std::vector<const HalfEdge*> boundary;  // boundary half-edges, in facet direction
  for (size_t i = 0; i < half_edges.size();) {
    size_t j = i + 1;
    while (j < half_edges.size() && half_edges[j].key == half_edges[i].key) ++j;
    const size_t n = j - i;
    ++out.edge_count;
    if (n == 1) {
      ++out.boundary_edge_count;
      boundary.push_back(&half_edges[i]);
    } else if (n == 2) {
      if (half_edges[i].from == half_edges[i + 1].from) ++out.inconsistent_edge_count;
    } else {
      ++out.non_manifold_edge_count;
      out.non_manifold_edges.push_back(std::min(half_edges[i].from, half_edges[i].to));
      out.non_manifold_edges.push_back(std::max(half_edges[i].from, half_edges[i].to));
    }
    for (size_t k = i + 1; k < j; ++k) unite(parent, half_edges[i].facet, half_edges[k].facet);
    i = j;
  }
  for (int f = 0; f < nf; ++f) {
    if (find_root(parent, f) == f) ++out.component_count;
  }
  out.euler_characteristic = referenced_count - out.edge_count + nf;

  // Boundary loops: chain the boundary edges vertex to vertex. Each edge is used
  // once; at a vertex with several unused boundary edges (a pinch), the edge that
  // continues in the facets' direction (leaves the vertex) wins, then the lowest
  // index, so the result is deterministic. Only chains that close are loops.
  std::vector<int> incident_start(static_cast<size_t>(nv) + 1, 0);
  for (const HalfEdge* h : boundary) {
    ++incident_start[static_cast<size_t>(h->from) + 1];
    ++incident_start[static_cast<size_t>(h->to) + 1];
  }
  for (int v = 0; v < nv; ++v) incident_start[static_cast<size_t>(v) + 1] += incident_start[static_cast<size_t>(v)];
  std::vector<int> incident(static_cast<size_t>(incident_start.back()));
  {
    std::vector<int> fill(incident_start.begin(), incident_start.end() - 1);
    for (size_t e = 0; e < boundary.size(); ++e) {
      incident[static_cast<size_t>(fill[static_cast<size_t>(boundary[e]->from)]++)] = static_cast<int>(e);
      incident[static_cast<size_t>(fill[static_cast<size_t>(boundary[e]->to)]++)] = static_cast<int>(e);
    }
  }
  std::vector<char> used(boundary.size(), 0);
  for (size_t first = 0; first < boundary.size(); ++first) {
    if (used[first]) continue;
    used[first] = 1;
    const int start = boundary[first]->from;
    std::vector<int> loop{start};
    int current = boundary[first]->to;
    bool closed = false;
    while (true) {
      if (current == start) {
        closed = true;
        break;
      }
      loop.push_back(current);
      int best = -1;
      bool best_forward = false;
      for (int s = incident_start[static_cast<size_t>(current)]; s < incident_start[static_cast<size_t>(current) + 1]; ++s) {
        const int e = incident[static_cast<size_t>(s)];
        if (used[static_cast<size_t>(e)]) continue;
        const bool forward = boundary[static_cast<size_t>(e)]->from == current;
        if (best < 0 || (forward && !best_forward)) {
          best = e;
          best_forward = forward;
        }
      }
      if (best < 0) break;  // dead end: an open chain (only next to non-manifold edges)
      used[static_cast<size_t>(best)] = 1;
      const HalfEdge* h = boundary[static_cast<size_t>(best)];
      current = h->from == current ? h->to : h->from;
    }
    if (closed) out.boundary_loops.push_back(std::move(loop));
  }
  return out;
}

}  // namespace endo::anatomy
