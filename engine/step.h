// endo::step — one fixed haptic step (DESIGN.md "One haptic step"), composed
// like MuJoCo's mj_step from stages that each say what they read and write:
//
//   (a) rod        (rod, contacts, input)          => rod         implicit Euler with the
//                  contact springs of the previous step in the system matrix
//   (b) collision  (rod.x, proxies)                => proxies     HIP = node position;
//                  topology walk, broad phase only for first contact / release /
//                  relocalisation (proxy.h, seed 1 III.A)
//   (c) wall       (proxies, wall)                 => wall_contacts, contacts
//                  bisection of the coupling spring against the wall (wall_response.h)
//   (d) feedback   (contacts, rod.v)               => friction, axial force, torque
//   (e) grading    (rod tip, centerline lookup)    => tip grade (seed 0 eq. 4)
//
// Contact springs (c → next a). Per tracked node in contact, with SSP s, HIP x,
// contact direction n (into the wall), penetration p = |x − s|, coupling
// stiffness k_c and the wall's tangent stiffness k_t = f_w'(δ*) at the
// bisection's equilibrium (k_w for the linear network, k_w·exp(βδ*/t) for the
// Fung law of wall_response.h), the coupling spring and the wall are in series:
//   k_eff = k_c k_t / (k_c + k_t)   (springs in series),
//   force f = contact_response's force on the HIP (= −f_w(δ*) n plus the
//   envelope terms of wall_response.h, ≈ k_eff (s − x) for a linear wall),
//   stiffness block K = −∂f/∂x ≈ k_eff n nᵀ (the SSP slides with the HIP
//   tangentially, so only the normal direction is stiff),
//   wall normal −n (into the lumen) for the rod's regularised Coulomb friction.
// Nodes still inside the introducer sheath are prescribed by the sheath and
// are not tracked (their proxies start when they pass the entry point).
// The rod nodes are the wire's centreline: contact is with the lumen surface
// itself, not offset by the wire radius.
//
// Feedback for a coaxial device (definition): the resultant of the wall loads
// on the wire (contact forces f_k plus the friction f_t,k the next rod step
// applies, rod.h's law at the current velocities) carried to the proximal end,
//   axial force  F_ax = −Σ_k (f_k + f_t,k)·d           (N; > 0 pushes the hand back)
//   torque       τ    = −[Σ_k ((x_k − e) × (f_k + f_t,k))·d + Σ_e τ_e (t_e·d)]   (N·m)
// with d the entry direction, e the entry point and τ_e the spin friction
// torque on edge e (tangent t_e); τ > 0 resists a positive rotation. This is
// the quasi-static sheath reaction (the wire's inertia and damping excluded).
//
// A tracked node whose HIP lies farther behind the wall (its SSP) than
// kMaxPenetrationFraction × the lumen's bounding diagonal is a proxy fault:
// the HIP is far outside the anatomy (a teleported node, a diverging rod),
// there is no surface point its proxy can meaningfully be relocalised to, and
// coupling it to the nearest one would put k_c × an arbitrary distance on the
// wire. Its contact is dropped (zero force from that node), the fault counted
// in State::faults.proxy_faults every step it lasts, and the contact resumes
// when the HIP comes back. (Real contacts stay far below: the tip of a wire
// buckled 4 mm against a capped vessel with the default soft wall reaches
// ~9 mm, 3 % of the small test phantom's 0.28 m diagonal.)
//
// step allocates nothing, throws nothing, does no I/O and reads no clock; the
// same Model, State and Input give bit-identical results. Non-finite input or
// state: the fault is counted, the contact set cleared and zero force output.
// A step the rod rejects (rod_step's non-finite guard: every substep and
// regularisation failed, the rod kept its configuration at rest) is a fault
// too (State::faults.rod_rejected): zero force, Output::fault, no contact
// count, and the contact set, friction and in-contact flags cleared, so the
// rejected loads are neither reported nor applied again; the next step
// integrates the rod free of contact and rebuilds the contacts from where it
// then is (the tip grade is still reported).
#pragma once

#include <cstdint>

#include "engine/anatomy/grading.h"
#include "engine/model.h"
#include "engine/state.h"

namespace endo {

inline constexpr double kMaxPenetrationFraction = 0.1;   // of SpaceBoxes::scale (see above)

struct Output {
  double axial_force_N = 0.0;
  double torque_Nm = 0.0;
  Eigen::Vector3d tip_position = Eigen::Vector3d::Zero();
  anatomy::Grade tip_grade = anatomy::Grade::Outside;
  double tip_radial_distance = 0.0;    // d of seed 0 eq. 4 (m)
  int tip_branch = -1;                 // nearest centerline branch of the tip
  double tip_arclength = 0.0;          // centerline arclength of the tip's nearest point (m)
  int contact_count = 0;               // tracked nodes in contact with the wall
  bool fault = false;                  // this step: zero force, see State::faults
};

Output step(const Model& model, State& state, const Input& input) noexcept;

}  // namespace endo
