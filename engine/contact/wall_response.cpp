#include "engine/contact/wall_response.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>


#include "engine/anatomy/springs.h"
#include "engine/contact/selected_inverse.h"
#include "engine/error.h"

namespace endo::contact {

namespace {

size_t sz(int i) { return static_cast<size_t>(i); }

}  // namespace

CondensedWall condense_wall(const anatomy::WallMesh& wall, const anatomy::Topology& lumen) {
  const char* where = "condense_wall";
  const int nv = wall.lumen_vertex_count;
  if (lumen.vertex_count != nv || lumen.facet_vertices != wall.lumen_facets) {
    throw InputError(where, "a lumen topology of " + std::to_string(lumen.vertex_count) + " vertices / " +
                                std::to_string(lumen.facet_count()) + " facets",
                     "the wall's lumen (" + std::to_string(nv) + " vertices, same facets)");
  }
  if (wall.thickness.size() != sz(nv)) {
    throw InputError(where, "wall thickness of size " + std::to_string(wall.thickness.size()),
                     "one per lumen vertex");
  }
  const anatomy::SpringNetwork net = anatomy::wall_network(wall);
  // The network's tangent at rest plus, for a pressurised wall, the
  // prestress stiffness of its lumen membrane (wall.h): both on the same
  // pattern, since every lumen edge is a tet edge.
  Eigen::SparseMatrix<double> K = anatomy::tangent_stiffness(net, net.rest_positions);
  if (!wall.membrane_tension.empty() || wall.transmural_pressure > 0.0) K += anatomy::wall_prestress_stiffness(wall);
  // Every block needed couples a node with itself or with a spring neighbour
  // (a lumen edge is a tet edge), so it lies on K's pattern: the selected
  // inverse gives them exactly, without a solve per vertex.
  SelectedInverseOptions options;
  options.block_size = 3;  // order the node graph
  const Eigen::SparseMatrix<double> Z = [&] {
    try {
      return selected_inverse(K, options, nullptr, where);
    } catch (const InputError& e) {
      throw InputError(where, "a linearised wall network (3 rows per node) that is " + e.found(),
                       "a positive definite network (tethers on, no free parts)");
    }
  }();
  CondensedWall out;
  out.lumen_vertex_count = nv;
  out.vertex_compliance.assign(sz(nv), Mat3::Zero());
  out.edge_compliance.assign(sz(lumen.edge_count()), Mat3::Zero());
  out.thickness = wall.thickness;
  // 3×3 block (row node r, column node c) of Z; Z's columns are sorted.
  auto z_block = [&Z](int r, int c) {
    Mat3 b;
    for (int a = 0; a < 3; ++a) {
      const int col = 3 * c + a;
      const int* begin = Z.innerIndexPtr() + Z.outerIndexPtr()[col];
      const int* end = Z.innerIndexPtr() + Z.outerIndexPtr()[col + 1];
      const int* at = std::lower_bound(begin, end, 3 * r);
      if (end - at < 3 || at[0] != 3 * r || at[1] != 3 * r + 1 || at[2] != 3 * r + 2) {
        throw std::logic_error("condense_wall: block (" + std::to_string(r) + ", " + std::to_string(c) +
                               ") not on the stiffness pattern");
      }
      const double* v = Z.valuePtr() + (at - Z.innerIndexPtr());
      b.col(a) = Vec3(v[0], v[1], v[2]);
    }
    return b;
  };
  for (int j = 0; j < nv; ++j) out.vertex_compliance[sz(j)] = z_block(j, j);
  for (int e = 0; e < lumen.edge_count(); ++e) {
    const auto& ab = lumen.edge_vertices[sz(e)];
    out.edge_compliance[sz(e)] = z_block(ab[0], ab[1]);  // displacement of a per unit force at b
  }
  // Scalar compliances along the vertex normals.
  const std::vector<anatomy::Vec3> lumen_nodes(wall.nodes.begin(), wall.nodes.begin() + nv);
  out.vertex_position = lumen_nodes;
  out.vertex_normal.resize(sz(nv));
  out.vertex_normal_compliance.resize(sz(nv));
  for (int i = 0; i < nv; ++i) {
    out.vertex_normal[sz(i)] = vertex_pseudonormal(lumen, lumen_nodes, i);
    const Vec3& n = out.vertex_normal[sz(i)];
    out.vertex_normal_compliance[sz(i)] = n.dot(out.vertex_compliance[sz(i)] * n);
  }
  out.edge_normal_compliance.resize(sz(lumen.edge_count()));
  for (int e = 0; e < lumen.edge_count(); ++e) {
    const auto& ab = lumen.edge_vertices[sz(e)];
    out.edge_normal_compliance[sz(e)] =
        out.vertex_normal[sz(ab[0])].dot(out.edge_compliance[sz(e)] * out.vertex_normal[sz(ab[1])]);
  }
  return out;
}

namespace {

// The lumen edge of facet f joining its local vertices i ≠ j (Topology: edge
// k joins local vertex k and k + 1, so {0,1} → 0, {1,2} → 1, {2,0} → 2).
int local_edge_of(const anatomy::Topology& lumen, int f, int i, int j) {
  const int lo = std::min(i, j), hi = std::max(i, j);
  return lumen.facet_edges[sz(f)][sz(hi - lo == 2 ? 2 : lo)];
}

// C_ij: displacement of lumen vertex t[li] per unit force at lumen vertex
// t[lj], for the local vertices li, lj of facet f (t its vertices).
Mat3 block(const CondensedWall& wall, const anatomy::Topology& lumen, int f, int li, int lj) {
  const anatomy::Facet& t = lumen.facet_vertices[sz(f)];
  const int i = t[sz(li)], j = t[sz(lj)];
  if (li == lj) return wall.vertex_compliance[sz(i)];
  const Mat3& c = wall.edge_compliance[sz(local_edge_of(lumen, f, li, lj))];  // displacement of min per force at max
  return i < j ? c : Mat3(c.transpose());
}

// a_ij for the local vertices i, j of facet f, all nine at once (symmetric:
// a_ab = ν_aᵀ C_ab ν_b = ν_bᵀ C_ba ν_a).
struct FacetNormalBlocks {
  double a[3][3];
};
FacetNormalBlocks facet_normal_blocks(const CondensedWall& wall, const anatomy::Topology& lumen, int f) {
  const anatomy::Facet& t = lumen.facet_vertices[sz(f)];
  const auto& fe = lumen.facet_edges[sz(f)];
  FacetNormalBlocks b;
  for (int i = 0; i < 3; ++i) b.a[i][i] = wall.vertex_normal_compliance[sz(t[sz(i)])];
  b.a[0][1] = b.a[1][0] = wall.edge_normal_compliance[sz(fe[0])];
  b.a[1][2] = b.a[2][1] = wall.edge_normal_compliance[sz(fe[1])];
  b.a[2][0] = b.a[0][2] = wall.edge_normal_compliance[sz(fe[2])];
  return b;
}

// c(w) = Σ_ij w_i w_j a_ij, terms with a zero weight left out.
double compliance_of(const FacetNormalBlocks& b, const std::array<double, 3>& w) {
  double c = 0.0;
  for (int i = 0; i < 3; ++i) {
    if (w[sz(i)] == 0.0) continue;
    for (int j = 0; j < 3; ++j) {
      if (w[sz(j)] == 0.0) continue;
      c += w[sz(i)] * w[sz(j)] * b.a[i][j];
    }
  }
  return c;
}

}  // namespace

double contact_compliance(const CondensedWall& wall, const anatomy::Topology& lumen, int facet,
                          const std::array<double, 3>& weights) {
  return compliance_of(facet_normal_blocks(wall, lumen, facet), weights);
}

double wall_energy(double k_w, double thickness, const WallLaw& law, double delta) {
  if (!(law.beta > 1e-12) || !(thickness > 0.0)) return 0.5 * k_w * delta * delta;
  const double tau = thickness / law.beta;
  return k_w * (tau * tau * std::expm1(delta / tau) - tau * delta);
}

double wall_reaction(double k_w, double thickness, const WallLaw& law, double delta) {
  // Fung-type exponential stiffening (see header); expm1 keeps β → 0 exact.
  if (!(law.beta > 1e-12) || !(thickness > 0.0)) return k_w * delta;
  return k_w * (thickness / law.beta) * std::expm1(law.beta * delta / thickness);
}

BisectionResult bisect_contact(double k_c, double penetration, double k_w, double thickness, const WallLaw& law,
                               const BisectionParams& params) {
  BisectionResult r;
  if (!(penetration > 0.0) || !std::isfinite(penetration) || !(k_c > 0.0) || !std::isfinite(k_c) ||
      !(k_w > 0.0) || !std::isfinite(k_w)) {
    r.converged = penetration == 0.0;
    return r;
  }
  // g(δ) = k_c (p − δ) − f_w(δ) is strictly decreasing, g(0) > 0 ≥ g(p).
  // The halving is written without a branch on the sign of g (which is
  // unpredictable: it would cost a mispredicted jump per halving), and with
  // the law chosen once outside the loop; the arithmetic is wall_reaction's.
  double lo = 0.0;
  double hi = penetration;
  int it = 0;
  const bool linear = !(law.beta > 1e-12) || !(thickness > 0.0);
  const double kw_tau = linear ? 0.0 : k_w * (thickness / law.beta);
  while (it < params.max_iterations) {
    ++it;
    const double mid = 0.5 * (lo + hi);
    const double fw = linear ? k_w * mid : kw_tau * std::expm1(law.beta * mid / thickness);
    // g = k_c (p − mid) − f_w(mid) > 0, compared without forming the
    // difference (for IEEE doubles a − b > 0 exactly when a > b).
    const bool below = k_c * (penetration - mid) > fw;
    lo = below ? mid : lo;
    hi = below ? hi : mid;
    if (hi - lo <= params.relative_tolerance * hi) {
      r.converged = true;
      break;
    }
  }
  r.iterations = it;
  r.delta = 0.5 * (lo + hi);
  // The wall side keeps full relative precision when δ* → p (k_w ≪ k_c).
  r.force = wall_reaction(k_w, thickness, law, r.delta);
  return r;
}

Vec3 contact_response(const CondensedWall& wall, const anatomy::Topology& lumen, const Proxy& proxy, double k_c,
                      const WallLaw& law, const BisectionParams& params, WallContact& out,
                      const std::vector<anatomy::Vec3>* surface) {
  out = WallContact{};
  const std::vector<Vec3>& X = surface ? *surface : wall.vertex_position;  // the proxy's surface
  if (X.size() != wall.vertex_position.size()) return Vec3::Zero();
  if (proxy.kind == ElementKind::Free || proxy.facet < 0 || !(proxy.penetration > 0.0)) return Vec3::Zero();
  const Vec3& n = proxy.normal;
  const int f = proxy.facet;
  const std::array<double, 3>& w = proxy.weights;
  const FacetNormalBlocks a = facet_normal_blocks(wall, lumen, f);
  const double c = compliance_of(a, w);
  if (!(c > 0.0) || !std::isfinite(c)) return Vec3::Zero();
  const double k_w = 1.0 / c;
  const anatomy::Facet& t = lumen.facet_vertices[sz(f)];
  double thickness = 0.0;
  for (int i = 0; i < 3; ++i) thickness += w[sz(i)] * wall.thickness[sz(t[sz(i)])];
  const BisectionResult r = bisect_contact(k_c, proxy.penetration, k_w, thickness, law, params);
  Vec3 force = -r.force * n;
  // Tangential part of −∇_h E (see header): only where the SSP can slide.
  if (proxy.kind == ElementKind::Facet || proxy.kind == ElementKind::Edge) {
    const Vec3& A = X[sz(t[0])];
    const Vec3& B = X[sz(t[1])];
    const Vec3& C = X[sz(t[2])];
    Vec3 nf = (B - A).cross(C - A);
    const double area2 = nf.norm();
    if (area2 > 0.0) {
      nf /= area2;
      // Gradients of the barycentric coordinates in the facet plane.
      const std::array<Vec3, 3> grad{nf.cross(C - B) / area2, nf.cross(A - C) / area2, nf.cross(B - A) / area2};
      Vec3 grad_c = Vec3::Zero();
      Vec3 grad_t = Vec3::Zero();
      for (int i = 0; i < 3; ++i) {
        double dc = 0.0;
        for (int j = 0; j < 3; ++j) dc += 2.0 * a.a[i][j] * w[sz(j)];
        grad_c += dc * grad[sz(i)];
        grad_t += wall.thickness[sz(t[sz(i)])] * grad[sz(i)];
      }
      const Vec3 grad_k = -grad_c / (c * c);
      const double W = wall_energy(k_w, thickness, law, r.delta);
      double dW_dt = 0.0;
      if (law.beta > 1e-12 && thickness > 0.0) {
        const double tau = thickness / law.beta;
        const double x = r.delta / tau;
        dW_dt = (k_w / law.beta) * (2.0 * tau * std::expm1(x) - r.delta * (std::exp(x) + 1.0));
      }
      Vec3 g = (W / k_w) * grad_k + dW_dt * grad_t;
      if (proxy.kind == ElementKind::Edge) {
        const auto& ev = lumen.edge_vertices[sz(proxy.element)];
        const Vec3 e = (X[sz(ev[1])] - X[sz(ev[0])]).normalized();
        g = g.dot(e) * e;
      }
      force -= g;
    }
  }
  if (!force.allFinite()) return Vec3::Zero();
  out.facet = f;
  out.vertices = t;
  out.weights = w;
  out.normal = n;
  out.delta = r.delta;
  out.wall_stiffness = k_w;
  out.force = force;
  out.iterations = r.iterations;
  out.converged = r.converged;
  const double scale = r.delta / c;
  for (int i = 0; i < 3; ++i) {
    Vec3 u = Vec3::Zero();
    for (int j = 0; j < 3; ++j) {
      if (w[sz(j)] == 0.0) continue;
      u += w[sz(j)] * (block(wall, lumen, f, i, j) * wall.vertex_normal[sz(t[sz(j)])]);
    }
    out.displacement[sz(i)] = scale * u;
  }
  out.point = Vec3::Zero();
  for (int i = 0; i < 3; ++i) out.point += w[sz(i)] * (wall.vertex_position[sz(t[sz(i)])] + out.displacement[sz(i)]);
  return force;
}

Mat3 contact_curvature_stiffness(const anatomy::Topology& lumen, const std::vector<anatomy::Vec3>& surface,
                                 const Proxy& p, const Vec3& f) {
  if ((p.kind != ElementKind::Vertex && p.kind != ElementKind::Edge) || !(p.penetration > 0.0)) return Mat3::Zero();
  const Vec3& n = p.normal;
  const double secant = std::max(0.0, -f.dot(n)) / p.penetration;  // F/p
  Mat3 P = Mat3::Identity() - n * n.transpose();
  if (p.kind == ElementKind::Edge) {
    const auto& ev = lumen.edge_vertices[sz(p.element)];
    Vec3 t = surface[sz(ev[1])] - surface[sz(ev[0])];
    t -= t.dot(n) * n;
    const double tl = t.norm();
    if (tl > 0.0) {
      t /= tl;
      P -= t * t.transpose();
    }
  }
  return secant * P;
}

Mat3 contact_stiffness(const CondensedWall& wall, const anatomy::Topology& lumen, const Proxy& p,
                       const WallContact& out, const Vec3& f, double k_c, const WallLaw& law,
                       const std::vector<anatomy::Vec3>& surface) {
  // Wall tangent stiffness at δ*: f_w(δ) = k_w (t/β)(exp(βδ/t) − 1) (see the
  // header, Fung 1967) ⇒ f_w'(δ) = k_w exp(βδ/t); β = 0: k_w.
  double kt = out.wall_stiffness;
  const double beta = law.beta;
  if (beta > 0.0) {
    double t = 0.0;
    for (int i = 0; i < 3; ++i)
      if (p.vertices[sz(i)] >= 0) t += p.weights[sz(i)] * wall.thickness[sz(p.vertices[sz(i)])];
    if (t > 0.0) kt *= std::exp(beta * out.delta / t);
  }
  const double keff = (kt > 0.0 && std::isfinite(kt)) ? k_c * kt / (k_c + kt) : k_c;  // springs in series
  const Vec3& n = p.normal;  // into the wall
  return keff * n * n.transpose() + contact_curvature_stiffness(lumen, surface, p, f);
}

}  // namespace endo::contact
