// Surface diagnostics: manifoldness, boundary loops, orientation, Euler characteristic.
//
// Pure analysis of a TriangleMesh (no changes). Used by marching-cubes tests
// (watertight, χ = 2 for a sphere, 0 for a torus), by surface repair and by the bake.
#pragma once

#include <vector>

#include "engine/anatomy/mesh.h"

namespace endo::anatomy {

struct MeshCheck {
  int vertex_count = 0;
  int edge_count = 0;          // unique undirected edges
  int facet_count = 0;
  int boundary_edge_count = 0;       // edges in exactly one facet
  int non_manifold_edge_count = 0;   // edges in three or more facets
  int inconsistent_edge_count = 0;   // manifold edges whose two facets traverse it the same way
  int degenerate_facet_count = 0;    // repeated vertex or zero area (relative to scale)
  int unreferenced_vertex_count = 0;
  int component_count = 0;           // edge-connected facet components
  int euler_characteristic = 0;      // V - E + F over referenced vertices
  std::vector<std::vector<int>> boundary_loops;  // vertex indices of each closed boundary loop
  std::vector<int> non_manifold_edges;           // pairs (a, b) flattened: a0, b0, a1, b1, …

  // Every edge in exactly two facets, consistently oriented, no degenerate facet.
  bool watertight() const {
    return boundary_edge_count == 0 && non_manifold_edge_count == 0 && inconsistent_edge_count == 0 &&
           degenerate_facet_count == 0 && facet_count > 0;
  }
};

MeshCheck check_mesh(const TriangleMesh& mesh);

}  // namespace endo::anatomy
