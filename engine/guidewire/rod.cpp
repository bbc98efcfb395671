// Discrete elastic rod + implicit Euler (see rod.h for the formulation and sources).
#include "engine/guidewire/rod.h"

#include <cholmod.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "engine/error.h"

namespace endo::guidewire {

namespace {

constexpr int kBand = 10;  // half bandwidth: a bending element spans dofs 4(i−1) … 4(i+1)+2
constexpr double kTwoPi = 6.283185307179586476925286766559;
constexpr double kMaxElasticStrain = 0.01;  // ε_y of the plausible motion (rod.h, rod_step)

// Speed (issue 3 benchmark): the element kernels, the frame update and the substep are
// marked [[gnu::flatten]] because g++ 12 -O2 leaves many of the small fixed-size Eigen
// kernels they use out of line (measured: ≈ 18 % of the step was call overhead). The
// bending/twist element's derivatives are regrouped into few products (bend_twist_element:
// the Gauss–Newton part as J_kᵀ M J_l with M = Σ c_j (I − t_j t_jᵀ), every twist term but
// one as sym(κb_g, ·)), and each 3 × 3 block of its Hessian is written once, entry by
// entry (g++ -O2 leaves Eigen's 3 × 3 outer-product loops rolled); terms that vanish
// identically at the anchored frame are not computed. Each stretch element rides with a
// bending element, so every 11-dof block is scattered once, from its 3 × 3 blocks straight
// into A's value array (emit_local_hessian: no 11 × 11 array in between), each entry's
// first contribution stored rather than added to a zeroed band. One pass over the free
// columns forms H·v and scales H into A. The system is assembled over the profile of the
// element blocks, and only its part beyond the sheath-held dof prefix is computed and
// factorised (substep); the solve takes one right-hand-side column.

using Vec11 = Eigen::Matrix<double, 11, 1>;

// Parallel transport of v by the rotation taking unit a to unit b about a × b
// (Bergou et al. 2008 §4.2). Identity for a = b; left unchanged for a = −b (undefined).
Vec3 parallel_transport(const Vec3& a, const Vec3& b, const Vec3& v) {
  const Vec3 w = a.cross(b);
  const double c = a.dot(b);
  if (1.0 + c < 1e-14) return v;
  return c * v + w.cross(v) + (w.dot(v) / (1.0 + c)) * w;
}

// Symmetric M += s a aᵀ (6 distinct entries); sym_mirror copies the upper triangle down.
inline void sym1_add(Mat3& M, double sc, const Vec3& a) {
  const Vec3 b = sc * a;
  const double m00 = b(0) * a(0), m01 = b(0) * a(1), m02 = b(0) * a(2);
  const double m11 = b(1) * a(1), m12 = b(1) * a(2), m22 = b(2) * a(2);
  M(0, 0) += m00;
  M(1, 1) += m11;
  M(2, 2) += m22;
  M(0, 1) += m01;
  M(1, 0) += m01;
  M(0, 2) += m02;
  M(2, 0) += m02;
  M(1, 2) += m12;
  M(2, 1) += m12;
}
inline void sym_mirror(Mat3& M) {
  M(1, 0) = M(0, 1);
  M(2, 0) = M(0, 2);
  M(2, 1) = M(1, 2);
}

}  // namespace

// ---------------------------------------------------------------------------------
// Workspace: CHOLMOD objects and scratch, allocated once per session.
struct RodWorkspace {
  cholmod_common cc{};
  bool started = false;
  cholmod_sparse* A = nullptr;   // system matrix, upper band (stype = 1), fixed pattern
  cholmod_factor* L = nullptr;   // symbolic analysis once, numeric factor every step
  cholmod_dense* B = nullptr;    // right-hand side
  cholmod_dense* X = nullptr;    // solution (reused by cholmod_solve2)
  cholmod_dense* Y = nullptr;    // cholmod_solve2 workspace
  cholmod_dense* E = nullptr;    // cholmod_solve2 workspace
  int n = 0;
  std::vector<int> col_first_row;  // first stored row of column c (profile of the element blocks)
  std::vector<int> col_offset;     // Ap[c] − col_first_row[c]: entry (r, c) of the band is at col_offset[c] + r
  std::vector<double> Hv, grad, qdot, mdiag;
  std::vector<double> dv_fixed;    // known Δv of the prescribed (sheath) dofs
  std::vector<Vec3> e, t, m1, m2;  // per edge
  std::vector<double> len;
  // backup of the physical state for the substep fallback
  std::vector<Vec3> bx, bv, bd1, bt;
  std::vector<double> btheta, bomega, bref, brelease;
  double btime = 0.0;
  RodInput binput;

  ~RodWorkspace() {
    if (!started) return;
    if (A) cholmod_free_sparse(&A, &cc);
    if (L) cholmod_free_factor(&L, &cc);
    if (B) cholmod_free_dense(&B, &cc);
    if (X) cholmod_free_dense(&X, &cc);
    if (Y) cholmod_free_dense(&Y, &cc);
    if (E) cholmod_free_dense(&E, &cc);
    cholmod_finish(&cc);
  }
  int index(int r, int c) const {  // col_first_row[c] ≤ r ≤ c
    return col_offset[static_cast<size_t>(c)] + r;
  }
};

namespace {
// x = A⁻¹ b with the current factor (see make_rod_state for the Y workspace shape).
bool solve(RodWorkspace& w) {
  if (w.Y && w.Y->ncol == static_cast<size_t>(w.n) && w.Y->nzmax >= 4 * w.Y->ncol) {
    w.Y->nrow = 4;
    w.Y->d = 4;
  }
  return cholmod_solve2(CHOLMOD_A, w.L, w.B, nullptr, &w.X, nullptr, &w.Y, &w.E, &w.cc) != 0;
}
}  // namespace

void ContactSet::resize(int n_nodes) {
  force.assign(static_cast<size_t>(std::max(n_nodes, 0)), Vec3::Zero());
  stiffness.assign(static_cast<size_t>(std::max(n_nodes, 0)), Mat3::Zero());
  normal.assign(static_cast<size_t>(std::max(n_nodes, 0)), Vec3::Zero());
}
void ContactSet::clear() {
  std::fill(force.begin(), force.end(), Vec3::Zero());
  std::fill(stiffness.begin(), stiffness.end(), Mat3::Zero());
  std::fill(normal.begin(), normal.end(), Vec3::Zero());
  std::fill(normal_load.begin(), normal_load.end(), 0.0);
}

RodState::RodState() = default;
RodState::~RodState() = default;
RodState::RodState(RodState&&) noexcept = default;
RodState& RodState::operator=(RodState&&) noexcept = default;
RodState& RodState::operator=(const RodState& o) {
  if (this == &o) return *this;
  x = o.x;  // same sizes: std::vector reuses its storage
  v = o.v;
  theta = o.theta;
  omega = o.omega;
  d1 = o.d1;
  tangent = o.tangent;
  ref_twist = o.ref_twist;
  kappa_release = o.kappa_release;
  input = o.input;
  time = o.time;
  counters = o.counters;
  return *this;
}

// ---------------------------------------------------------------------------------
// Model checks and helpers.

void check_rod_model(const RodModel& m, const char* where) {
  const std::string w(where);
  auto bad = [&](const std::string& field, const std::string& found, const std::string& expected) {
    throw InputError(w + ": field '" + field + "'", found, expected);
  };
  if (m.n_nodes < 3) bad("n_nodes", std::to_string(m.n_nodes), "at least 3 nodes");
  const size_t N = static_cast<size_t>(m.n_nodes), Ne = N - 1;
  if (!(m.dt > 0.0) || !std::isfinite(m.dt)) bad("dt", std::to_string(m.dt), "a positive time step");
  auto sized = [&](const char* f, size_t got, size_t want) {
    if (got != want) bad(f, "size " + std::to_string(got), "size " + std::to_string(want));
  };
  sized("arclength", m.arclength.size(), N);
  sized("rest_length", m.rest_length.size(), Ne);
  sized("EA", m.EA.size(), Ne);
  sized("EI", m.EI.size(), Ne);
  sized("GJ", m.GJ.size(), Ne);
  sized("radius", m.radius.size(), Ne);
  sized("kappa_bar", m.kappa_bar.size(), N);
  sized("mass", m.mass.size(), N);
  sized("inertia", m.inertia.size(), Ne);
  auto positive = [&](const char* f, const std::vector<double>& a) {
    for (size_t k = 0; k < a.size(); ++k)
      if (!(a[k] > 0.0) || !std::isfinite(a[k]))
        bad(std::string(f) + "[" + std::to_string(k) + "]", std::to_string(a[k]), "a positive finite value");
  };
  positive("rest_length", m.rest_length);
  positive("EA", m.EA);
  positive("EI", m.EI);
  positive("GJ", m.GJ);
  positive("radius", m.radius);
  positive("mass", m.mass);
  positive("inertia", m.inertia);
  for (size_t k = 0; k < N; ++k)
    if (!m.kappa_bar[k].allFinite()) bad("kappa_bar[" + std::to_string(k) + "]", "NaN/inf", "finite values");
  for (size_t k = 0; k + 1 < N; ++k)
    if (std::abs(m.arclength[k + 1] - m.arclength[k] - m.rest_length[k]) > 1e-9 * m.length())
      bad("arclength", "inconsistent with rest_length at node " + std::to_string(k + 1),
          "arclength[k+1] − arclength[k] = rest_length[k]");
  for (double a : {m.alpha, m.beta, m.torsional_drag, m.friction_mu})
    if (!(a >= 0.0) || !std::isfinite(a)) bad("damping/friction", std::to_string(a), "non-negative finite values");
  if (!(m.friction_velocity > 0.0)) bad("friction_velocity", std::to_string(m.friction_velocity), "> 0");
  if (!m.entry_point.allFinite()) bad("entry_point", "NaN/inf", "a finite point");
  if (!m.entry_direction.allFinite() || std::abs(m.entry_direction.norm() - 1.0) > 1e-9)
    bad("entry_direction", "norm " + std::to_string(m.entry_direction.norm()), "a unit vector");
  if (!m.frame_up.allFinite() || std::abs(m.frame_up.norm() - 1.0) > 1e-9 ||
      std::abs(m.frame_up.dot(m.entry_direction)) > 1e-9)
    bad("frame_up", "not a unit vector ⊥ entry_direction", "a unit vector orthogonal to entry_direction");
  if (m.max_substep_halvings < 0 || m.max_substep_halvings > 12)
    bad("max_substep_halvings", std::to_string(m.max_substep_halvings), "0 … 12");
}

double clamp_insertion(const RodModel& m, double d) {
  const double dmax = m.length() - m.arclength[1];
  if (!(d >= 0.0)) return 0.0;  // also NaN → 0
  return std::min(d, dmax);
}

int sheath_held_nodes(const RodModel& m, double insertion_m) {
  const double cut = m.length() - clamp_insertion(m, insertion_m) + 1e-12 * m.length();
  int k = 0;
  while (k < m.n_nodes && m.arclength[static_cast<size_t>(k)] <= cut) ++k;
  return k;
}

void update_rest_curvature_release(const RodModel& m, RodState& s, double insertion_m) {
  // Fraction of node i's Voronoi region [s_i − |ē_{i−1}|/2, s_i + |ē_i|/2] that is out of
  // the sheath: a pre-shaped tip regains its curvature continuously as it is pushed out.
  const double cut = m.length() - clamp_insertion(m, insertion_m);
  for (int i = 1; i + 1 < m.n_nodes; ++i) {
    const size_t ii = static_cast<size_t>(i);
    const double lo = m.arclength[ii] - 0.5 * m.rest_length[ii - 1];
    const double hi = m.arclength[ii] + 0.5 * m.rest_length[ii];
    s.kappa_release[ii] = std::clamp((hi - cut) / (hi - lo), 0.0, 1.0);
  }
}

void material_frame(const RodState& s, int edge, Vec3& m1, Vec3& m2) {
  const size_t e = static_cast<size_t>(edge);
  const Vec3 d2 = s.tangent[e].cross(s.d1[e]);
  const double c = std::cos(s.theta[e]), sn = std::sin(s.theta[e]);
  m1 = c * s.d1[e] + sn * d2;
  m2 = -sn * s.d1[e] + c * d2;
}

// ---------------------------------------------------------------------------------
// Elements. Every element writes a local gradient and Hessian over a contiguous block
// of dofs starting at `base` (size 11 for bending/twist, 7 for stretch).

namespace {

struct EdgeGeom {
  const std::vector<Vec3>* e;
  const std::vector<Vec3>* t;
  const std::vector<Vec3>* m1;
  const std::vector<Vec3>* m2;
  const std::vector<double>* len;
};

// Edge vectors and lengths of every edge; tangents and material frames from edge
// `first_frame` on (the elements the step skips never read the others).
[[gnu::flatten]] void compute_edges(const RodState& s, std::vector<Vec3>& e, std::vector<Vec3>& t, std::vector<Vec3>& m1,
                   std::vector<Vec3>& m2, std::vector<double>& len, size_t first_frame = 0) {
  const size_t Ne = s.theta.size();
  for (size_t k = 0; k < Ne; ++k) {
    e[k] = s.x[k + 1] - s.x[k];
    len[k] = e[k].norm();
  }
  for (size_t k = first_frame; k < Ne; ++k) {
    t[k] = (1.0 / len[k]) * e[k];  // as update_frames computes the tangents
    // frames belong to s.tangent (== t after rod_update_frames)
    const Vec3 d2 = s.tangent[k].cross(s.d1[k]);
    const double c = std::cos(s.theta[k]), sn = std::sin(s.theta[k]);
    m1[k] = c * s.d1[k] + sn * d2;
    m2[k] = -sn * s.d1[k] + c * d2;
  }
}

// Stretch of edge k (VERIFICATION A): E = ½ EA (|e|/|ē| − 1)² |ē|.
// ∂E/∂e = EA ε t; ∂²E/∂e² = (EA/|ē|) t tᵀ + (EA ε/|e|)(I − t tᵀ), ε = |e|/|ē| − 1.
// Its gradient is added into the local block of a bending element at offset `off` (0: edge
// i−1 of the element at node i, whose dofs x_{i−1}, θ_{i−1}, x_i are local 0–6; 4: edge i,
// local 4–10); its Hessian He = ∂²E/∂e² is returned (LocalHess adds it to the blocks).
[[gnu::flatten]] double add_stretch_element(const RodModel& m, const EdgeGeom& g, int k, bool hess, Vec11& G,
                                            Mat3& He, int off) {
  const size_t kk = static_cast<size_t>(k);
  const double lb = m.rest_length[kk], l = (*g.len)[kk], EA = m.EA[kk];
  const Vec3& t = (*g.t)[kk];
  const double eps = l / lb - 1.0;
  const Vec3 ge = EA * eps * t;
  G.segment<3>(off) -= ge;
  G.segment<3>(off + 4) += ge;
  if (hess) {
    // He = (EA/|ē|) t tᵀ + (EA ε/|e|)(I − t tᵀ) = a t tᵀ + b I
    const double b = EA * eps / l, a = EA / lb - b;
    He.setZero();
    sym1_add(He, a, t);
    He.diagonal().array() += b;
  }
  return 0.5 * EA * eps * eps * lb;
}

// Bending and twist at interior node i (1 … N−2), over local variables
// v = (e0, e1, θ0, θ1), e0 = x_i − x_{i−1}, e1 = x_{i+1} − x_i, then mapped onto the
// contiguous dof block (x_{i−1}, θ_{i−1}, x_i, θ_i, x_{i+1}) starting at 4(i−1).
//
// Bending (Bergou 2008 eq. (5) with l̄ = |ē0| + |ē1|): E = Σ_j EI_j/(2 l̄) |ω^j − ω̄|²,
// ω^j = (κb·m2^j, −κb·m1^j). Each component is f = κb·u with u a material director.
// Derivatives of u at the current (anchor) configuration, with the reference frame
// parallel-transported from tangent a: u(e, θ) = R(a × t(e)) R_a(θ) u_a (the transport
// is the rotation by a × t to second order), so with φ = a×δe/ℓ and
// φ₂ = −(a·δe)(a×δe)/ℓ²:
//   ∂u/∂e = −[u]×[a]×/ℓ,  ∂u/∂θ = a×u,  ∂²u/∂θ² = −u,
//   κb·∂²u/∂e² = (a gᵀ + g aᵀ + [a]×ᵀ(sym(κb uᵀ) − (κb·u) I)[a]×)/ℓ²,  g = a×(u×κb),
//   κb·∂²u/∂e∂θ = −a×((a×u)×κb)/ℓ.
// κb = 2 (e0×e1)/D, D = |ē0||ē1| + e0·e1: ∂κb/∂e0 = (−2[e1]× − κb e1ᵀ)/D,
// ∂κb/∂e1 = (2[e0]× − κb e0ᵀ)/D, and w·∂²κb = ∂²(N/D) with N = 2 w·(e0×e1), D bilinear
// (quotient rule twice). At the anchor u ⊥ a and κb ⊥ t0, t1, so g = 0, the transport term
// (∂u/∂e)ᵀκb and κb·∂²u/∂e∂θ vanish, and with J_k = ∂κb/∂e_k, c_j = EI_j/l̄,
// r_c = f_c − ω̄_c, w_j = c_j Σ_c r_c u_c (u_c over edge j) and w = Σ_j w_j:
//   ∂E/∂e_k = J_kᵀ w,  ∂E/∂θ_j = c_j (r_0 f_1 − r_1 f_0);
//   Gauss–Newton part Σ_j c_j Σ_c J_kᵀu_c u_cᵀJ_l = J_kᵀ M J_l, M = Σ_j c_j (I − t_j t_jᵀ)
//     (u_0, u_1, t_j orthonormal), and since J_0ᵀt_0 = −κb/ℓ0, J_1ᵀt_1 = −κb/ℓ1,
//     J_0ᵀt_1 = J_1ᵀt_0 = 0: = C J_kᵀJ_l − δ_kl (c_k/ℓ_k²) κb κbᵀ, C = c_0 + c_1;
//   the own-edge cross terms (κb w_jᵀ + w_j κbᵀ)/ℓ_j² and κb·∂²u/∂e_j² (with p = κb×a,
//     q = w_j×a in the plane ⊥ a: ½(p qᵀ + q pᵀ) = (κb·w_j)(I − a aᵀ) − ½(κb w_jᵀ + w_j κbᵀ))
//     add up to ½ (κb w_jᵀ + w_j κbᵀ)/ℓ_j²;
//   ∂²E/∂e_k∂θ_j = J_kᵀ(c_j Σ_c (κb·(a×u_c)) u_c + a×w_j) = J_kᵀ c_j (ω̄_1 u_0 − ω̄_0 u_1);
//   ∂²E/∂θ_j² = c_j (f_0² + f_1²) − κb·w_j = c_j (f_0 ω̄_0 + f_1 ω̄_1), ∂²E/∂θ0∂θ1 = 0
// (ω̄ = κ_release κ̄). These are the same derivatives term by term as before 2026-12-21,
// regrouped: rod_hessian_dense agrees with the term-by-term form to 2e-16 relative.
// Twist (Bergou 2008 §4.2.2, 2010 appendix): E = GJ m²/l̄, m = θ1 − θ0 + m_ref with
// ∂m_ref/∂e_j = κb_g/(2|e_j|), κb_g = 2 t0×t1/(1 + t0·t1). Its Hessian is the symmetric
// part of the derivative of that gradient (the antisymmetric rest is the holonomy of
// parallel transport, which the anchored frame does not see).
//
// The Hessian over v is accumulated as its blocks (E00, E01, E11 over the edges, P over
// edge × angle, T over the angles; the lower blocks follow by symmetry), and only the
// upper triangle of the 11 × 11 block is emitted (emit_local_hessian; the sinks mirror it).
struct BendHess {
  Mat3 E00, E01, E11;     // ∂²E/∂e0², ∂²E/∂e0∂e1, ∂²E/∂e1²
  Vec3 P[2][2];           // P[j][k] = ∂²E/∂e_j∂θ_k
  double T00, T01, T11;   // ∂²E/∂θ_j∂θ_k
};

// The Hessian of one 11-dof block: bending/twist element i over (e0, e1, θ0, θ1) and the
// stretch Hessians of the edges riding with it (slot 0: edge i−1, slot 1: edge i), kept as
// blocks; emit() maps them onto the dofs (x_{i−1}, θ_{i−1}, x_i, θ_i, x_{i+1}) entry by entry,
// straight into the sink (no 11 × 11 array in between).
struct LocalHess {
  BendHess b;             // E00 and E11 mirrored (full)
  Mat3 He[2];             // stretch ∂²E/∂e² of edge i−1 (slot 0) and edge i (slot 1)
  bool stretch[2] = {false, false};
};

// H11 = Tᵀ H8 T (e0 = x_i − x_{i−1}, e1 = x_{i+1} − x_i; T: ±identity blocks) plus the
// stretch blocks (He at (x_a, x_a), (x_b, x_b), −He at (x_a, x_b) of edge (a, b)): calls
// put(r, c, value) once for every local entry r ≤ c, column by column (the values, in the
// order of their terms, of the 11 × 11 block the elements used to write: same bits).
template <class Put>
inline void emit_local_hessian(const LocalHess& L, Put&& put) {
  const Mat3& A = L.b.E00;
  const Mat3& B = L.b.E01;
  const Mat3& C = L.b.E11;
  const Vec3& p0 = L.b.P[0][0];
  const Vec3& p1 = L.b.P[0][1];
  const Vec3& q0 = L.b.P[1][0];
  const Vec3& q1 = L.b.P[1][1];
  const Mat3& S0 = L.He[0];
  const Mat3& S1 = L.He[1];
  const bool s0 = L.stretch[0], s1 = L.stretch[1];
#pragma GCC unroll 3
  for (int c = 0; c < 3; ++c)  // x_{i−1}
#pragma GCC unroll 3
    for (int r = 0; r <= c; ++r) put(r, c, s0 ? A(r, c) + S0(r, c) : A(r, c));
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r) put(r, 3, -p0(r));  // θ_{i−1}
  put(3, 3, L.b.T00);
#pragma GCC unroll 3
  for (int c = 0; c < 3; ++c) {  // x_i
#pragma GCC unroll 3
    for (int r = 0; r < 3; ++r) put(r, 4 + c, s0 ? (B(r, c) - A(r, c)) - S0(r, c) : B(r, c) - A(r, c));
    put(3, 4 + c, p0(c) - q0(c));
#pragma GCC unroll 3
    for (int r = 0; r <= c; ++r) {
      double v = ((A(r, c) - B(r, c)) - B(c, r)) + C(r, c);
      if (s0) v += S0(r, c);
      if (s1) v += S1(r, c);
      put(4 + r, 4 + c, v);
    }
  }
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r) put(r, 7, -p1(r));  // θ_i
  put(3, 7, L.b.T01);
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r) put(4 + r, 7, p1(r) - q1(r));
  put(7, 7, L.b.T11);
#pragma GCC unroll 3
  for (int c = 0; c < 3; ++c) {  // x_{i+1}
#pragma GCC unroll 3
    for (int r = 0; r < 3; ++r) put(r, 8 + c, -B(r, c));
    put(3, 8 + c, q0(c));
#pragma GCC unroll 3
    for (int r = 0; r < 3; ++r) put(4 + r, 8 + c, s1 ? (B(r, c) - C(r, c)) - S1(r, c) : B(r, c) - C(r, c));
    put(7, 8 + c, q1(c));
#pragma GCC unroll 3
    for (int r = 0; r <= c; ++r) put(8 + r, 8 + c, s1 ? C(r, c) + S1(r, c) : C(r, c));
  }
}

[[gnu::flatten]] double bend_twist_element(const RodModel& m, const RodState& s, const EdgeGeom& g, int i, bool hess,
                                           Vec11& G11, BendHess& Hb, double* e_bend, double* e_twist) {
  const size_t ii = static_cast<size_t>(i);
  const Vec3& e0 = (*g.e)[ii - 1];
  const Vec3& e1 = (*g.e)[ii];
  const double lb0 = m.rest_length[ii - 1], lb1 = m.rest_length[ii];
  const double lbar = lb0 + lb1;
  const double d01 = e0.dot(e1);
  const double D = lb0 * lb1 + d01;
  const double iD = 1.0 / D;
  const Vec3 kb = (2.0 * iD) * e0.cross(e1);
  const double kr = s.kappa_release[ii];
  const double wb0 = kr * m.kappa_bar[ii](0), wb1 = kr * m.kappa_bar[ii](1);  // ω̄ in effect

  double gt[2] = {0.0, 0.0};  // ∂E/∂θ0, ∂E/∂θ1
  Vec3 wj[2];                 // w_j
  Vec3 vP[2];                 // ∂²E/∂e_k∂θ_j = J_kᵀ vP_j (bending)
  double Eb = 0.0;
  const double cj[2] = {m.EI[ii - 1] / lbar, m.EI[ii] / lbar};  // c_j = EI_j/l̄
  for (int j = 0; j < 2; ++j) {
    const size_t ej = ii - 1 + static_cast<size_t>(j);
    const double c = cj[j];
    // Directors u_0 = m2, u_1 = −m1 and f_c = κb·u_c; κb·∂u_c/∂θ_j = κb·(a×u_c) = (f_1, −f_0)_c
    // ((m1, m2, t) right-handed).
    const Vec3 u0 = (*g.m2)[ej], u1 = -(*g.m1)[ej];
    const double f0 = kb.dot(u0), f1 = kb.dot(u1);
    const double r0 = f0 - wb0, r1 = f1 - wb1;
    Eb += 0.5 * c * (r0 * r0 + r1 * r1);
    const double cr0 = c * r0, cr1 = c * r1;
    gt[j] += cr0 * f1 + cr1 * (-f0);
    wj[j] = cr0 * u0 + cr1 * u1;
    if (!hess) continue;
    vP[j] = (c * wb1) * u0 - (c * wb0) * u1;
    (j == 0 ? Hb.T00 : Hb.T11) = c * (f0 * wb0 + f1 * wb1);
  }
  // ∂E/∂e_k = J_kᵀ w, w = Σ_j w_j: J_0ᵀ w = (2 e1×w − (κb·w) e1)/D, J_1ᵀ w = (2 w×e0 − (κb·w) e0)/D.
  const Vec3 w = wj[0] + wj[1];
  const Vec3 gN0 = 2.0 * e1.cross(w), gN1 = 2.0 * w.cross(e0);  // gN of w·∂²κb below
  const double fw = kb.dot(w);
  Vec3 g0 = iD * (gN0 - fw * e1), g1 = iD * (gN1 - fw * e0);  // ∂E/∂e0, ∂E/∂e1

  // Twist.
  const Vec3& t0 = (*g.t)[ii - 1];
  const Vec3& t1 = (*g.t)[ii];
  const double l0 = (*g.len)[ii - 1], l1 = (*g.len)[ii];
  const double c01 = t0.dot(t1);
  const double chi = 1.0 + c01;
  const double ichi = 1.0 / chi, il0 = 1.0 / l0, il1 = 1.0 / l1;
  const Vec3 kbg = (2.0 * ichi) * t0.cross(t1);
  const double GJ = 0.5 * (m.GJ[ii - 1] + m.GJ[ii]);
  const double mt = s.theta[ii] - s.theta[ii - 1] + s.ref_twist[ii];
  const double ct = 2.0 * GJ / lbar;
  const double Et = GJ * mt * mt / lbar;
  // ∇m = (κb_g/(2ℓ0), κb_g/(2ℓ1), −1, 1)
  const double cm = ct * mt;
  g0 += (cm * 0.5 * il0) * kbg;
  g1 += (cm * 0.5 * il1) * kbg;
  gt[0] -= cm;
  gt[1] += cm;

  if (hess) {
    const double iD2 = iD * iD;
    const Vec3 ch0 = (ct * 0.5 * il0) * kbg, ch1 = (ct * 0.5 * il1) * kbg;  // c ∂m/∂e_j
    if (wb0 == 0.0 && wb1 == 0.0) {  // straight rest shape here (or inside the sheath): vP = 0
      for (auto& row : Hb.P)
        for (auto& p : row) p.setZero();
    } else {
      for (int j = 0; j < 2; ++j) {
        const double kv = kb.dot(vP[j]);
        Hb.P[0][j] = iD * (2.0 * e1.cross(vP[j]) - kv * e1);
        Hb.P[1][j] = iD * (2.0 * vP[j].cross(e0) - kv * e0);
      }
    }
    Hb.P[0][0] -= ch0;
    Hb.P[0][1] += ch0;
    Hb.P[1][0] -= ch1;
    Hb.P[1][1] += ch1;
    Hb.T00 += ct;
    Hb.T01 = -ct;
    Hb.T11 += ct;
    // Bending: Gauss–Newton part C J_kᵀJ_l − δ_kl (c_k/ℓ_k²) κb κbᵀ (see above) plus w·∂²κb plus
    // ½ (κb w_jᵀ + w_j κbᵀ)/ℓ_j² on block jj, with
    // J_0ᵀJ_0 = (4(|e1|² I − e1e1ᵀ) − 2 sym(e1×κb, e1) + |κb|² e1e1ᵀ)/D²,
    // J_1ᵀJ_1 = (4(|e0|² I − e0e0ᵀ) + 2 sym(e0×κb, e0) + |κb|² e0e0ᵀ)/D²,
    // J_0ᵀJ_1 = (4(e0e1ᵀ − (e0·e1) I) − 2 (e1×κb) e0ᵀ + 2 e1 (e0×κb)ᵀ + |κb|² e1e0ᵀ)/D²
    // (sym(a, b) = a bᵀ + b aᵀ), and w·∂²κb = HN/D − (gN gDᵀ + gD gNᵀ)/D² − (N/D²) HD +
    // (2N/D³) gD gDᵀ, gN = 2 (e1×w, w×e0), gD = (e1, e0), N = 2 w·(e0×e1) = D κb·w,
    // HN = 2 [[0, −[w]×], [[w]×, 0]], HD = [[0, I], [I, 0]]. The sym(·, e1) terms of E00 add
    // to sym(Z0, e1), Z0 = −e1×z, and those of E11 to sym(Z1, e0), Z1 = e0×z, with
    // z = 2C κb/D² + 2 w/D².
    const double C = cj[0] + cj[1];
    const double N = D * fw;
    const double aG = 4.0 * C * iD2, bG = 2.0 * C * iD2, cG = C * kb.squaredNorm() * iD2;
    const double aW = 2.0 * N * iD2 * iD;
    const double see = cG - aG + aW;  // coefficient of e1e1ᵀ in E00 and of e0e0ᵀ in E11
    const Vec3 z = bG * kb + (2.0 * iD2) * w;
    const Vec3 Z0 = z.cross(e1), Z1 = e0.cross(z);
    const double kk0 = cj[0] * (il0 * il0), kk1 = cj[1] * (il1 * il1);
    const Vec3 W0 = (0.5 * il0 * il0) * wj[0] - (0.5 * kk0) * kb;  // sym(κb, W0) on E00
    const Vec3 W1 = (0.5 * il1 * il1) * wj[1] - (0.5 * kk1) * kb;
    const double dg0 = aG * e1.squaredNorm(), dg1 = aG * e0.squaredNorm();
    // Twist: c ∇m ∇mᵀ + c m sym(∂²m). With P_j = I − t_j t_jᵀ, ∂κb_g/∂e0 = dkg0 =
    // (−2 [t1]× P0 − κb_g t1ᵀ P0)/(χ ℓ0) = s0 (−2 [t1]× + 2 (t1×t0) t0ᵀ − κb_g v0ᵀ),
    // s0 = 1/(χ ℓ0), v0 = t1 − (t0·t1) t0, and dkg1 = s1 (2 [t0]× + 2 (t1×t0) t1ᵀ − κb_g v1ᵀ),
    // v1 = t0 − (t0·t1) t1; J = ∂(∇_e m)/∂e = [[dkg0/(2ℓ0) − κb_g t0ᵀ/(2ℓ0²), dkg1/(2ℓ0)],
    // [dkg0/(2ℓ1), dkg1/(2ℓ1) − κb_g t1ᵀ/(2ℓ1²)]], added as ½ c m (J + Jᵀ): in the diagonal
    // blocks the skew parts cancel, the off-diagonal block is ½ c m (dkg1/(2ℓ0) + dkg0ᵀ/(2ℓ1)),
    // s1/ℓ0 = s0/ℓ1 = q = 1/(χ ℓ0 ℓ1). With t1×t0 = −(χ/2) κb_g and χ − t0·t1 = 1 every
    // term but the skew one is sym(κb_g, ·): E00 += sym(κb_g, Y0), E11 += sym(κb_g, Y1),
    // E01 += sym(κb_g, Yt) + ½ c m q [t0 + t1]×, with (h = ½ c m, B_j = −½ h s_j/ℓ_j)
    // Y0 = (−h/ℓ0² − B0 t0·t1) t0 + B0 t1 + (c/(8ℓ0²)) κb_g, Y1 likewise (0 ↔ 1),
    // Yt = −½ h q (t0 + t1) + (c/(8 ℓ0 ℓ1)) κb_g.
    const double sh = cm * 0.5;
    const double s0 = ichi * il0, s1 = ichi * il1, q = ichi * il0 * il1;
    const double B0 = -0.5 * sh * il0 * s0, B1 = -0.5 * sh * il1 * s1;
    const double sq = sh * q;
    const Vec3 t01 = t0 + t1;
    const Vec3 Y0 = (-sh * il0 * il0 - B0 * c01) * t0 + B0 * t1 + (0.125 * ct * il0 * il0) * kbg;
    const Vec3 Y1 = (-sh * il1 * il1 - B1 * c01) * t1 + B1 * t0 + (0.125 * ct * il1 * il1) * kbg;
    const Vec3 Yt = (-0.5 * sq) * t01 + (0.125 * ct * il0 * il1) * kbg;
    Mat3& A = Hb.E00;
    Mat3& Cm = Hb.E11;
    Mat3& B = Hb.E01;
    // κb = ρ κb_g, ρ = ℓ0 ℓ1 χ/D (both ∝ t0×t1), and see e e1ᵀ = sym(½ see e, e): each diagonal
    // block is two symmetric products, E00 = sym(Z0 + ½ see e1, e1) + sym(κb, W0 + Y0/ρ) + dg0 I.
    const double irho = D * q;
    const Vec3 V0 = W0 + irho * Y0, V1 = W1 + irho * Y1;
    const Vec3 Zs0 = Z0 + (0.5 * see) * e1, Zs1 = Z1 + (0.5 * see) * e0;
#pragma GCC unroll 3
    for (int c = 0; c < 3; ++c)
#pragma GCC unroll 3
      for (int r = 0; r <= c; ++r) {
        A(r, c) = (Zs0(r) * e1(c) + e1(r) * Zs0(c)) + (kb(r) * V0(c) + V0(r) * kb(c));
        Cm(r, c) = (Zs1(r) * e0(c) + e0(r) * Zs1(c)) + (kb(r) * V1(c) + V1(r) * kb(c));
      }
    A(0, 0) += dg0;
    A(1, 1) += dg0;
    A(2, 2) += dg0;
    Cm(0, 0) += dg1;
    Cm(1, 1) += dg1;
    Cm(2, 2) += dg1;
    // E01 = ((cG + aW) e1 + Z0) e0ᵀ + e1 Z1ᵀ + aG e0 e1ᵀ − (aG (e0·e1) + N/D²) I − [2w/D]× (bending)
    //       + sym(κb_g, Yt) + [ts]×, ts = ½ c m q (t0 + t1) (twist).
    const Vec3 X = (cG + aW) * e1 + Z0;
    const Vec3 ae0 = aG * e0;
#pragma GCC unroll 3
    for (int c = 0; c < 3; ++c)
#pragma GCC unroll 3
      for (int r = 0; r < 3; ++r)
        B(r, c) = X(r) * e0(c) + e1(r) * Z1(c) + ae0(r) * e1(c) + (kbg(r) * Yt(c) + Yt(r) * kbg(c));
    const double dB = aG * d01 + N * iD2;
    B(0, 0) -= dB;
    B(1, 1) -= dB;
    B(2, 2) -= dB;
    const Vec3 sk = (2.0 * iD) * w - sq * t01;  // −[sk]×
    B(0, 1) += sk.z();
    B(0, 2) -= sk.y();
    B(1, 0) -= sk.z();
    B(1, 2) += sk.x();
    B(2, 0) += sk.y();
    B(2, 1) -= sk.x();
  }

  // Map (e0, e1, θ0, θ1) → (x_{i−1}, θ_{i−1}, x_i, θ_i, x_{i+1}).
  G11.segment<3>(0) = -g0;
  G11(3) = gt[0];
  G11.segment<3>(4) = g0 - g1;
  G11(7) = gt[1];
  G11.segment<3>(8) = g1;
  if (hess) {  // the lower triangles, read by emit_local_hessian's off-diagonal blocks
    sym_mirror(Hb.E00);
    sym_mirror(Hb.E11);
  }
  if (e_bend) *e_bend = Eb;
  if (e_twist) *e_twist = Et;
  return Eb + Et;
}

// Runs every element whose dof block reaches dof `first_dof` or beyond (all of them for
// first_dof = 0); sink(base, G, H) receives the local gradient and, if `hess`, the local
// Hessian (emit_local_hessian), else null. Stretch element k covers dofs 4k … 4k+6,
// bending/twist element i covers 4(i−1) … 4i+6.
template <class Sink>
RodEnergy for_each_element(const RodModel& m, const RodState& s, const EdgeGeom& g, bool hess, Sink&& sink,
                           int first_dof = 0) {
  RodEnergy E;
  Vec11 G;
  LocalHess H;
  // Stretch element k (edge k) rides with the bending element at node k + 1, and the last
  // edge also with the last one (node N−2), so that every block is scattered once.
  const int k0 = std::max(0, (first_dof - 6 + 3) / 4);  // smallest k with 4k + 6 ≥ first_dof
  for (int i = std::max(1, k0); i + 1 < m.n_nodes; ++i) {
    double eb = 0.0, et = 0.0;
    bend_twist_element(m, s, g, i, hess, G, H.b, &eb, &et);
    E.bend += eb;
    E.twist += et;
    H.stretch[0] = i - 1 >= k0;
    H.stretch[1] = i + 2 == m.n_nodes;
    if (H.stretch[0]) E.stretch += add_stretch_element(m, g, i - 1, hess, G, H.He[0], 0);
    if (H.stretch[1]) E.stretch += add_stretch_element(m, g, i, hess, G, H.He[1], 4);
    sink(4 * (i - 1), G, hess ? &H : nullptr);
  }
  return E;
}

struct LocalEdges {
  std::vector<Vec3> e, t, m1, m2;
  std::vector<double> len;
  explicit LocalEdges(size_t n) : e(n), t(n), m1(n), m2(n), len(n) {}
  EdgeGeom geom() const { return {&e, &t, &m1, &m2, &len}; }
};

}  // namespace

RodEnergy rod_energy(const RodModel& m, const RodState& s) {
  LocalEdges le(static_cast<size_t>(m.n_edges()));
  compute_edges(s, le.e, le.t, le.m1, le.m2, le.len);
  return for_each_element(m, s, le.geom(), false, [](int, const Vec11&, const LocalHess*) {});
}

double rod_kinetic_energy(const RodModel& m, const RodState& s) {
  double K = 0.0;
  for (size_t k = 0; k < s.x.size(); ++k) K += 0.5 * m.mass[k] * s.v[k].squaredNorm();
  for (size_t k = 0; k < s.theta.size(); ++k) K += 0.5 * m.inertia[k] * s.omega[k] * s.omega[k];
  return K;
}

void rod_gradient(const RodModel& m, const RodState& s, std::span<double> grad) {
  LocalEdges le(static_cast<size_t>(m.n_edges()));
  compute_edges(s, le.e, le.t, le.m1, le.m2, le.len);
  std::fill(grad.begin(), grad.end(), 0.0);
  for_each_element(m, s, le.geom(), false, [&](int base, const Vec11& G, const LocalHess*) {
    for (int a = 0; a < 11; ++a) grad[static_cast<size_t>(base + a)] += G(a);
  });
}

Eigen::MatrixXd rod_hessian_dense(const RodModel& m, const RodState& s) {
  LocalEdges le(static_cast<size_t>(m.n_edges()));
  compute_edges(s, le.e, le.t, le.m1, le.m2, le.len);
  Eigen::MatrixXd Hd = Eigen::MatrixXd::Zero(m.n_dofs(), m.n_dofs());
  for_each_element(m, s, le.geom(), true, [&](int base, const Vec11&, const LocalHess* H) {
    emit_local_hessian(*H, [&](int r, int c, double v) {  // the upper triangle, mirrored
      Hd(base + r, base + c) += v;
      if (r != c) Hd(base + c, base + r) += v;
    });
  });
  return Hd;
}

namespace {
// rod_update_frames; false if an edge has zero length (its frame is then left as it was).
[[gnu::flatten]] bool update_frames(const RodModel& m, RodState& s) {
  const size_t Ne = static_cast<size_t>(m.n_edges());
  bool ok = true;
  for (size_t k = 0; k < Ne; ++k) {
    const Vec3 e = s.x[k + 1] - s.x[k];
    const double l = e.norm();
    if (!(l > 0.0)) {
      ok = false;
      continue;
    }
    const Vec3 t = (1.0 / l) * e;
    Vec3 d = parallel_transport(s.tangent[k], t, s.d1[k]);  // time-parallel transport
    d -= d.dot(t) * t;
    const double dn = d.norm();
    if (dn > 0.0) s.d1[k] = (1.0 / dn) * d;
    s.tangent[k] = t;
  }
  // Reference twist: angle about t_i from the space-parallel transport of d1_{i−1} to d1_i,
  // kept continuous in time (Bergou 2010 §5).
  for (size_t i = 1; i < Ne; ++i) {
    const Vec3 u = parallel_transport(s.tangent[i - 1], s.tangent[i], s.d1[i - 1]);
    const double ang = std::atan2(s.tangent[i].dot(u.cross(s.d1[i])), u.dot(s.d1[i]));
    const double old = s.ref_twist[i];
    const double dang = ang - old;  // remainder(x, 2π) = x exactly for |x| < π
    s.ref_twist[i] = old + (std::abs(dang) < 0.5 * kTwoPi ? dang : std::remainder(dang, kTwoPi));
  }
  return ok;
}
}  // namespace

void rod_update_frames(const RodModel& m, RodState& s) { update_frames(m, s); }

// ---------------------------------------------------------------------------------
// State construction and the step.

RodState make_rod_state(const RodModel& m, const RodInput& input) {
  check_rod_model(m);
  RodState s;
  const size_t N = static_cast<size_t>(m.n_nodes), Ne = N - 1;
  const double d = clamp_insertion(m, input.insertion_m);
  s.x.resize(N);
  s.v.assign(N, Vec3::Zero());
  for (size_t k = 0; k < N; ++k) s.x[k] = m.entry_point + (m.arclength[k] - (m.length() - d)) * m.entry_direction;
  const double rot = std::isfinite(input.rotation_rad) ? input.rotation_rad : 0.0;
  s.theta.assign(Ne, rot);
  s.omega.assign(Ne, 0.0);
  s.d1.assign(Ne, m.frame_up);
  s.tangent.assign(Ne, m.entry_direction);
  s.ref_twist.assign(N, 0.0);
  s.kappa_release.assign(N, 0.0);
  update_rest_curvature_release(m, s, d);
  s.input = {d, rot};

  auto w = std::make_unique<RodWorkspace>();
  const int n = m.n_dofs();
  w->n = n;
  cholmod_start(&w->cc);
  w->started = true;
  w->cc.print = 0;  // no I/O from the step
  w->cc.error_handler = nullptr;
  w->cc.supernodal = CHOLMOD_SIMPLICIAL;  // faster than supernodal on banded systems (REFERENCES.md)
  w->cc.final_ll = 0;                     // LDLᵀ
  w->cc.nmethods = 1;
  w->cc.method[0].ordering = CHOLMOD_NATURAL;  // the band is already optimal: no fill
  w->cc.postorder = 0;                         // keep the identity permutation (no A(p,p) copy)
  // Profile (skyline) pattern of the upper triangle: column c holds rows from the first
  // dof of the lowest element block containing c (stretch k: dofs 4k … 4k+6; bending/twist
  // i: 4(i−1) … 4i+6) down to c. Every element block is contiguous, so this is exactly the
  // union of the element blocks (and LDLᵀ fills nothing outside it); half-bandwidth 10 for
  // x_k's third component, 7–9 for the others (≈ 14 % fewer entries than the full band).
  w->col_first_row.assign(static_cast<size_t>(n), n);
  auto cover = [&](int base, int size) {
    for (int c = base; c < std::min(n, base + size); ++c)
      w->col_first_row[static_cast<size_t>(c)] = std::min(w->col_first_row[static_cast<size_t>(c)], base);
  };
  for (int k = 0; k < m.n_edges(); ++k) cover(4 * k, 7);
  for (int i = 1; i + 1 < m.n_nodes; ++i) cover(4 * (i - 1), 11);
  size_t nnz = 0;
  for (int c = 0; c < n; ++c) {
    const int first = w->col_first_row[static_cast<size_t>(c)];
    if (first > c || c - first > kBand)
      throw InputError("rod workspace", "dof pattern broken at column " + std::to_string(c), "a band of half-width ≤ 10");
    nnz += static_cast<size_t>(c - first + 1);
  }
  w->A = cholmod_allocate_sparse(static_cast<size_t>(n), static_cast<size_t>(n), nnz, 1, 1, 1, CHOLMOD_REAL, &w->cc);
  if (!w->A) throw InputError("rod workspace", "CHOLMOD could not allocate the system", "enough memory");
  int* Ap = static_cast<int*>(w->A->p);
  int* Ai = static_cast<int*>(w->A->i);
  double* Ax = static_cast<double*>(w->A->x);
  int pos = 0;
  for (int c = 0; c < n; ++c) {
    Ap[c] = pos;
    for (int r = w->col_first_row[static_cast<size_t>(c)]; r <= c; ++r) {
      Ai[pos] = r;
      Ax[pos] = (r == c) ? 1.0 : 0.0;
      ++pos;
    }
  }
  Ap[n] = pos;
  w->col_offset.resize(static_cast<size_t>(n));
  for (int c = 0; c < n; ++c) w->col_offset[static_cast<size_t>(c)] = Ap[c] - w->col_first_row[static_cast<size_t>(c)];
  w->L = cholmod_analyze(w->A, &w->cc);  // symbolic analysis, once per session
  if (!w->L) throw InputError("rod workspace", "CHOLMOD symbolic analysis failed", "a valid band pattern");
  // One right-hand-side column. cholmod_solve2 (SuiteSparse 5.12, simplicial) keeps its Y
  // workspace as a 4 × n block but records the column count of the last solve in Y's
  // nrow/d, so that the next call's size check fails and Y is reallocated (measured: 2
  // mallocs per solve). solve() below restores Y's recorded shape to the allocated 4 × n
  // before each call, which makes the check pass (no allocation; test_rod_driving
  // NoAllocationInSteadyStateSteps) and solves one column instead of four.
  w->B = cholmod_zeros(static_cast<size_t>(n), 1, CHOLMOD_REAL, &w->cc);
  for (auto* vec : {&w->Hv, &w->grad, &w->qdot, &w->mdiag, &w->dv_fixed})
    vec->assign(static_cast<size_t>(n), 0.0);
  w->e.resize(Ne);
  w->t.resize(Ne);
  w->m1.resize(Ne);
  w->m2.resize(Ne);
  w->len.resize(Ne);
  w->bx = s.x;
  w->bv = s.v;
  w->bd1 = s.d1;
  w->bt = s.tangent;
  w->btheta = s.theta;
  w->bomega = s.omega;
  w->bref = s.ref_twist;
  w->brelease = s.kappa_release;
  for (size_t k = 0; k < N; ++k)
    for (int c = 0; c < 3; ++c) w->mdiag[4 * k + static_cast<size_t>(c)] = m.mass[k];
  for (size_t k = 0; k < Ne; ++k) w->mdiag[4 * k + 3] = m.inertia[k];
  s.work = std::move(w);
  // First factorisation and solve allocate CHOLMOD's numeric factor and solve workspace,
  // so that steady-state steps do not.
  {
    RodWorkspace& W = *s.work;
    cholmod_factorize(W.A, W.L, &W.cc);
    solve(W);
  }
  return s;
}

namespace {

void backup(RodState& s) {
  RodWorkspace& w = *s.work;
  std::copy(s.x.begin(), s.x.end(), w.bx.begin());
  std::copy(s.v.begin(), s.v.end(), w.bv.begin());
  std::copy(s.d1.begin(), s.d1.end(), w.bd1.begin());
  std::copy(s.tangent.begin(), s.tangent.end(), w.bt.begin());
  std::copy(s.theta.begin(), s.theta.end(), w.btheta.begin());
  std::copy(s.omega.begin(), s.omega.end(), w.bomega.begin());
  std::copy(s.ref_twist.begin(), s.ref_twist.end(), w.bref.begin());
  std::copy(s.kappa_release.begin(), s.kappa_release.end(), w.brelease.begin());
  w.btime = s.time;
  w.binput = s.input;
}

void restore(RodState& s) {
  RodWorkspace& w = *s.work;
  std::copy(w.bx.begin(), w.bx.end(), s.x.begin());
  std::copy(w.bv.begin(), w.bv.end(), s.v.begin());
  std::copy(w.bd1.begin(), w.bd1.end(), s.d1.begin());
  std::copy(w.bt.begin(), w.bt.end(), s.tangent.begin());
  std::copy(w.btheta.begin(), w.btheta.end(), s.theta.begin());
  std::copy(w.bomega.begin(), w.bomega.end(), s.omega.begin());
  std::copy(w.bref.begin(), w.bref.end(), s.ref_twist.begin());
  std::copy(w.brelease.begin(), w.brelease.end(), s.kappa_release.begin());
  s.time = w.btime;
  s.input = w.binput;
}

// Adds a local gradient G and Hessian H over dofs base … base+10 into the global
// gradient and the upper band `band` (A's value array, through the precomputed column
// offsets), entry by entry as emit_local_hessian produces them.
// Local columns ≥ F (and gradient entries ≥ F) are stored, not added: the elements run in
// order of their base 4(i−1), and the entries of local columns 7 … 10 (x_{i+1}, θ_i)
// lie in no earlier element's block (element i−1 ends at dof 4i+2 = local 6), so these
// are their first contributions; for the first element of the pass every entry is
// (F = 0). Storing x where the band was zeroed and x added gives the same value
// (0 + x = x), so the band and gradient need no zeroing.
template <int F>
inline void scatter_element(RodWorkspace& w, double* band, int base, const Vec11& G, const LocalHess& H) {
  double* grad = w.grad.data() + base;
  for (int a = 0; a < F; ++a) grad[a] += G(a);
  for (int a = F; a < 11; ++a) grad[a] = G(a);
  const int* off = w.col_offset.data() + base;  // entry (base + r, base + c) at band[off[c] + base + r]
  double* bb = band + base;
  emit_local_hessian(H, [&](int r, int c, double v) {
    double* e = bb + off[c] + r;
    if (c < F) *e += v;
    else *e = v;
  });
}

// Column c of the upper band in the H·qdot pass (substep): its entries col[0 … L−1] are
// rows r0 … c−1 and col[L] is the diagonal (q, Hv offset to r0 likewise). Adds H(r, c) q_c
// to Hv_r (r < c), stores Hv_c = Σ_r H(r, c) q_r (summed from r0 up, then the diagonal)
// and scales the column by cH, adding `diag` (the mass term) to its diagonal. A fixed height L lets g++ unroll it and pair the
// independent updates; the sum keeps its order (bit-identical to the loop).
[[gnu::always_inline]] inline void hv_column_any(double* __restrict col, const double* __restrict q,
                                                double* __restrict Hv, double cH, double diag, size_t L) {
  const double qc = q[L];
  double acc = 0.0;
#pragma GCC unroll 16
  for (size_t r = 0; r < L; ++r) {
    const double hrc = col[r];
    Hv[r] += hrc * qc;
    acc += hrc * q[r];
    col[r] = cH * hrc;
  }
  Hv[L] = acc + col[L] * qc;
  col[L] = col[L] * cH + diag;
}
template <size_t L>
[[gnu::always_inline]] inline void hv_column(double* __restrict col, const double* __restrict q, double* __restrict Hv,
                                            double cH, double diag) {
  hv_column_any(col, q, Hv, cH, diag, L);  // inlined with L constant: unrolled
}

// One implicit-Euler substep of size h towards the (already clamped) command `in`.
// reg > 0 adds reg·diag(A) (counted fallback). Returns false when the factorisation
// is not positive definite or the result is not finite (state then partly updated:
// the caller restores it).
[[gnu::flatten]] bool substep(const RodModel& m, RodState& s, const RodInput& in, const ContactSet* contacts, double h,
             double reg) {
  RodWorkspace& w = *s.work;
  const size_t N = static_cast<size_t>(m.n_nodes), Ne = N - 1;
  const size_t n = static_cast<size_t>(w.n);
  double* Ax = static_cast<double*>(w.A->x);

  // Sheath: nodes 0 … held−1 are prescribed, and so are the edge angles θ_0 … θ_{held−2}:
  // exactly the dof prefix 0 … kfree−1 (dof(x_{held−1}) ends at 4(held−1)+2). Those rows
  // are Dirichlet rows with known Δv, so the step only needs (a) the elements that reach a
  // free dof, (b) the free columns of A, and (c) the rows kfree … n−1 of its LDLᵀ factor:
  // with every prescribed column of A zero off the diagonal, rows 0 … kfree−1 of L are the
  // identity (D = 1 chosen for them), whatever the elements inside the sheath contribute.
  const double d = in.insertion_m;
  const int held = sheath_held_nodes(m, d);
  const int kfree = std::min(static_cast<int>(n), 4 * held - 1);
  const size_t kf = static_cast<size_t>(kfree);
  const int k_elem = std::max(0, (kfree - 6 + 3) / 4);  // first stretch element reaching a free dof
  const size_t c_touch = static_cast<size_t>(std::max(0, kfree - kBand));  // first column an element writes

  compute_edges(s, w.e, w.t, w.m1, w.m2, w.len, static_cast<size_t>(std::max(0, k_elem - 1)));
  // (v, ω) => qdot
  for (size_t k = 0; k < N; ++k)
    for (int c = 0; c < 3; ++c) w.qdot[4 * k + static_cast<size_t>(c)] = s.v[k](c);
  for (size_t k = 0; k < Ne; ++k) w.qdot[4 * k + 3] = s.omega[k];

  // The elastic Hessian H is assembled in place in A's value array (its pattern), then
  // scaled into A by the pass that forms H·qdot. The elements' blocks cover every entry
  // of the free columns (kfree … n−1, the only ones read), so neither A's values nor the
  // gradient are zeroed first: each entry's first contribution is stored (scatter_element).
  const EdgeGeom g{&w.e, &w.t, &w.m1, &w.m2, &w.len};
  bool first_element = true;
  for_each_element(
      m, s, g, true,
      [&](int base, const Vec11& G, const LocalHess* H) {
        if (first_element) scatter_element<0>(w, Ax, base, G, *H);
        else scatter_element<7>(w, Ax, base, G, *H);
        first_element = false;
      },
      kfree);

  // Hv = H·qdot from the symmetric band (upper triangle stored); rows ≥ kfree only need
  // columns ≥ kfree. The same pass scales those columns of H into A's elastic part:
  // A = (1 + hα) M + (hβ + h²) H + h D_friction + h D_drag + h² K_contact (free columns;
  // CHOLMOD's incremental factorisation reads only columns kfree … n−1 of A).
  const double cH = h * m.beta + h * h;
  // Row c of Hv is first written by column c (earlier columns reach rows < c only), so
  // only the prescribed rows c_touch … kfree−1, which free columns add to, are zeroed.
  std::fill(w.Hv.begin() + static_cast<std::ptrdiff_t>(c_touch), w.Hv.begin() + static_cast<std::ptrdiff_t>(kf), 0.0);
  {
    const double* q = w.qdot.data();
    double* Hv = w.Hv.data();
    const double cM = 1.0 + h * m.alpha;
    for (size_t c = kf; c < n; ++c) {
      const size_t r0 = static_cast<size_t>(w.col_first_row[c]);
      double* col = Ax + w.col_offset[c];  // entry (r, c) at col[r]
      const double dm = cM * w.mdiag[c];
      switch (c - r0) {  // the profile's column heights (8–11 entries), unrolled
        case 7: hv_column<7>(col + r0, q + r0, Hv + r0, cH, dm); break;
        case 8: hv_column<8>(col + r0, q + r0, Hv + r0, cH, dm); break;
        case 9: hv_column<9>(col + r0, q + r0, Hv + r0, cH, dm); break;
        case 10: hv_column<10>(col + r0, q + r0, Hv + r0, cH, dm); break;
        default: hv_column_any(col + r0, q + r0, Hv + r0, cH, dm, c - r0); break;
      }
    }
  }

  double* b = static_cast<double*>(w.B->x);
  for (size_t r = kf; r < n; ++r) {  // (the mass term of A's diagonal was added by the pass above)
    const double mr = w.mdiag[r];
    // f = −∇E − αMv − βHv;  rhs = h (f + h ∂f/∂x v) = h (f − h H v)
    b[r] = h * (-w.grad[r] - m.alpha * mr * w.qdot[r] - (m.beta + h) * w.Hv[r]);
  }
  for (size_t k = 0; k < Ne; ++k) {  // axial spin drag (torsional viscous friction)
    if (4 * k + 3 < kf) continue;
    const double c = m.torsional_drag * m.rest_length[k];
    Ax[w.index(static_cast<int>(4 * k + 3), static_cast<int>(4 * k + 3))] += h * c;
    b[4 * k + 3] -= h * c * s.omega[k];
  }
  if (contacts && contacts->force.size() == N) {
    const double hh2 = h * h * 0.5;
    for (size_t k = 0; k < N; ++k) {
      const Vec3& f = contacts->force[k];
      const Mat3& K = contacts->stiffness[k];
      const Vec3 Kv = K * s.v[k];
      const int base = static_cast<int>(4 * k);
      const bool node_free = k >= static_cast<size_t>(held);  // else its rows are prescribed
      if (node_free) {
        for (int a = 0; a < 3; ++a) b[4 * k + static_cast<size_t>(a)] += h * (f(a) - h * Kv(a));
#pragma GCC unroll 3
        for (int c = 0; c < 3; ++c) {
          double* col = Ax + w.index(base, base + c);  // entries (base + a, base + c) at col[a]
#pragma GCC unroll 3
          for (int a = 0; a <= c; ++a) col[a] += hh2 * (K(a, c) + K(c, a));
        }
      }
      const Vec3& nrm = contacts->normal[k];
      if (m.friction_mu > 0.0 && nrm.squaredNorm() > 0.0) {
        // Regularised Coulomb friction f_t = −μ|f_n| v_t / sqrt(|v_t|² + v_s²), taken
        // semi-implicitly: the viscosity c = μ|f_n|/σ(v_t) from the start of the step,
        // the velocity from its end, f_t = −c P v⁺ (rhs −h c P v, matrix + h c P). In
        // steady sliding this is the law above; unlike its linearisation at v, whose
        // force keeps pointing against the old velocity when the velocity reverses within
        // a step (measured: +2e-5 relative energy per step in the 90° bend test), it
        // never does positive work: f_t·v⁺ = −c |P v⁺|² ≤ 0.
        const double fn = contacts->normal_load.size() == N ? contacts->normal_load[k] : std::abs(f.dot(nrm));
        const Mat3 P = Mat3::Identity() - nrm * nrm.transpose();
        const Vec3 vt = P * s.v[k];
        const double vs = m.friction_velocity;
        const double mu_fn = m.friction_mu * fn;
        const double cf = mu_fn / std::sqrt(vt.squaredNorm() + vs * vs);
        for (int a = 0; a < 3 && node_free; ++a) {
          b[4 * k + static_cast<size_t>(a)] -= h * cf * vt(a);
          for (int c = a; c < 3; ++c) Ax[w.index(base + a, base + c)] += h * cf * P(a, c);
        }
        // The same law on the wire's surface spin (surface speed r ω): torque on the
        // adjacent edges, half each (all of it for an end node's one edge: a tip in contact),
        // τ = −share μ|f_n| r (r ω⁺)/sqrt((r ω)² + v_s²).
        for (int side = 0; side < 2; ++side) {
          if ((side == 0 && k == 0) || (side == 1 && k == Ne)) continue;
          const size_t ed = side == 0 ? k - 1 : k;
          if (4 * ed + 3 < kf) continue;  // prescribed edge angle
          const double r = m.radius[ed];
          const double vsurf = r * s.omega[ed];
          const double cs = spin_friction_share(k, Ne) * mu_fn * r * r / std::sqrt(vsurf * vsurf + vs * vs);
          b[4 * ed + 3] -= h * cs * s.omega[ed];
          Ax[w.index(static_cast<int>(4 * ed + 3), static_cast<int>(4 * ed + 3))] += h * cs;
        }
      }
    }
  }

  // Sheath: prescribed dofs (Dirichlet rows with known Δv).
  update_rest_curvature_release(m, s, d);
  for (int k = 0; k < held; ++k) {
    const size_t kk = static_cast<size_t>(k);
    const Vec3 target = m.entry_point + (m.arclength[kk] - (m.length() - d)) * m.entry_direction;
    const Vec3 vt = (target - s.x[kk]) / h;
    for (int c = 0; c < 3; ++c) w.dv_fixed[4 * kk + static_cast<size_t>(c)] = vt(c) - s.v[kk](c);
    if (k + 1 < held) w.dv_fixed[4 * kk + 3] = (in.rotation_rad - s.theta[kk]) / h - s.omega[kk];
  }
  // The known Δv_j of the prescribed dofs coupled to free ones move to the right-hand side.
  for (size_t j = c_touch; j < kf; ++j) {
    const int jj = static_cast<int>(j);
    const double dv = w.dv_fixed[j];
    for (int r = kfree; r <= std::min(static_cast<int>(n) - 1, jj + kBand); ++r) {
      if (jj < w.col_first_row[static_cast<size_t>(r)]) continue;
      const int idx = w.index(jj, r);
      b[r] -= Ax[idx] * dv;
      Ax[idx] = 0.0;
    }
  }
  std::fill(b, b + kf, 0.0);
  if (reg > 0.0)
    for (size_t r = kf; r < n; ++r) Ax[w.index(static_cast<int>(r), static_cast<int>(r))] *= (1.0 + reg);

  // Numeric factorisation reusing the symbolic one (simplicial LDLᵀ, rows computed one at
  // a time by cholmod_rowfac): rows 0 … kfree−1 of L set to the identity by hand, rows
  // kfree … n−1 computed incrementally (cholmod_rowfac requires those columns empty:
  // Lnz = 1). Positive definite iff every pivot of D (stored on L's diagonal) is positive
  // and finite.
  {
    cholmod_factor* L = w.L;
    const int* Lp = static_cast<const int*>(L->p);
    int* Li = static_cast<int*>(L->i);
    int* Lnz = static_cast<int*>(L->nz);
    double* Lx = static_cast<double*>(L->x);
    L->minor = n;
    for (size_t j = 0; j < n; ++j) Lnz[j] = 1;
    for (size_t j = 0; j < kf; ++j) {
      Li[Lp[j]] = static_cast<int>(j);
      Lx[Lp[j]] = 1.0;
    }
    double beta[2] = {0.0, 0.0};
    if (kf < n) cholmod_rowfac(w.A, nullptr, beta, kf, n, L, &w.cc);
    if (w.cc.status != CHOLMOD_OK && w.cc.status != CHOLMOD_NOT_POSDEF) return false;
    constexpr double kMaxFinite = std::numeric_limits<double>::max();
    for (size_t j = kf; j < n; ++j) {
      const double dj = Lx[Lp[j]];
      if (!(dj > 0.0 && dj <= kMaxFinite)) return false;  // positive and finite (NaN fails both)
    }
  }
  if (!solve(w)) return false;
  double* dv = static_cast<double*>(w.X->x);
  std::copy(w.dv_fixed.begin(), w.dv_fixed.begin() + static_cast<std::ptrdiff_t>(kf), dv);
  // (A non-finite Δv makes v or ω non-finite, which the check at the end rejects.)

  // (Δv) => (v, ω, x, θ); prescribed dofs land exactly on their targets.
  for (size_t k = 0; k < N; ++k) {
    for (int c = 0; c < 3; ++c) s.v[k](c) += dv[4 * k + static_cast<size_t>(c)];
    s.x[k] += h * s.v[k];
  }
  for (size_t k = 0; k < Ne; ++k) {
    s.omega[k] += dv[4 * k + 3];
    s.theta[k] += h * s.omega[k];
  }
  for (int k = 0; k < held; ++k) {
    const size_t kk = static_cast<size_t>(k);
    s.x[kk] = m.entry_point + (m.arclength[kk] - (m.length() - d)) * m.entry_direction;
    if (k + 1 < held) s.theta[kk] = in.rotation_rad;
  }
  // (x) => reference frames, reference twist. (On a rejected substep the caller restores
  // the whole state, frames included.)
  if (!update_frames(m, s)) return false;
  for (size_t k = 0; k < N; ++k)
    if (!s.x[k].allFinite() || !s.v[k].allFinite()) return false;
  for (size_t k = 0; k < Ne; ++k)
    if (!std::isfinite(s.theta[k]) || !std::isfinite(s.omega[k]) || !std::isfinite(s.ref_twist[k])) return false;
  s.time += h;
  s.input = in;
  return true;
}

bool integrate(const RodModel& m, RodState& s, const RodInput& in, const ContactSet* contacts, int halvings,
               double reg) {
  const int n_sub = 1 << halvings;
  const double h = m.dt / n_sub;
  const RodInput in0 = s.input;
  for (int q = 1; q <= n_sub; ++q) {
    const double a = static_cast<double>(q) / n_sub;
    RodInput iq{in0.insertion_m + a * (in.insertion_m - in0.insertion_m),
                in0.rotation_rad + a * (in.rotation_rad - in0.rotation_rad)};
    if (!substep(m, s, iq, contacts, h, reg)) return false;
  }
  return true;
}

// The farthest a node moves in a plausible step from a start at rest length (rod.h,
// rod_step): the hand's advance plus h · ε_y · c, c² = EA/(ρA) the largest over the edges, ρA lumped from the
// heavier end node's mass.
double plausible_motion(const RodModel& m, const RodInput& in, const RodInput& in0) {
  double c2 = 0.0;
  for (size_t e = 0; e < m.EA.size(); ++e) {
    const double rho_a = std::max(m.mass[e], m.mass[e + 1]) / m.rest_length[e];
    if (rho_a > 0.0) c2 = std::max(c2, m.EA[e] / rho_a);
  }
  return std::abs(in.insertion_m - in0.insertion_m) + m.dt * kMaxElasticStrain * std::sqrt(c2);
}

// (x, backup) => bool: no node farther than `bound` from where the step started.
bool moved_at_most(const RodState& s, double bound) {
  const RodWorkspace& w = *s.work;
  for (size_t k = 0; k < s.x.size(); ++k)
    if (!((s.x[k] - w.bx[k]).squaredNorm() <= bound * bound)) return false;
  return true;
}

// (backup) => the start configuration's own stretch Σ_e | |x_{e+1} − x_e| − |ē_e| | (m),
// which its stretch stiffness releases within the step (rod.h, rod_step).
double start_stretch(const RodModel& m, const RodState& s) {
  const RodWorkspace& w = *s.work;
  double excess = 0.0;
  for (size_t e = 0; e + 1 < w.bx.size(); ++e) excess += std::abs((w.bx[e + 1] - w.bx[e]).norm() - m.rest_length[e]);
  return excess;
}

}  // namespace

void rod_step(const RodModel& m, RodState& s, const RodInput& input_raw, const ContactSet* contacts) {
  RodInput in{clamp_insertion(m, input_raw.insertion_m),
              std::isfinite(input_raw.rotation_rad) ? input_raw.rotation_rad : s.input.rotation_rad};
  const double bound = plausible_motion(m, in, s.input);
  double stretch = -1.0;  // start_stretch, computed when first needed
  const auto plausible = [&]() {
    if (moved_at_most(s, bound)) return true;
    if (stretch < 0.0) stretch = start_stretch(m, s);
    return stretch > 0.0 && moved_at_most(s, bound + stretch);
  };
  backup(s);
  ++s.counters.steps;
  for (int k = 0; k <= m.max_substep_halvings; ++k) {
    if (integrate(m, s, in, contacts, k, 0.0) && plausible()) {
      if (k > 0) ++s.counters.substep_retries;
      return;
    }
    restore(s);
  }
  // Last resort: diagonal regularisation (extra damping), counted.
  ++s.counters.substep_retries;
  for (double reg = 1e-6; reg < 1e3; reg *= 10.0) {
    if (integrate(m, s, in, contacts, m.max_substep_halvings, reg) && plausible()) {
      ++s.counters.regularised;
      return;
    }
    restore(s);
  }
  // Never produce a NaN nor an implausible motion: keep the previous configuration, at rest.
  ++s.counters.nonfinite_guards;
  std::fill(s.v.begin(), s.v.end(), Vec3::Zero());
  std::fill(s.omega.begin(), s.omega.end(), 0.0);
  s.time += m.dt;
}

void predict_tip_path(const RodModel& m, const RodState& live, RodState& scratch, const RodInput& rate,
                      const ContactSet* contacts, std::span<Vec3> tip_path) {
  scratch = live;
  const RodInput start = live.input;
  for (size_t k = 0; k < tip_path.size(); ++k) {
    const double tk = static_cast<double>(k + 1) * m.dt;
    rod_step(m, scratch, {start.insertion_m + rate.insertion_m * tk, start.rotation_rad + rate.rotation_rad * tk},
             contacts);
    tip_path[k] = scratch.x.back();
  }
}

}  // namespace endo::guidewire
