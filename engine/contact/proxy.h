// Collision separation (seed 1 III.A): HIP, SSP and the constraint element.
//
// Every guidewire node (or a 3-DOF stylus point, the same code) has a HIP
// (haptic interaction point: where the device / the rod's unconstrained motion
// puts it) and an SSP (simulation space point, the proxy). While the HIP is in
// the lumen the SSP coincides with it (ElementKind::Free). When the segment
// SSP → HIP crosses the wall, the SSP stops at the crossing, held by that facet;
// from then on it moves to the point of the wall nearest the HIP that is
// reachable by walking the topology from its current element, the god-object
// rule of Zilles & Salisbury 1995 ("A constraint-based god-object method for
// haptic display", IROS) on a triangulated surface:
//
//   facet ABC: closest point of ABC to the HIP (Ericson §5.1.5). Inside ABC:
//   done (Facet). On edge AC: the facet ACD across it is tried; if ACD has a
//   strictly nearer point the walk moves on to ACD, otherwise the SSP rests on
//   the edge (Edge: a convex edge, the minimum of both facets). On vertex A:
//   the facets of A's fan are tried; none nearer: the SSP rests on the vertex
//   (Vertex: three or more facets).
//
// Each move strictly decreases |SSP − HIP|, so the walk cannot cycle; it is cut
// at ProxyParams::max_hops (then reported, see below). No global search.
//
// Release (back to Free): the motion d = HIP − SSP leaves the SSP into the
// lumen, judged on the tangent cone of its element (the facet's plane, the
// edge's two half-planes, the vertex's infinite fan): the closest point c of
// SSP + d on that cone and the sign of (SSP + d − c)·pseudonormal of c's
// feature (facet normal, edge pseudonormal = sum of the two facet normals, or
// the angle-weighted vertex pseudonormal; Bærentzen & Aanæs 2005, "Signed
// distance computation using the angle weighted pseudonormal", IEEE TVCG
// 11(3)), exact on any embedded cone: convex, concave or saddle. (The sign of
// d·pseudonormal alone is only right where the SSP is the point of the wall
// nearest the HIP, i.e. after the walk, not before it.) The released SSP
// then moves to the HIP unless one segment query of the broad phase, started
// exactly at the SSP, finds the segment entering the wall (first contact);
// the facets that contain the SSP are left out of it (its line meets them
// only at its start, which the cone test judged). A free SSP's query is
// skipped while the HIP stays inside its safe ball (a ball around a point of
// the lumen with radius its distance to the wall, which the segment cannot
// leave), and when the HIP has left it, while the segment lies inside the new
// safe ball around the HIP (asked first, as the free SSP needs it anyway).
//
// Folded edges (two facets lying back to back, unit normals summing to less
// than 1e-6: a defect of the surface, e.g. a flap folded flat over a
// T-junction) have no usable pseudonormal. The walk does not cross them, and
// an SSP on such an edge, on a vertex with such a spoke, or on a facet with a
// folded neighbour leaves only when d is on the lumen side of every facet
// concerned (conservative: the SSP stays on the wall rather than go through).
//
// Two entry points:
//   - update_proxy(topology, vertices, proxy, hip): the topology walk alone.
//     It never touches the broad phase and returns NeedsBroadPhase when a free
//     proxy leaves its safe ball or a proxy is released, WalkFailed when the
//     walk cannot finish (hop limit, NaN, bad element).
//   - update_proxy(topology, vertices, boxes, proxy, hip): the whole rule: the
//     walk, then the broad phase for first contact / release, and relocalisation
//     (exact nearest surface point, inside/outside by pseudonormal) when the
//     walk fails; Fault when that fails too (non-finite HIP, broken boxes): the
//     SSP is left where it was and the caller zeroes the force.
//
// Both are allocation-free, exception-free, I/O-free and deterministic.
// Geometry: the rest lumen surface (facet normals out of the lumen, into the
// wall, as in mesh.h). The SSP is always inside the lumen or on its surface.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "engine/anatomy/topology.h"
#include "engine/contact/broad_phase.h"
#include "engine/contact/geometry.h"

namespace endo::contact {

enum class ElementKind : std::uint8_t { Free, Facet, Edge, Vertex };

enum class ProxyStatus : std::uint8_t {
  Free,             // SSP = HIP, in the lumen
  Contact,          // SSP on the wall, held by its constraint element
  NeedsBroadPhase,  // topology-only update: safe ball left or released; SSP on its last valid place
  WalkFailed,       // topology-only update: walk could not finish; proxy unchanged
  Relocalised,      // full update: walk failed, broad phase placed the SSP again
  Fault             // full update: no valid placement; proxy unchanged, zero the force
};

struct Proxy {
  Vec3 ssp = Vec3::Zero();  // simulation space point (m)
  Vec3 hip = Vec3::Zero();  // last HIP given
  ElementKind kind = ElementKind::Free;
  int element = -1;         // facet, edge or vertex index (−1 when Free)
  // A facet containing the SSP, its vertices and the SSP's barycentric
  // weights in it (the support the wall response pushes on). Valid in contact.
  int facet = -1;
  std::array<int, 3> vertices{-1, -1, -1};
  std::array<double, 3> weights{0.0, 0.0, 0.0};
  // Contact direction (unit, into the wall): (HIP − SSP)/|HIP − SSP|, or the
  // element's pseudonormal when they coincide. Penetration |HIP − SSP| (m),
  // 0 when the HIP is not on the wall side.
  Vec3 normal = Vec3::Zero();
  double penetration = 0.0;
  // Free proxy's safe ball (radius 0: none, the next move is checked).
  Vec3 ball_center = Vec3::Zero();
  double ball_radius = 0.0;
  // The facet nearest the ball's centre (or the contact facet while on the
  // wall): where the next safe ball's nearest_facet query starts its bound. A
  // search hint only, it changes no result (−1: none).
  int ball_facet = -1;
  // Diagnostics of the last update.
  int hops = 0;          // facets visited by the walk
  int casts = 0;         // broad-phase segment queries
  // Start of the last segment query (the SSP then), or of the segment a new
  // safe ball cleared instead of a query (casts not counted).
  Vec3 cast_from = Vec3::Zero();
  int relocalisations = 0;  // cumulative
  int faults = 0;           // cumulative
};

struct ProxyParams {
  int max_hops = 64;        // walk length bound per update
  int max_phases = 4;       // walk / cast alternations per update
  // A free SSP's safe ball is shrunk by this fraction.
  double ball_margin = 1e-6;
};

// A free proxy at `position` (which the caller guarantees is in the lumen) with
// no safe ball yet.
Proxy make_free_proxy(const Vec3& position);

// Topology walk only (see the header comment).
ProxyStatus update_proxy(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& lumen_vertices,
                         Proxy& proxy, const Vec3& hip, const ProxyParams& params = {});

// The whole rule with first contact, release and relocalisation.
ProxyStatus update_proxy(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& lumen_vertices,
                         const SpaceBoxes& boxes, Proxy& proxy, const Vec3& hip, const ProxyParams& params = {});

// Place a proxy from scratch at `point`: Free at the point if it is in the
// lumen (exact nearest surface point, pseudonormal sign), else on the nearest
// surface point. Returns false (proxy unchanged) for a non-finite point or a
// failed query. Used for first placement and relocalisation.
bool place_proxy(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& lumen_vertices,
                 const SpaceBoxes& boxes, Proxy& proxy, const Vec3& point);

// Unit normal of facet f (out of the lumen).
Vec3 facet_unit_normal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices, int f);
// Pseudonormal (unit) of a feature: facet normal, edge (sum of its facets'
// unit normals), vertex (angle-weighted, Thürmer & Wüthrich 1998 / Bærentzen &
// Aanæs 2005).
Vec3 edge_pseudonormal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices, int edge);
Vec3 vertex_pseudonormal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices, int vertex);
Vec3 element_pseudonormal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices,
                          ElementKind kind, int element);

}  // namespace endo::contact
