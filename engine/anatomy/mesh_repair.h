// Surface repair: turn an imported triangle surface (STL soup, marching-cubes
// output, a surface made elsewhere) into a welded, manifold, consistently and
// outward-oriented lumen surface, or refuse it with a clear account.
//
// Steps (repair_surface):
//   1. refuse an empty mesh, out-of-range indices, NaN/Inf coordinates, zero extent;
//   2. weld vertices closer than a tolerance (spatial hash; the lowest index wins);
//   3. drop degenerate facets (repeated vertex, area below a fraction of the
//      squared bounding-box diagonal), duplicate facets, unreferenced vertices;
//   4. find non-manifold edges (three or more facets) and pinch vertices;
//   5. orient: breadth-first over edge-adjacent facets, flipping each to agree
//      with its neighbour; a component that cannot agree is non-orientable;
//      then each component is turned outward (normals out of the lumen): the
//      signed volume of the component, with each boundary loop capped virtually
//      by a fan to its centroid, must be positive;
//   6. classify boundary loops: an outlet (a vessel's open cut end) is roughly
//      planar, has the size of the vessel cross-section just behind it and the
//      surface leaves it into the lumen (along −normal); any other loop is a hole;
//   7. find self-intersections (non-adjacent facets that intersect);
//   8. refuse (InputError) non-manifold edges or vertices, non-orientable
//      components, holes and self-intersections (the last two unless allowed).
//
// Units: whatever the mesh is in (the engine passes metres); tolerances are
// relative to the bounding-box diagonal. summary() and error messages print
// lengths in millimetres, assuming the mesh is in metres.
#pragma once

#include <string>
#include <vector>

#include "engine/anatomy/mesh.h"

namespace endo::anatomy {

// A boundary loop of the repaired surface.
struct BoundaryLoop {
  std::vector<int> vertices;  // indices into the repaired mesh, in the facets' direction
  int vertex_count = 0;
  Vec3 centroid = Vec3::Zero();  // length-weighted centroid of the loop polyline
  Vec3 normal = Vec3::Zero();    // best-fit plane normal, pointing out of the lumen
  double radius = 0.0;           // length-weighted mean distance of the loop from its centroid
  double planarity = 0.0;        // max distance to the best-fit plane / radius
  double vessel_radius = 0.0;    // median distance from the loop's axis of the surface just behind it (0: none)
  double axial_departure = 0.0;  // mean cosine between the surface leaving the loop and −normal (1: a tube's end)
};
using Outlet = BoundaryLoop;
using Hole = BoundaryLoop;

struct RepairOptions {
  double relative_weld_tolerance = 1e-6;   // × bounding-box diagonal
  double relative_degenerate_area = 1e-12; // × (bounding-box diagonal)²
  bool allow_holes = false;              // report holes instead of refusing them
  bool allow_self_intersections = false; // report self-intersections instead of refusing them
  // Outlet criteria (all three must hold). Planarity: max distance of the loop to
  // its best-fit plane / its radius; 0.3 admits ragged cut ends (carotids.stl's
  // external carotid end measures 0.26). Radius ratio: the vessel radius just
  // behind the loop / the loop radius within [1/ratio, ratio]. Axial departure:
  // the surface must leave the loop into the lumen (mean cosine to −normal), not
  // along the loop's plane as the wall around a hole does.
  double outlet_planarity = 0.3;
  double outlet_radius_ratio = 1.5;
  double outlet_axial_departure = 0.5;
  bool check_self_intersections = true;
};

struct RepairReport {
  int input_vertices = 0;
  int input_facets = 0;
  int welded_vertices = 0;        // vertices merged into a lower-numbered one
  int degenerate_removed = 0;
  int duplicate_removed = 0;
  int unreferenced_removed = 0;   // vertices no facet used (after the weld)
  int flipped_facets = 0;         // facets whose final orientation differs from the input's
  int components = 0;             // edge-connected facet components
  int non_orientable_components = 0;
  int euler_characteristic = 0;   // V − E + F of the repaired surface
  int output_vertices = 0;
  int output_facets = 0;
  std::vector<Outlet> outlets;
  std::vector<Hole> holes;
  std::vector<Vec3> non_manifold_locations;  // midpoints of non-manifold edges, then pinch vertices
  int non_manifold_edges = 0;
  int pinch_vertices = 0;
  std::vector<Vec3> self_intersection_locations;  // one point on each intersecting facet pair's overlap

  // Multi-line human-readable account, lengths in mm (mesh assumed in metres).
  std::string summary() const;
};

struct RepairedSurface {
  TriangleMesh mesh;
  RepairReport report;
};

// Merges vertices closer than `tolerance` (absolute, in the mesh's units; > 0)
// with a spatial hash of cell size `tolerance`. Deterministic: vertices are
// visited in index order and each joins the lowest-numbered kept vertex within
// the tolerance, whose position is kept. The result holds the kept vertices in
// their original order; facets are remapped (a facet may now repeat a vertex).
// `merged`, when given, receives the number of vertices merged away.
TriangleMesh weld_vertices(const TriangleMesh& mesh, double tolerance, int* merged = nullptr);

// Removes facets with a repeated vertex or an area below
// relative_area × (bounding-box diagonal)² (NaN areas too). Returns the count removed.
int remove_degenerate_facets(TriangleMesh& mesh, double relative_area);

// Removes facets with the same three vertices as an earlier facet (in either
// orientation). Returns the count removed.
int remove_duplicate_facets(TriangleMesh& mesh);

// Removes vertices no facet uses, keeping the others' order. Returns the count removed.
int compact_vertices(TriangleMesh& mesh);

// Points where non-adjacent facets (sharing no vertex) intersect or touch, one per
// facet pair, found with a uniform grid and the triangle–triangle interval test
// of Möller (1997), "A fast triangle-triangle intersection test", J. Graphics Tools 2(2).
std::vector<Vec3> self_intersections(const TriangleMesh& mesh);

// Every step above without refusing: what was found is in the report. The mesh
// is repaired as far as it can be (orientation is left as found in a
// non-orientable component). Throws InputError only when it cannot go on: an
// empty mesh, NaN/Inf coordinates, indices out of range, zero extent, or no
// facet left after cleaning.
RepairedSurface diagnose_surface(TriangleMesh mesh, const RepairOptions& options, const std::string& source_name);

// diagnose_surface, then InputError (where = source_name) for an empty or
// non-finite mesh, non-manifold edges or vertices, non-orientable components,
// holes (unless options.allow_holes) or self-intersections (unless
// options.allow_self_intersections), with counts and the first few locations in
// mm. Open ends classified as outlets are allowed.
RepairedSurface repair_surface(TriangleMesh mesh, const RepairOptions& options, const std::string& source_name);

}  // namespace endo::anatomy
