// Surface smoothing and simplification of lumen meshes (after marching cubes).
//
// - taubin_smooth: λ|μ low-pass filter (Taubin 1995), uniform (umbrella) weights;
//   removes voxel staircase noise without the shrinkage of Laplacian smoothing.
// - laplacian_smooth: plain umbrella-operator smoothing, for comparison (shrinks).
// - decimate: quadric error metric edge collapse (Garland & Heckbert 1997).
//
// All keep the facet orientation and topology (vertex positions change; decimate
// also removes vertices and facets). Vertices on boundary or non-manifold edges
// stay where they are, so open meshes keep their rims. Unit-agnostic: tolerances
// are relative to the mesh's own scale.
#pragma once

#include "engine/anatomy/mesh.h"

namespace endo::anatomy {

// Taubin 1995 ("A signal processing approach to fair surface design"): each
// iteration is one pass x ← x + λ·Δx then one pass x ← x + μ·Δx, with
// Δx_i = (mean of the neighbours of i) − x_i (uniform weights).
// Requires 0 < λ < −μ; the pass band is k_PB = 1/λ + 1/μ (0.113 for the defaults).
// Throws InputError for iterations < 0 or λ, μ outside that range.
void taubin_smooth(TriangleMesh& mesh, int iterations, double lambda = 0.5, double mu = -0.53);

// `iterations` passes x ← x + λ·Δx (0 < λ ≤ 1): the Laplacian smoothing that
// Taubin 1995 shows shrinks closed surfaces. Throws InputError for bad arguments.
void laplacian_smooth(TriangleMesh& mesh, int iterations, double lambda = 0.5);

// Edge collapses in order of the quadric error (Garland & Heckbert 1997) until at
// most target_facets facets remain or no collapse is allowed. A collapse is
// rejected when it would: violate the link condition (Dey et al. 1999: the two
// endpoints may share only the two vertices opposite the edge, and those two must
// not be joined by an edge), i.e. create a non-manifold edge or pinch/close a
// handle; flip or degenerate a facet; or touch a vertex on a boundary or
// non-manifold edge. Watertight, consistently oriented input stays so. Vertices
// left unreferenced (including ones unreferenced on input) are removed and the
// facets re-indexed. Throws InputError for target_facets < 0 or a facet index out
// of range.
void decimate(TriangleMesh& mesh, int target_facets);

}  // namespace endo::anatomy
