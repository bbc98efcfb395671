// The wall's response to a contact and the feedback force (seed 1 IV, issue 4
// item 4).
//
// Contact on a facet pushes its three vertices, with the SSP's barycentric
// weights w, into the tetrahedral spring network of the wall (wall.h,
// springs.h). For the 1 ms step the network is condensed at bake time onto
// the lumen surface (static condensation; Guyan 1965, "Reduction of stiffness
// and mass matrices", AIAA J 3(2)): of K⁻¹, K the linearised network (tangent
// stiffness at rest, springs plus tethers), it keeps the 3×3 compliance blocks
// C_ii of every lumen vertex and C_ij of every lumen edge. These lie on K's
// own sparsity pattern (a lumen edge is a spring), so they come exactly from
// the selected inverse of K (selected_inverse.h: one sparse factorisation and
// the Takahashi recurrence), not from a solve per vertex.
// With ν_i the angle-weighted normal of lumen vertex i, a contact at weights w
// sees the point compliance
//     c(w) = Σ_ij w_i w_j a_ij,   a_ij = ν_iᵀ C_ij ν_j,     k_w = 1/c  (N/m)
// (the load w_j F ν_j at each vertex, the displacement read back along ν_i with
// the same weights: reciprocity makes this the work-conjugate point
// stiffness). It depends on the SSP's place only, continuously across edges.
//
// Strain stiffening of arterial wall (Fung 1967, "Elasticity of soft tissues in
// simple elongation", Am J Physiol 213(6):1532; exponential laws for arteries:
// Fung, Fronek & Patitucci 1979, Am J Physiol 237:H620): the tangent stiffness
// grows as k(ε) = k_w · exp(β ε) with the local strain ε = δ/t (t the wall
// thickness at the contact, interpolated with w), so the reaction is
//     f_w(δ) = k_w · (t/β) · (exp(β δ / t) − 1)     (β → 0: k_w δ).
// β is a tissue parameter of the scenario (0 = the linear spring network).
//
// Feedback (seed 1 IV, the bisection method): the coupling spring HIP–SSP of
// stiffness k_c and the wall are in series. With penetration p = |HIP − SSP|
// along the contact direction n and wall displacement δ of the contact point,
//     f_c(δ) = k_c (p − δ)   (decreasing),   f_w(δ)   (increasing, f_w(0) = 0),
// the equilibrium δ* ∈ [0, p] is found by bisection of f_c − f_w on the bracket
// [0, p] (bounded iterations, tolerance a parameter). Linear closed form:
// δ* = k_c p/(k_c + k_w).
//
// Force on the HIP (the device): F = −∇_h E of the series energy
//     E(h) = min_δ ½ k_c (p − δ)² + W(δ; k_w(s), t(s)),  W = ∫₀^δ f_w,
// s = SSP(h), so that the rendered field is conservative (a stiffness that
// varies along the wall would otherwise pump energy around closed loops):
//     F = −f_w(δ*) n − (∂W/∂k_w ∇k_w + ∂W/∂t ∇t) projected by ∂s/∂h
// (envelope theorem; ∇_h p = n because s is the nearest point; ∂s/∂h is the
// facet's tangent projector, the edge's direction e eᵀ, or 0 on a vertex).
// ∂W/∂k_w = W/k_w; for the exponential law, with τ = t/β and x = δ/τ,
// W = k_w (τ² expm1(x) − τ δ) and ∂W/∂t = (k_w/β)(2τ expm1(x) − δ (eˣ + 1)).
//
// The displacement of the contact facet's vertices, u_i = (δ*/c) Σ_j w_j C_ij ν_j
// (the linear shape scaled to the equilibrium depth), goes into a WallContact
// the renderer reads.
//
// condense_wall allocates and may throw (bake time); everything else is
// allocation-free, exception-free and deterministic.
#pragma once

#include <array>
#include <vector>

#include "engine/anatomy/topology.h"
#include "engine/anatomy/wall.h"
#include "engine/contact/geometry.h"
#include "engine/contact/proxy.h"

namespace endo::contact {

struct CondensedWall {
  int lumen_vertex_count = 0;
  std::vector<Mat3> vertex_compliance;  // C_ii (m/N), per lumen vertex
  // Per lumen-surface edge e = {a, b} (a < b, Topology numbering): C_ab, the
  // displacement of a per unit force at b (C_ba = C_abᵀ by reciprocity).
  std::vector<Mat3> edge_compliance;
  std::vector<double> thickness;  // wall thickness per lumen vertex (m)
  std::vector<Vec3> vertex_position;          // rest lumen vertices (m)
  std::vector<Vec3> vertex_normal;            // ν_i, angle-weighted, unit
  std::vector<double> vertex_normal_compliance;  // a_ii = ν_iᵀ C_ii ν_i (m/N)
  std::vector<double> edge_normal_compliance;    // a_ab = ν_aᵀ C_ab ν_b per edge (m/N)
};

// Condenses `wall` onto its lumen surface (whose topology is `lumen`). Throws
// InputError when the wall's lumen does not match the topology or the
// linearised network is singular (e.g. no tethers: rigid-body modes).
CondensedWall condense_wall(const anatomy::WallMesh& wall, const anatomy::Topology& lumen);

struct WallLaw {
  double beta = 0.0;  // Fung-type stiffening exponent on ε = δ/t (dimensionless, ≥ 0)
};

struct BisectionParams {
  // Stop when the bracket is below this × its upper end (≈ relative error of
  // δ* and of the force); 1e-6 is 1 µN at 1 N, 20 halvings.
  double relative_tolerance = 1e-6;
  int max_iterations = 64;
};

// Point compliance c(w) = Σ_ij w_i w_j a_ij (m/N) of facet f at weights w.
double contact_compliance(const CondensedWall& wall, const anatomy::Topology& lumen, int facet,
                          const std::array<double, 3>& weights);

// Stored wall energy W(δ) = ∫₀^δ f_w (J).
double wall_energy(double k_w, double thickness, const WallLaw& law, double delta);

// Wall reaction f_w(δ) (N) of stiffness k_w and thickness t under law.
double wall_reaction(double k_w, double thickness, const WallLaw& law, double delta);

struct BisectionResult {
  double delta = 0.0;  // equilibrium wall displacement (m)
  double force = 0.0;  // f_w(δ*) (= k_c (p − δ*) at the equilibrium) (N)
  int iterations = 0;
  bool converged = false;  // bracket below tolerance within max_iterations
};

// Bisection on [0, p] of k_c (p − δ) − f_w(δ). p ≤ 0 or non-finite input:
// zero result, converged = (p == 0).
BisectionResult bisect_contact(double k_c, double penetration, double k_w, double thickness, const WallLaw& law,
                               const BisectionParams& params = {});

// Per contact, what the renderer and the step read.
struct WallContact {
  int facet = -1;
  std::array<int, 3> vertices{-1, -1, -1};
  std::array<double, 3> weights{};
  std::array<Vec3, 3> displacement{Vec3::Zero(), Vec3::Zero(), Vec3::Zero()};  // m
  Vec3 normal = Vec3::Zero();
  // Where the wire touches the wall: the point of the rest lumen facet at the
  // weights, moved by the wall displacement there, Σ_i w_i (x_i + u_i) (m).
  // With the offset contact surface (offset_lumen.h) the SSP is the wire's
  // centre, r_w inside the lumen; this is the wall point under its surface.
  Vec3 point = Vec3::Zero();
  double delta = 0.0;           // wall displacement at the contact point (m)
  double wall_stiffness = 0.0;  // k_w (N/m)
  Vec3 force = Vec3::Zero();    // on the HIP / device (N)
  int iterations = 0;
  bool converged = false;
};

// The wall response and feedback force of a proxy in contact (Facet, Edge or
// Vertex element): fills `out` and returns the force on the HIP (zero when the
// proxy is free, has no penetration, or the response is not finite).
// `surface`: the vertices of the surface the proxy moves on, when that is not
// the rest lumen (wall.vertex_position) itself but the wire's offset contact
// surface (offset_lumen.h, same topology): the SSP's weights, hence the
// gradients of k_w(s) and t(s) in the tangential force, are on its facets.
Vec3 contact_response(const CondensedWall& wall, const anatomy::Topology& lumen, const Proxy& proxy, double k_c,
                      const WallLaw& law, const BisectionParams& params, WallContact& out,
                      const std::vector<anatomy::Vec3>* surface = nullptr);

// The stiffness block K = −∂f/∂x of the contact force f on the HIP x that the
// step loads into the rod's implicit system (step.h "Contact springs"): the
// coupling spring and the wall in series along the contact direction n,
//   k_eff n nᵀ,  k_eff = k_c k_t / (k_c + k_t),  k_t = f_w'(δ*) = k_w exp(βδ*/t)
// (the derivative of wall_reaction: Fung 1967; β = 0: k_w), plus
// contact_curvature_stiffness. `out` is contact_response's result for the
// proxy, f its returned force, `surface` the vertices the proxy moves on.
Mat3 contact_stiffness(const CondensedWall& wall, const anatomy::Topology& lumen, const Proxy& proxy,
                       const WallContact& out, const Vec3& f, double k_c, const WallLaw& law,
                       const std::vector<anatomy::Vec3>& surface);

// The tangential part of the contact stiffness (step.h, "Contact stiffness on
// edges and vertices"). The SSP of a vertex element stays on the vertex while
// the HIP moves within its normal cone, and that of an edge element slides
// along the edge only: f = −F(p) n with n = (x − s)/p, p = |x − s|, so
//   −∂f/∂x = F'(p) n nᵀ + (F/p) (I − n nᵀ)           (vertex)
//   −∂f/∂x = F'(p) n nᵀ + (F/p) (I − n nᵀ − t tᵀ)     (edge, unit tangent t ⟂ n),
// (differentiate f = −F(p) (x − s)/p with s fixed, resp. s the projection of x on
// the edge line: the rotation of the contact normal, the geometric stiffness of a
// point–point / point–line penalty). A facet's SSP follows the HIP tangentially:
// no tangential term. F is the normal force, −f·n ≥ 0. Returns the (F/p) term
// (zero on a facet, when free or without penetration); `surface`: the vertices
// the proxy moves on (its edge's tangent).
Mat3 contact_curvature_stiffness(const anatomy::Topology& lumen, const std::vector<anatomy::Vec3>& surface,
                                 const Proxy& proxy, const Vec3& f);

}  // namespace endo::contact
