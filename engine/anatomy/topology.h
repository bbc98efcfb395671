// Surface topology: the "coordinate assemblies" of seed 1 II.B.
//
// Adjacency of vertices, edges and facets of a manifold, consistently oriented
// TriangleMesh, built once (bake time) into compact arrays so that the HIP/SSP
// proxy walk of seed 1 III.A (facet ABC → edge AC → facet ACD → vertex …) can
// index them directly every 1 ms step: the queries allocate nothing, throw
// nothing and use no maps.
//
// Conventions
//  - edge_vertices[e] = {a, b} with a < b; edges are numbered in increasing (a, b).
//  - facet edge k joins facet vertex k and vertex (k + 1) % 3, so the vertex
//    opposite edge k is vertex (k + 2) % 3.
//  - facet_neighbors[f][k] is the facet across edge k, −1 on a boundary.
//  - edge_facets[e] = {f0, f1}: on an interior edge f0 traverses it a → b and f1
//    traverses it b → a; on a boundary edge f0 is its only facet and f1 = −1.
//  - The fan of vertex v (its incident facets) is in rotational order,
//    counter-clockwise seen from outside (around the facets' normals): each
//    facet follows the one it shares a spoke edge with. For a boundary vertex
//    the fan starts at the facet whose first spoke (v → its next vertex) is a
//    boundary edge and ends at the other boundary edge. The spokes (incident
//    edges) are listed in the same order: spoke i is the edge from v to facet i's
//    next vertex after v; a boundary vertex has one more spoke than facets (the
//    last is the closing boundary edge). neighbors_of_vertex(v)[i] is the other
//    end of spoke i.
#pragma once

#include <array>
#include <span>
#include <string>
#include <vector>

#include "engine/anatomy/mesh.h"

namespace endo::anatomy {

struct Topology {
  int vertex_count = 0;
  std::vector<Facet> facet_vertices;                 // copy of the mesh's facets
  std::vector<std::array<int, 2>> edge_vertices;     // {a, b}, a < b
  std::vector<std::array<int, 2>> edge_facets;       // {f0, f1}, f1 = −1 on a boundary
  std::vector<std::array<int, 3>> facet_edges;       // edge k joins vertex k and k + 1
  std::vector<std::array<int, 3>> facet_neighbors;   // facet across edge k, −1 on a boundary
  // Per-vertex CSR arrays: entries of vertex v are [start[v], start[v + 1]).
  std::vector<int> vertex_facet_start;   // size V + 1
  std::vector<int> vertex_facet_list;    // fans, rotational order
  std::vector<int> vertex_edge_start;    // size V + 1
  std::vector<int> vertex_edge_list;     // spokes, same rotational order
  std::vector<int> vertex_neighbor_list; // other end of each spoke (indexed like vertex_edge_list)
  std::vector<char> is_boundary_vertex;  // 1 where a boundary edge touches the vertex
  std::vector<char> is_boundary_edge;    // 1 where edge_facets[e][1] == −1

  int facet_count() const { return static_cast<int>(facet_vertices.size()); }
  int edge_count() const { return static_cast<int>(edge_vertices.size()); }

  std::span<const int> facets_of_vertex(int v) const {
    return range(vertex_facet_list, vertex_facet_start, v);
  }
  std::span<const int> edges_of_vertex(int v) const { return range(vertex_edge_list, vertex_edge_start, v); }
  std::span<const int> neighbors_of_vertex(int v) const {
    return range(vertex_neighbor_list, vertex_edge_start, v);
  }

  // The edge joining vertices a and b, −1 if there is none. O(valence of a).
  int edge_between(int a, int b) const;
  // The edge of facet f joining a and b, −1 if f has no such edge. O(1).
  int edge_of_facet(int f, int a, int b) const;
  // Local index (0, 1, 2) of vertex v in facet f, −1 if v is not in f.
  int local_vertex(int f, int v) const;
  // Local index (0, 1, 2) of edge e in facet f, −1 if e is not an edge of f.
  int local_edge(int f, int e) const;
  // The facet across edge e from facet f (−1 at a boundary or if f is not on e).
  int facet_across(int f, int e) const;
  // The vertex of facet f opposite edge e (−1 if e is not an edge of f).
  int opposite_vertex(int f, int e) const;

 private:
  static std::span<const int> range(const std::vector<int>& list, const std::vector<int>& start, int v) {
    const auto b = static_cast<size_t>(start[static_cast<size_t>(v)]);
    const auto e = static_cast<size_t>(start[static_cast<size_t>(v) + 1]);
    return std::span<const int>(list.data() + b, e - b);
  }
};

// Builds the topology. Throws InputError (where = source_name) when a facet has an
// index out of range or a repeated vertex, when an edge is in three or more facets
// (non-manifold), when two facets traverse a shared edge the same way
// (inconsistent orientation), or when a vertex's facets do not form one fan
// (a pinch vertex): the proxy walk cannot work on such a surface.
Topology build_topology(const TriangleMesh& mesh, const std::string& source_name = "surface mesh");

}  // namespace endo::anatomy
