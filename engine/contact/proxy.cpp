#include "engine/contact/proxy.h"

#include <cmath>

namespace endo::contact {

namespace {

size_t sz(int i) { return static_cast<size_t>(i); }

TriangleClosest closest_on_facet(const anatomy::Topology& topo, const std::vector<anatomy::Vec3>& v, int f,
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
Walk walk_to_nearest(const anatomy::Topology& topo, const std::vector<anatomy::Vec3>& v, int f, const Vec3& h,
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
      if (g >= 0) {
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
      for (int q : topo.facets_of_vertex(vertex)) {
        if (q == f) continue;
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

void set_contact(const anatomy::Topology& topo, const std::vector<anatomy::Vec3>& v, Proxy& p, int facet,
                 const TriangleClosest& c, ElementKind kind, int element) {
  p.kind = kind;
  p.element = element;
  p.facet = facet;
  p.vertices = topo.facet_vertices[sz(facet)];
  p.weights = c.weights;
  p.ssp = c.point;
  p.ball_radius = 0.0;
  (void)v;
}

// Contact direction and penetration from the SSP, the HIP and the element.
void finish_contact(const anatomy::Topology& topo, const std::vector<anatomy::Vec3>& v, Proxy& p) {
  const Vec3 pn = element_pseudonormal(topo, v, p.kind, p.element);
  const Vec3 d = p.hip - p.ssp;
  const double len = d.norm();
  if (len > 0.0 && pn.dot(d) >= 0.0) {
    p.normal = d / len;
    p.penetration = len;
  } else {
    p.normal = pn;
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

}  // namespace

Vec3 facet_unit_normal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices, int f) {
  const anatomy::Facet& t = topology.facet_vertices[sz(f)];
  const Vec3 n = (vertices[sz(t[1])] - vertices[sz(t[0])]).cross(vertices[sz(t[2])] - vertices[sz(t[0])]);
  const double len = n.norm();
  return len > 0.0 ? Vec3(n / len) : Vec3::Zero();
}

Vec3 edge_pseudonormal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices, int edge) {
  const auto& ef = topology.edge_facets[sz(edge)];
  Vec3 n = facet_unit_normal(topology, vertices, ef[0]);
  if (ef[1] >= 0) n += facet_unit_normal(topology, vertices, ef[1]);
  const double len = n.norm();
  return len > 0.0 ? Vec3(n / len) : Vec3::Zero();
}

Vec3 vertex_pseudonormal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices, int vertex) {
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

Vec3 element_pseudonormal(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& vertices,
                          ElementKind kind, int element) {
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

Proxy make_free_proxy(const Vec3& position) {
  Proxy p;
  go_free(p, position);
  return p;
}

ProxyStatus update_proxy(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& lumen_vertices,
                         Proxy& proxy, const Vec3& hip, const ProxyParams& params) {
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
  // Released before any walking: the HIP is on the lumen side of the element.
  const Vec3 pn = element_pseudonormal(topology, lumen_vertices, proxy.kind, proxy.element);
  if (pn.dot(hip - proxy.ssp) < 0.0) {
    proxy.hip = hip;
    return ProxyStatus::NeedsBroadPhase;
  }
  const Walk w = walk_to_nearest(topology, lumen_vertices, proxy.facet, hip, params.max_hops);
  proxy.hops = w.hops;
  if (!w.ok) return ProxyStatus::WalkFailed;
  set_contact(topology, lumen_vertices, proxy, w.facet, w.closest, w.kind, w.element);
  proxy.hip = hip;
  const Vec3 pn2 = element_pseudonormal(topology, lumen_vertices, proxy.kind, proxy.element);
  if (pn2.dot(hip - proxy.ssp) < 0.0) return ProxyStatus::NeedsBroadPhase;
  finish_contact(topology, lumen_vertices, proxy);
  return ProxyStatus::Contact;
}

bool place_proxy(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& lumen_vertices,
                 const SpaceBoxes& boxes, Proxy& proxy, const Vec3& point) {
  if (!point.allFinite()) return false;
  const NearestFacet nf = nearest_facet(boxes, topology, lumen_vertices, point);
  if (!nf.ok) return false;
  ElementKind kind = ElementKind::Facet;
  int element = -1;
  feature_of(topology, nf.facet, nf.region, &kind, &element);
  const Vec3 pn = element_pseudonormal(topology, lumen_vertices, kind, element);
  if (nf.distance > 0.0 && pn.dot(point - nf.point) < 0.0) {
    go_free(proxy, point);
    proxy.ball_center = point;
    proxy.ball_radius = nf.distance;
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

ProxyStatus update_proxy(const anatomy::Topology& topology, const std::vector<anatomy::Vec3>& lumen_vertices,
                         const SpaceBoxes& boxes, Proxy& proxy, const Vec3& hip, const ProxyParams& params) {
  proxy.casts = 0;
  if (!hip.allFinite()) {
    ++proxy.faults;
    return ProxyStatus::Fault;
  }
  int hops = 0;
  const double offset = params.release_offset * boxes.scale;
  auto relocalise = [&]() {
    proxy.hops = hops;
    if (!place_proxy(topology, lumen_vertices, boxes, proxy, hip)) {
      ++proxy.faults;
      return ProxyStatus::Fault;
    }
    ++proxy.relocalisations;
    return ProxyStatus::Relocalised;
  };
  for (int phase = 0; phase < params.max_phases; ++phase) {
    const ProxyStatus s = update_proxy(topology, lumen_vertices, proxy, hip, params);
    hops += proxy.hops;
    if (s == ProxyStatus::Free || s == ProxyStatus::Contact) {
      proxy.hops = hops;
      return s;
    }
    if (s == ProxyStatus::WalkFailed) return relocalise();
    // NeedsBroadPhase: move towards the HIP unless the segment enters the wall.
    Vec3 start = proxy.ssp;
    if (proxy.kind != ElementKind::Free) {
      start -= offset * element_pseudonormal(topology, lumen_vertices, proxy.kind, proxy.element);
    }
    const SegmentHit hit = first_entering_crossing(boxes, topology, lumen_vertices, start, hip);
    ++proxy.casts;
    if (!hit.ok) return relocalise();
    if (hit.facet < 0) {
      go_free(proxy, hip);
      const NearestFacet nf = nearest_facet(boxes, topology, lumen_vertices, hip);
      proxy.ball_center = hip;
      proxy.ball_radius = nf.ok ? nf.distance : 0.0;
      proxy.hops = hops;
      return ProxyStatus::Free;
    }
    // First contact: the SSP stops at the crossing, held by that facet.
    TriangleClosest c;
    c.point = hit.point;
    c.weights = hit.weights;
    c.region = TriangleRegion::Interior;
    set_contact(topology, lumen_vertices, proxy, hit.facet, c, ElementKind::Facet, hit.facet);
    proxy.hip = hip;
  }
  // Phase budget spent: the SSP is on the wall where the last crossing put it.
  proxy.hops = hops;
  finish_contact(topology, lumen_vertices, proxy);
  return ProxyStatus::Contact;
}

}  // namespace endo::contact
