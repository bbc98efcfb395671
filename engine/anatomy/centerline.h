// Centerline extraction from a lumen segmentation or a lumen surface (seed 0 II.B).
//
// Mask pipeline (extract_centerline(Mask, …)):
//  1. Entry: the voxel nearest to entry_point must be lumen, else InputError
//     (the point in mm and its distance to the lumen). Only the lumen voxels
//     26-connected to it are used.
//  2. Distance transform: exact Euclidean, voxel centre to the nearest
//     non-lumen voxel centre, with its feature transform (distance_transform.h).
//     Voxels beyond the image are not wall, so a vessel cut by the border is open.
//  3. Two Dijkstra fields from the entry over the 26-neighbour graph:
//     the geodesic distance G (edge cost = step length) and the medial-axis
//     minimal-path field with edge cost = length × ½(c(a) + c(b)),
//     c = 1 / ((D/D_max)^p + ε) (the VMTK/fast-marching cost 1/speed with speed
//     a power of the inscribed radius, Antiga et al. 2003; p, ε in the params).
//  4. Endpoints (document of the method):
//     a. open ends: each 26-connected set of lumen voxels on a face of the
//        volume (a cross-section cut by the border) gives one outlet, its
//        voxel of largest D (the cross-section centre);
//     b. capped ends and the rest: TEASAR (Sato et al., "TEASAR: tree-structure
//        extraction algorithm for accurate and robust skeletons", Pacific
//        Graphics 2000): repeatedly the lumen voxel of largest G not yet covered;
//        after each path every voxel within invalidation_scale·D(v) +
//        invalidation_voxels·h of a path voxel v is covered. The ball around the
//        entry is covered first, so the entry's own end gives no outlet.
//     Paths of kind (b) end in a hook towards the farthest rim voxel; their tail
//     is cut back to the first point (from the end) whose scaled inscribed ball
//     tail_scale·D(v) does not contain the path's last voxel, which ends a
//     capped vessel about one radius inside its cap (where the medial axis ends).
//  5. Graph: all minimal paths come from one shortest-path tree, so two paths
//     share their prefix exactly and part where they diverge (by construction
//     on the medial ridge, i.e. where they are farther apart than the local
//     radius within a voxel or two). Branches are the tree pieces between the
//     entry, junctions and ends: a junction ends its parent branch
//     (parent_point = the parent's last point) and starts each child.
//     Leaf branches shorter than prune_radii × D(junction) are pruned (and a
//     parent left with one child is merged with it), until none is left.
//     Branch 0 starts at the entry point; others are in depth-first order.
//  6. Per branch: the voxel polyline is resampled at `step` and pre-smoothed
//     (Gaussian, σ = presmooth_voxels·h); each point is moved sideways (not
//     along the tangent) to the centroid of the lumen cross-section normal to
//     the local tangent (rays in the plane, the boundary where the trilinearly
//     interpolated mask is ½; refine_iterations times); then a local quartic least-squares fit in arclength with Gaussian
//     weights σ = smoothing_radii × r (r the branch's median radius, at least
//     2 voxels) gives the smoothed position and r', r'', r''' (local polynomial
//     regression, Savitzky & Golay 1964; Cleveland 1979); then
//        κ = |r'×r''| / |r'|³,  τ = (r'×r'')·r''' / |r'×r''|²
//     (Frenet–Serret, do Carmo §1-5), and the curve is resampled at `step`.
//  7. Radius r_p: the maximal inscribed radius at the final point, the exact
//     distance D from the point to the nearest non-lumen voxel centre (the
//     feature-transform candidates of the 27 surrounding voxels) minus the
//     voxel-centre bias. That bias is NOT half a voxel for a tube: h/2 is the
//     mean gap for a wall touched at one point, but the inscribed ball of a tube
//     touches it along a circle crossed by N ≈ 2πD/h voxel columns, and the
//     nearest of them is h/(N+1) = h²/(2πD + h) beyond the wall on average;
//     that is what we subtract (h = geometric-mean spacing). Then a local
//     quadratic fit along the branch (σ = radius_smoothing_radii × r) removes
//     the lattice jitter.
//
// Surface pipeline (extract_centerline(TriangleMesh, …)): each open boundary loop
// (a cut vessel end) is extended outward by a straight tube of extension_radii
// loop radii, capped by a fan; the closed surface is voxelised (voxel centre
// inside iff its winding number along the +x ray, counted with the rasteriser's
// top-left rule so shared edges and vertices count once, is non-zero); then the
// mask pipeline; then every leaf branch is cut where it crosses an open end's
// plane, so the outlets are the open ends. The open end nearest the entry is
// not extended, and an entry on that end's plane is moved one voxel into the
// lumen (so branch 0 starts one voxel inside the cut).
#pragma once

#include <Eigen/Core>

#include "engine/anatomy/centerline_graph.h"
#include "engine/anatomy/image.h"
#include "engine/anatomy/mesh.h"

namespace endo::anatomy {

struct CenterlineParams {
  double step = 0.0;               // m, output point spacing; 0 → half the smallest voxel spacing
  double cost_power = 2.0;         // p in c = 1/((D/D_max)^p + ε)
  double cost_epsilon = 1e-3;      // ε
  double invalidation_scale = 1.5; // TEASAR ball: scale·D + voxels·h
  double invalidation_voxels = 2.0;
  double tail_scale = 1.5;         // hook trimming of capped ends (step 4)
  double prune_radii = 2.0;        // leaf branches shorter than this × parent radius are spurious
  int max_endpoints = 1000;        // at most this many end paths are traced (then the search stops)
  double presmooth_voxels = 1.5;   // σ of the pre-smoothing, voxels
  int refine_iterations = 2;
  int cross_section_rays = 48;
  double smoothing_radii = 1.5;    // σ of the final fit, in branch radii (≥ 2 voxels)
  double torsion_smoothing_radii = 4.0;  // σ of the degree-6 fit that gives the torsion
  bool radius_lattice_correction = true;  // subtract h²/(2πD + h) (step 7)
  double radius_smoothing_radii = 1.0;     // σ of the radius fit; 0 = raw per-point radius
  // Surface input only:
  double voxel_size = 0.0;         // m; 0 → smallest open-end radius / 8, or for a closed
                                   // surface the largest bounding-box extent / 100
  double extension_radii = 3.0;    // open ends are extended by this many loop radii
  long long max_voxels = 20'000'000;
};

// Throws endo::InputError for an empty mask or a mask without lumen voxels, an
// entry point whose voxel is not lumen (point in mm, distance to the lumen), or
// a lumen whose only end is the entry.
CenterlineGraph extract_centerline(const Mask& lumen, const Eigen::Vector3d& entry_point,
                                   const CenterlineParams& params = {});

// Surface version. Throws as above, and for a mesh without facets or with
// facets indexing missing vertices.
CenterlineGraph extract_centerline(const TriangleMesh& surface, const Eigen::Vector3d& entry_point,
                                   const CenterlineParams& params = {});

// Voxelises a lumen surface (open ends capped by fans) on a grid with the
// given geometry: voxel centre inside ⇔ non-zero winding number (see above).
Mask voxelize_surface(const TriangleMesh& surface, const ImageGeometry& geometry);

}  // namespace endo::anatomy
