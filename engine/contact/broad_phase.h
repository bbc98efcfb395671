// Broad phase: the "space bounding boxes" of seed 1 II.B.
//
// The lumen facets are grouped per vessel branch (a per-facet label the caller
// supplies, e.g. the nearest centerline branch of each facet centroid); each
// group is wrapped in an oriented bounding box whose axes are the principal axes
// of its vertices (Gottschalk, Lin & Manocha 1996, "OBBTree", §4), and each box
// is split at the median facet centroid along its longest axis until it holds at
// most `leaf_size` facets. A leaf lists its facets; their edges and vertices
// follow from the Topology (the coordinate assemblies).
//
// Queries (used only for first contact, for a free proxy's safe ball and for
// relocalising a lost proxy, never in the per-step topology walk):
//   - nearest_facet: the exact nearest lumen point to x (branch and bound on
//     the box distance, a lower bound of every facet distance inside);
//   - first_entering_crossing: the first facet the segment s0 → s1 crosses from
//     the lumen side to the wall side (facet normal · direction > 0);
//   - facets_in_box: the facets of every leaf whose box overlaps a query OBB.
// nearest_facet and first_entering_crossing allocate nothing and throw nothing
// (fixed traversal stack; a stack overflow is reported in the result).
//
// FclLumen (fcl_lumen.h) offers FCL's BVHModel<OBBRSS> distance query over the
// same surface as an independent implementation.
#pragma once

#include <array>
#include <span>
#include <vector>

#include "engine/anatomy/mesh.h"
#include "engine/anatomy/topology.h"
#include "engine/contact/geometry.h"

namespace endo::contact {

struct SpaceBoxNode {
  Obb box;
  std::array<int, 2> child{-1, -1};  // both −1 for a leaf
  int first = 0;                     // leaf: facets facet_order[first, first + count)
  int count = 0;                     // facets under this node
};

struct SpaceBoxes {
  std::vector<SpaceBoxNode> nodes;
  std::vector<int> branch_labels;  // distinct labels, ascending
  std::vector<int> branch_roots;   // root node of each label's tree
  std::vector<int> facet_order;    // facets grouped by leaf
  int leaf_size = 0;
  double scale = 0.0;              // diagonal of the lumen's axis-aligned bounds
  int max_depth = 0;
  // Unit normal of every facet (out of the lumen), bit for bit what
  // facet_unit_normal (proxy.h) computes: the proxy update reads them instead
  // of recomputing them (it uses them only when there is one per facet of the
  // topology it is given, which must be the surface the boxes were built on).
  std::vector<Vec3> facet_normals;
};

// Builds the boxes. Throws InputError for an empty mesh, a facet index out of
// range, a label array of the wrong size or a negative label, leaf_size < 1.
SpaceBoxes build_space_boxes(const std::vector<anatomy::Vec3>& vertices,
                             const std::vector<anatomy::Facet>& facets,
                             const std::vector<int>& facet_branch, int leaf_size = 8);

struct NearestFacet {
  int facet = -1;
  Vec3 point = Vec3::Zero();
  std::array<double, 3> weights{};
  TriangleRegion region = TriangleRegion::Interior;
  double distance = 0.0;
  bool ok = false;  // false: empty boxes, non-finite query or stack overflow
};

// Exact nearest point of the lumen surface to p (ties: the first facet found
// in the deterministic traversal order). `hint`: a facet believed near p (a
// free proxy's last nearest facet), tested first so that its distance bounds
// the search from the start; the distance found is the same with or without
// it (the minimum over all facets), ties may name the hint. −1 or out of
// range: no hint.
NearestFacet nearest_facet(const SpaceBoxes& boxes, const anatomy::Topology& topology,
                           const std::vector<anatomy::Vec3>& vertices, const Vec3& p, int hint = -1);

struct SegmentHit {
  int facet = -1;  // −1: no entering crossing
  double t = 0.0;  // s0 + t (s1 − s0)
  Vec3 point = Vec3::Zero();
  std::array<double, 3> weights{};  // of `point` in the facet, clamped to the triangle
  bool ok = true;  // false: non-finite input or stack overflow (result unusable)
};

// First crossing of s0 → s1 through a facet from the lumen side (against the
// facet normal, which points into the wall). Crossings out of the wall are
// ignored. Facets meeting the segment within a relative barycentric margin of
// 1e-9 count, so a segment through a shared edge or vertex is never missed.
// Facets listed in `skip` are never reported: a segment starting on the wall
// (a released SSP) lists the facets that contain its start, which its line
// meets only there (t = 0, where rounding decides the sign of t); the caller
// judges that start with the local geometry instead (proxy.cpp, the tangent
// cone of the SSP's element).
SegmentHit first_entering_crossing(const SpaceBoxes& boxes, const anatomy::Topology& topology,
                                   const std::vector<anatomy::Vec3>& vertices, const Vec3& s0,
                                   const Vec3& s1, std::span<const int> skip = {});

// The same boxes over moved vertices (the same facets): every node keeps its
// tree place, facets and axes, and its centre and half extents are refitted
// to the new vertices of its facets (plus the build's pad, 1e-9 × the new
// scale); facet_normals and scale are recomputed as build_space_boxes does.
// A node's box contains its facets, which is all nearest_facet and
// first_entering_crossing need (their box distance stays a lower bound), so
// queries are exact on the moved surface; the split is the original one.
// Used for the wire's offset contact surface (offset_lumen.h): the
// per-anatomy tree, refitted per device in O(facets × depth). Allocates.
// Throws InputError when a facet index is out of range for `vertices`, the
// facet count is not the boxes', or the moved surface has no finite extent.
SpaceBoxes refit_space_boxes(const SpaceBoxes& boxes, const std::vector<anatomy::Vec3>& vertices,
                             const std::vector<anatomy::Facet>& facets);

// Facets of every leaf whose box overlaps `query` (SAT), ascending, no repeats.
// Allocates into `out` (bake time / relocalisation only).
void facets_in_box(const SpaceBoxes& boxes, const Obb& query, std::vector<int>& out);

}  // namespace endo::contact
