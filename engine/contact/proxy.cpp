#include "engine/contact/proxy.h"

#include <cmath>
#include <span>

namespace endo::contact {

namespace {

size_t sz(int i) { return static_cast<size_t>(i); }

// The lumen vertices, with the facets' unit normals when the caller has them
// precomputed (SpaceBoxes::facet_normals, made by the same facet_unit_normal:
// the same bits, without a cross product and a square root per use).
struct Verts {
  Verts(const std::vector<anatomy::Vec3>& positions, const std::vector<Vec3>* normals) : p(positions), n(normals) {}
  const anatomy::Vec3& operator[](size_t i) const { return p[i]; }
  const std::vector<anatomy::Vec3>& p;
  const std::vector<Vec3>* n;  // per facet, or null
};

Verts with_normals(const anatomy::Topology& topo, const std::vector<anatomy::Vec3>& v, const SpaceBoxes& boxes) {
  const bool ok = boxes.facet_normals.size() == sz(topo.facet_count());
  return Verts(v, ok ? &boxes.facet_normals : nullptr);
}

Vec3 facet_unit_normal(const anatomy::Topology& topo, const Verts& v, int f) {
  return v.n ? (*v.n)[sz(f)] : contact::facet_unit_normal(topo, v.p, f);
}
Vec3 edge_pseudonormal(const anatomy::Topology& topo, const Verts& v, int edge);
Vec3 vertex_pseudonormal(const anatomy::Topology& topo, const Verts& v, int vertex);
Vec3 element_pseudonormal(const anatomy::Topology& topo, const Verts& v, ElementKind kind, int element);

TriangleClosest closest_on_facet(const anatomy::Topology& topo, const Verts& v, int f,
                                 const Vec3& p) {
  const anatomy::Facet& t = topo.facet_vertices[sz(f)];
  return closest_point_on_triangle(p, v[sz(t[0])], v[sz(t[1])], v[sz(t[2])]);
}

// The feature of facet f on which a closest point lies.
void feature_of(const anatomy::Topology& topo, int f, TriangleRegion region, ElementKind* kind, int* element) {
  switch (region) {
    case TriangleRegion::Interior:
      *kind = ElementKind::Facet;
      *element = f;
      return;
    case TriangleRegion::Edge0:
    case TriangleRegion::Edge1:
    case TriangleRegion::Edge2:
      *kind = ElementKind::Edge;
      *element = topo.facet_edges[sz(f)][sz(static_cast<int>(region) - static_cast<int>(TriangleRegion::Edge0))];
      return;
    case TriangleRegion::Vertex0:
    case TriangleRegion::Vertex1:
    case TriangleRegion::Vertex2:
      *kind = ElementKind::Vertex;
      *element =
          topo.facet_vertices[sz(f)][sz(static_cast<int>(region) - static_cast<int>(TriangleRegion::Vertex0))];
      return;
  }
}

// An edge whose two facets' unit normals sum to less than this (its dihedral
// within ~1e-6 rad of a complete fold: the facets lie on top of each other,
// back to back) has no usable pseudonormal: the sum's direction is set by
// rounding. carotids.stl has one (facets 662/780 of the repaired surface, a
// flap folded flat over a T-junction, |n0 + n1| ≈ 1e-7).
constexpr double kFoldNormalSum = 1e-6;

bool is_fold(const Vec3& n0, const Vec3& n1) { return (n0 + n1).norm() < kFoldNormalSum; }

// Facets f and g (neighbours) folded onto each other.
bool folded(const anatomy::Topology& topo, const Verts& v, int f, int g) {
  return is_fold(facet_unit_normal(topo, v, f), facet_unit_normal(topo, v, g));
}

// The facets of vertex `vertex`'s fan reachable from its facet f by turning
// about the vertex without crossing a folded spoke (at most `cap`; fewer when
// the fan is larger). Breadth first over spoke neighbours, in topology order.
int fan_without_folds(const anatomy::Topology& topo, const Verts& v, int vertex, int f,
                      int* out, int cap) {
  int n = 0;
  out[n++] = f;
  for (int i = 0; i < n; ++i) {
    const int q = out[i];
    const anatomy::Facet& t = topo.facet_vertices[sz(q)];
    for (int k = 0; k < 3; ++k) {
      if (t[sz(k)] != vertex && t[sz((k + 1) % 3)] != vertex) continue;  // edge k not a spoke
      const int g = topo.facet_neighbors[sz(q)][sz(k)];
      if (g < 0 || folded(topo, v, q, g)) continue;
      bool seen = false;
      for (int j = 0; j < n; ++j) seen = seen || out[j] == g;
      if (!seen && n < cap) out[n++] = g;
    }
  }
  return n;
}

struct Walk {
  bool ok = false;
  int facet = -1;
  TriangleClosest closest;
  ElementKind kind = ElementKind::Facet;
  int element = -1;
  int hops = 0;
};

// Descent over the surface from facet f towards the point nearest `h`
// (facet → edge → facet …, vertex fans): each move strictly decreases the
// squared distance by a relative 1e-12, so it terminates; cut at max_hops.
Walk walk_to_nearest(const anatomy::Topology& topo, const Verts& v, int f, const Vec3& h,
                     int max_hops) {
  constexpr double kDecrease = 1.0 - 1e-12;
  Walk w;
  TriangleClosest c = closest_on_facet(topo, v, f, h);
  double d2 = (c.point - h).squaredNorm();
  for (int hop = 0; hop <= max_hops; ++hop) {
    const int r = static_cast<int>(c.region);
    if (c.region == TriangleRegion::Interior) {
      w.ok = true;
    } else if (r <= static_cast<int>(TriangleRegion::Edge2)) {
      const int k = r - static_cast<int>(TriangleRegion::Edge0);
      const int g = topo.facet_neighbors[sz(f)][sz(k)];
      if (g >= 0 && !folded(topo, v, f, g)) {  // a folded edge is not crossed (see is_fold)
        const TriangleClosest cg = closest_on_facet(topo, v, g, h);
        const double dg2 = (cg.point - h).squaredNorm();
        if (dg2 < d2 * kDecrease) {
          f = g;
          c = cg;
          d2 = dg2;
          continue;
        }
      }
      w.ok = true;
    } else {
      const int vertex = topo.facet_vertices[sz(f)][sz(r - static_cast<int>(TriangleRegion::Vertex0))];
      int best = -1;
      double best_d2 = d2 * kDecrease;
      TriangleClosest best_c;
      constexpr int kFanCap = 64;
      int fan[kFanCap];
      const int fan_size = fan_without_folds(topo, v, vertex, f, fan, kFanCap);
      for (int i = 1; i < fan_size; ++i) {
        const int q = fan[i];
        const TriangleClosest cq = closest_on_facet(topo, v, q, h);
        const double dq2 = (cq.point - h).squaredNorm();
        if (dq2 < best_d2) {
          best = q;
          best_d2 = dq2;
          best_c = cq;
        }
      }
      if (best >= 0) {
        f = best;
        c = best_c;
        d2 = best_d2;
        continue;
      }
      w.ok = true;
    }
    w.facet = f;
    w.closest = c;
    w.hops = hop;
    feature_of(topo, f, c.region, &w.kind, &w.element);
    if (!c.point.allFinite()) w.ok = false;
    return w;
  }
  w.ok = false;
  w.hops = max_hops;
  return w;
}

bool element_valid(const anatomy::Topology& topo, const Proxy& p) {
  if (p.facet < 0 || p.facet >= topo.facet_count()) return false;
  switch (p.kind) {
    case ElementKind::Free:
      return false;
    case ElementKind::Facet:
      return p.element == p.facet;
    case ElementKind::Edge:
      return p.element >= 0 && p.element < topo.edge_count();
    case ElementKind::Vertex:
      return p.element >= 0 && p.element < topo.vertex_count;
  }
  return false;
}

void set_contact(const anatomy::Topology& topo, const Verts& v, Proxy& p, int facet,
                 const TriangleClosest& c, ElementKind kind, int element) {
  p.kind = kind;
  p.element = element;
  p.facet = facet;
  p.vertices = topo.facet_vertices[sz(facet)];
  p.weights = c.weights;
  p.ssp = c.point;
  p.ball_radius = 0.0;
  p.ball_facet = facet;
  (void)v;
}

bool leaves_into_lumen(const anatomy::Topology& topo, const Verts& v, ElementKind kind,
                       int element, const Vec3& d);

// Contact direction and penetration from the SSP, the HIP and the element
// (penetration |HIP − SSP| unless the motion leaves the SSP into the lumen).
// `known_not_leaving`: the caller has just found leaves_into_lumen false for
// this very element and motion (the test is not repeated).
void finish_contact(const anatomy::Topology& topo, const Verts& v, Proxy& p,
                    bool known_not_leaving = false) {
  const Vec3 d = p.hip - p.ssp;
  const double len = d.norm();
  if (len > 0.0 && (known_not_leaving || !leaves_into_lumen(topo, v, p.kind, p.element, d))) {
    p.normal = d / len;
    p.penetration = len;
  } else {
    p.normal = element_pseudonormal(topo, v, p.kind, p.element);
    p.penetration = 0.0;
  }
}

void go_free(Proxy& p, const Vec3& h) {
  p.kind = ElementKind::Free;
  p.element = -1;
  p.facet = -1;
  p.vertices = {-1, -1, -1};
  p.weights = {0.0, 0.0, 0.0};
  p.ssp = h;
  p.hip = h;
  p.normal = Vec3::Zero();
  p.penetration = 0.0;
}

// The facets that contain the SSP of an element: facet f, the (one or two)
// facets of an edge, the fan of a vertex. `buffer` holds the facet case.
std::span<const int> incident_facets(const anatomy::Topology& topo, ElementKind kind, int element, int* buffer) {
  switch (kind) {
    case ElementKind::Facet:
      buffer[0] = element;
      return {buffer, 1};
    case ElementKind::Edge: {
      const auto& ef = topo.edge_facets[sz(element)];
      return {ef.data(), ef[1] >= 0 ? size_t{2} : size_t{1}};
    }
    case ElementKind::Vertex:
      return topo.facets_of_vertex(element);
    case ElementKind::Free:
      break;
  }
  return {};
}

// Conservative side test, sound for any element: the motion d leaves the SSP
// into the lumen if it is on the lumen side of every incident facet's plane
// (the intersection of the half-spaces lies in the lumen's tangent cone: the
// closest point of s + d on the cone is on a facet, a spoke or the apex, and
// each of their pseudonormals is a positive combination of the facet normals).
bool into_lumen_of_all(const anatomy::Topology& topo, const Verts& v,
                       std::span<const int> facets, const Vec3& d) {
  for (int f : facets) {
    if (!(facet_unit_normal(topo, v, f).dot(d) < 0.0)) return false;
  }
  return true;
}

// Does the motion d (HIP − SSP) leave the SSP into the lumen? Judged on the
// tangent cone of the SSP's element (its facet's plane; the two half-planes
// of an edge; the infinite fan of a vertex): the closest point c of SSP + d
// on that cone and the sign of (SSP + d − c)·pseudonormal of c's feature —
// Bærentzen & Aanæs 2005 applied to the cone, which is exact for any embedded
// cone, convex, concave or saddle. The element's own pseudonormal alone
// (d·n < 0) is not: at a saddle vertex or a ridge d can be on the lumen side
// of the pseudonormal and still go straight into an incident facet. Folded
// edges (is_fold) use the conservative rule.
bool leaves_into_lumen(const anatomy::Topology& topo, const Verts& v, ElementKind kind,
                       int element, const Vec3& d) {
  if (!(d.squaredNorm() > 0.0)) return false;
  switch (kind) {
    case ElementKind::Free:
      return true;
    case ElementKind::Facet: {
      // A neighbour folded flat onto the facet (is_fold) holds the same
      // points: the SSP must leave both.
      const Vec3 n = facet_unit_normal(topo, v, element);
      if (!(n.dot(d) < 0.0)) return false;
      for (int g : topo.facet_neighbors[sz(element)]) {
        if (g < 0) continue;
        const Vec3 ng = facet_unit_normal(topo, v, g);
        if (is_fold(n, ng) && !(ng.dot(d) < 0.0)) return false;
      }
      return true;
    }
    case ElementKind::Edge: {
      const auto& ev = topo.edge_vertices[sz(element)];
      const auto& ef = topo.edge_facets[sz(element)];
      const Vec3 a = v[sz(ev[0])];
      const Vec3 e = (v[sz(ev[1])] - a).normalized();
      const Vec3 n0 = facet_unit_normal(topo, v, ef[0]);
      const Vec3 n1 = ef[1] >= 0 ? facet_unit_normal(topo, v, ef[1]) : Vec3::Zero();
      if (ef[1] >= 0 && is_fold(n0, n1)) {
        int buffer[1];
        return into_lumen_of_all(topo, v, incident_facets(topo, kind, element, buffer), d);
      }
      // The edge line: distance² |d⊥|², pseudonormal n0 + n1 (n0 on a boundary).
      const Vec3 d_perp = d - d.dot(e) * e;
      double best = d_perp.squaredNorm();
      double side = d_perp.dot(n0 + n1);
      for (int i = 0; i < (ef[1] >= 0 ? 2 : 1); ++i) {
        const int f = ef[sz(i)];
        const Vec3& n = i == 0 ? n0 : n1;
        const Vec3 w = v[sz(topo.opposite_vertex(f, element))] - a;  // into the facet's half-plane
        const double dn = d.dot(n);
        if ((d - dn * n).dot(w - w.dot(e) * e) > 0.0 && dn * dn < best) {
          best = dn * dn;
          side = dn;
        }
      }
      return side < 0.0;
    }
    case ElementKind::Vertex: {
      // d on the same side of every fan facet's plane decides at once (each
      // feature's pseudonormal is a positive combination of those normals).
      int below = 0, above = 0;
      for (int f : topo.facets_of_vertex(element)) {
        const double dn = facet_unit_normal(topo, v, f).dot(d);
        below += dn < 0.0;
        above += dn > 0.0;
      }
      const int fan_size = static_cast<int>(topo.facets_of_vertex(element).size());
      if (below == fan_size) return true;
      if (above == fan_size) return false;
      const Vec3 p = v[sz(element)];
      // The apex: distance² |d|², the angle-weighted pseudonormal.
      double best = d.squaredNorm();
      double side = d.dot(vertex_pseudonormal(topo, v, element));
      const auto spokes = topo.edges_of_vertex(element);
      const auto others = topo.neighbors_of_vertex(element);
      for (size_t i = 0; i < spokes.size(); ++i) {
        const auto& ef = topo.edge_facets[sz(spokes[i])];
        if (ef[1] >= 0 && is_fold(facet_unit_normal(topo, v, ef[0]), facet_unit_normal(topo, v, ef[1]))) {
          return into_lumen_of_all(topo, v, topo.facets_of_vertex(element), d);
        }
        const Vec3 u = (v[sz(others[i])] - p).normalized();
        const double du = d.dot(u);
        if (!(du > 0.0)) continue;  // the ray's nearest point is the apex
        const double dist2 = (d - du * u).squaredNorm();
        if (dist2 < best) {
          best = dist2;
          side = (d - du * u).dot(edge_pseudonormal(topo, v, spokes[i]));
        }
      }
      for (int f : topo.facets_of_vertex(element)) {
        // The facet's infinite sector at the vertex: spokes a, b; the
        // projection q of d is inside when q = α a + β b with α, β ≥ 0.
        const anatomy::Facet& t = topo.facet_vertices[sz(f)];
        const int k = topo.local_vertex(f, element);
        const Vec3 a = v[sz(t[sz((k + 1) % 3)])] - p;
        const Vec3 b = v[sz(t[sz((k + 2) % 3)])] - p;
        const Vec3 n = facet_unit_normal(topo, v, f);
        const double dn = d.dot(n);
        const Vec3 q = d - dn * n;
        const double ab = a.cross(b).dot(n);
        const double alpha = q.cross(b).dot(n);
        const double beta = a.cross(q).dot(n);
        if (ab > 0.0 && alpha >= 0.0 && beta >= 0.0 && dn * dn < best) {
          best = dn * dn;
          side = dn;
        }
      }
      return side < 0.0;
    }
  }
  return false;
}

Vec3 edge_pseudonormal(const anatomy::Topology& topology, const Verts& vertices, int edge) {
  const auto& ef = topology.edge_facets[sz(edge)];
  Vec3 n = facet_unit_normal(topology, vertices, ef[0]);
  if (ef[1] >= 0) n += facet_unit_normal(topology, vertices, ef[1]);
  const double len = n.norm();
  return len > 0.0 ? Vec3(n / len) : Vec3::Zero();
}

Vec3 vertex_pseudonormal(const anatomy::Topology& topology, const Verts& vertices, int vertex) {
  // Angle-weighted normal (Thürmer & Wüthrich 1998; Bærentzen & Aanæs 2005).
  Vec3 n = Vec3::Zero();
  for (int f : topology.facets_of_vertex(vertex)) {
    const anatomy::Facet& t = topology.facet_vertices[sz(f)];
    const int k = topology.local_vertex(f, vertex);
    const Vec3& p = vertices[sz(t[sz(k)])];
    const Vec3 a = vertices[sz(t[sz((k + 1) % 3)])] - p;
    const Vec3 b = vertices[sz(t[sz((k + 2) % 3)])] - p;
    const double angle = std::atan2(a.cross(b).norm(), a.dot(b));
    n += angle * facet_unit_normal(topology, vertices, f);
  }
  const double len = n.norm();
  return len > 0.0 ? Vec3(n / len) : Vec3::Zero();
}

Vec3 element_pseudonormal(const anatomy::Topology& topology, const Verts& vertices, ElementKind kind, int element) {
  switch (kind) {
    case ElementKind::Facet:
      return facet_unit_normal(topology, vertices, element);
    case ElementKind::Edge:
      return edge_pseudonormal(topology, vertices, element);
    case ElementKind::Vertex:
      return vertex_pseudonormal(topology, vertices, element);
    case ElementKind::Free:
      break;
  }
  return Vec3::Zero();
}

// The topology walk alone (the public update_proxy without boxes).
ProxyStatus walk_update(const anatomy::Topology& topology, const Verts& lumen_vertices, Proxy& proxy, const Vec3& hip,
                        const ProxyParams& params) {
  proxy.hops = 0;
  if (!hip.allFinite()) return ProxyStatus::WalkFailed;
  if (proxy.kind == ElementKind::Free) {
    // Inside the safe ball the segment SSP → HIP cannot meet the wall.
    if (proxy.ball_radius > 0.0 && (hip - proxy.ball_center).norm() < proxy.ball_radius * (1.0 - params.ball_margin)) {
      proxy.ssp = hip;
      proxy.hip = hip;
      return ProxyStatus::Free;
    }
    return ProxyStatus::NeedsBroadPhase;
  }
  if (!element_valid(topology, proxy) || !proxy.ssp.allFinite()) return ProxyStatus::WalkFailed;
  // Released before any walking: the motion leaves the SSP into the lumen.
  if (leaves_into_lumen(topology, lumen_vertices, proxy.kind, proxy.element, hip - proxy.ssp)) {
    proxy.hip = hip;
    return ProxyStatus::NeedsBroadPhase;
  }
  const Walk w = walk_to_nearest(topology, lumen_vertices, proxy.facet, hip, params.max_hops);
  proxy.hops = w.hops;
  if (!w.ok) return ProxyStatus::WalkFailed;
  set_contact(topology, lumen_vertices, proxy, w.facet, w.closest, w.kind, w.element);
  proxy.hip = hip;
  if (leaves_into_lumen(topology, lumen_vertices, proxy.kind, proxy.element, hip - proxy.ssp)) {
    return ProxyStatus::NeedsBroadPhase;
  }
  finish_contact(topology, lumen_vertices, proxy, /*known_not_leaving=*/true);
  return ProxyStatus::Contact;
}

bool place(const anatomy::Topology& topology, const Verts& lumen_vertices, const SpaceBoxes& boxes, Proxy& proxy,
           const Vec3& point) {
  if (!point.allFinite()) return false;
  const NearestFacet nf = nearest_facet(boxes, topology, lumen_vertices.p, point);
  if (!nf.ok) return false;
  ElementKind kind = ElementKind::Facet;
  int element = -1;
  feature_of(topology, nf.facet, nf.region, &kind, &element);
  const Vec3 pn = element_pseudonormal(topology, lumen_vertices, kind, element);
  if (nf.distance > 0.0 && pn.dot(point - nf.point) < 0.0) {
    go_free(proxy, point);
    proxy.ball_center = point;
    proxy.ball_radius = nf.distance;
    proxy.ball_facet = nf.facet;
    return true;
  }
  TriangleClosest c;
  c.point = nf.point;
  c.weights = nf.weights;
  c.region = nf.region;
  set_contact(topology, lumen_vertices, proxy, nf.facet, c, kind, element);
  proxy.hip = point;
  finish_contact(topology, lumen_vertices, proxy);
  return true;
}

}  // namespace

Vec3 facet_unit_normal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices, int f) {
  const anatomy::Facet& t = topology.facet_vertices[sz(f)];
  const Vec3 n = (vertices[sz(t[1])] - vertices[sz(t[0])]).cross(vertices[sz(t[2])] - vertices[sz(t[0])]);
  const double len = n.norm();
  return len > 0.0 ? Vec3(n / len) : Vec3::Zero();
}

Vec3 edge_pseudonormal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices, int edge) {
  return edge_pseudonormal(topology, Verts(vertices, nullptr), edge);
}

Vec3 vertex_pseudonormal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices, int vertex) {
  return vertex_pseudonormal(topology, Verts(vertices, nullptr), vertex);
}

Vec3 element_pseudonormal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices,
                          ElementKind kind, int element) {
  return element_pseudonormal(topology, Verts(vertices, nullptr), kind, element);
}

Proxy make_free_proxy(const Vec3& position) {
  Proxy p;
  go_free(p, position);
  return p;
}

ProxyStatus update_proxy(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& lumen_vertices,
                         Proxy& proxy, const Vec3& hip, const ProxyParams& params) {
  return walk_update(topology, Verts(lumen_vertices, nullptr), proxy, hip, params);
}

bool place_proxy(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& lumen_vertices,
                 const SpaceBoxes& boxes, Proxy& proxy, const Vec3& point) {
  return place(topology, with_normals(topology, lumen_vertices, boxes), boxes, proxy, point);
}

ProxyStatus update_proxy(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& lumen_vertices_in,
                         const SpaceBoxes& boxes, Proxy& proxy, const Vec3& hip, const ProxyParams& params) {
  const Verts lumen_vertices = with_normals(topology, lumen_vertices_in, boxes);
  proxy.casts = 0;
  if (!hip.allFinite()) {
    ++proxy.faults;
    return ProxyStatus::Fault;
  }
  int hops = 0;
  auto relocalise = [&]() {
    proxy.hops = hops;
    if (!place(topology, lumen_vertices, boxes, proxy, hip)) {
      ++proxy.faults;
      return ProxyStatus::Fault;
    }
    ++proxy.relocalisations;
    return ProxyStatus::Relocalised;
  };
  for (int phase = 0; phase < params.max_phases; ++phase) {
    const ProxyStatus s = walk_update(topology, lumen_vertices, proxy, hip, params);
    hops += proxy.hops;
    if (s == ProxyStatus::Free || s == ProxyStatus::Contact) {
      proxy.hops = hops;
      return s;
    }
    if (s == ProxyStatus::WalkFailed) return relocalise();
    // NeedsBroadPhase: move towards the HIP unless the segment enters the wall.
    // A free SSP that left its safe ball asks for its new ball (around the
    // HIP, radius d the HIP's distance to the wall) first: when that ball
    // holds the whole segment SSP → HIP, with the ball's margin and a slack of
    // 1e-9 × the surface's diagonal (more than the query's 1e-9 barycentric
    // margin reaches beyond a facet's rim), no facet comes near the segment,
    // so the segment query would find nothing and is skipped (the proxy ends
    // as the query's "no crossing" leaves it). A released SSP (on the wall, so
    // never inside such a ball) asks for it only when it goes free.
    NearestFacet nf;
    bool have_ball = false;
    if (proxy.kind == ElementKind::Free) {
      nf = nearest_facet(boxes, topology, lumen_vertices_in, hip, proxy.ball_facet);
      have_ball = true;
    }
    proxy.cast_from = proxy.ssp;
    const double slack = 1e-9 * boxes.scale;
    if (!(have_ball && nf.ok && (hip - proxy.ssp).norm() + slack < nf.distance * (1.0 - params.ball_margin))) {
      // The segment query. A released SSP's segment starts exactly on the
      // wall: the facets that contain the SSP meet its line only there, where
      // the tangent-cone test has already judged it (it leaves into the
      // lumen); every other facet is searched from t = 0.
      int buffer[1];
      const std::span<const int> own = incident_facets(topology, proxy.kind, proxy.element, buffer);
      const SegmentHit hit = first_entering_crossing(boxes, topology, lumen_vertices_in, proxy.ssp, hip, own);
      ++proxy.casts;
      if (!hit.ok) return relocalise();
      if (hit.facet >= 0) {
        // First contact: the SSP stops at the crossing, held by that facet.
        TriangleClosest c;
        c.point = hit.point;
        c.weights = hit.weights;
        c.region = TriangleRegion::Interior;
        set_contact(topology, lumen_vertices, proxy, hit.facet, c, ElementKind::Facet, hit.facet);
        proxy.hip = hip;
        continue;
      }
    }
    go_free(proxy, hip);
    if (!have_ball) nf = nearest_facet(boxes, topology, lumen_vertices_in, hip, proxy.ball_facet);
    proxy.ball_center = hip;
    proxy.ball_radius = nf.ok ? nf.distance : 0.0;
    if (nf.ok) proxy.ball_facet = nf.facet;
    proxy.hops = hops;
    return ProxyStatus::Free;
  }
  // Phase budget spent: the SSP is on the wall where the last crossing put it.
  proxy.hops = hops;
  finish_contact(topology, lumen_vertices, proxy);
  return ProxyStatus::Contact;
}

}  // namespace endo::contact
