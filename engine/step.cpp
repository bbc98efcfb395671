#include "engine/step.h"

#include <algorithm>
#include <cmath>
#include <utility>

namespace endo {

namespace {

using Eigen::Vector3d;

bool finite(const Input& in) { return std::isfinite(in.insertion_m) && std::isfinite(in.rotation_rad); }

// (rod) => nothing: every node position and velocity finite.
bool rod_finite(const guidewire::RodState& rod) {
  for (size_t k = 0; k < rod.x.size(); ++k)
    if (!rod.x[k].allFinite() || !rod.v[k].allFinite()) return false;
  return true;
}

void drop_contact(State& s, size_t k) {
  s.in_contact[k] = 0;
  s.wall_contacts[k] = contact::WallContact{};
}

// (proxies, wall) => wall_contacts, contacts: the wall response of node k and its
// contact spring for the next rod step (see step.h). Returns true in contact.
bool wall_stage(const Model& m, State& s, size_t k, guidewire::ContactSet& cs) {
  const contact::Proxy& p = s.proxies[k];
  if (p.kind == contact::ElementKind::Free || !(p.penetration > 0.0)) {
    drop_contact(s, k);
    return false;
  }
  contact::WallContact& wc = s.wall_contacts[k];
  const Vector3d f = contact::contact_response(m.wall, m.anatomy->topology, p, m.coupling_stiffness,
                                               m.params.wall_law, m.params.bisection, wc,
                                               m.contact_offset() ? &m.contact_surface.vertices : nullptr);
  if (!wc.converged) ++s.faults.bisection_unconverged;
  if (!f.allFinite()) {
    ++s.faults.nonfinite_state;
    drop_contact(s, k);
    return false;
  }
  cs.force[k] = f;
  cs.stiffness[k] = contact::contact_stiffness(m.wall, m.anatomy->topology, p, wc, f, m.coupling_stiffness,
                                               m.params.wall_law, m.contact_vertices());
  cs.normal[k] = -p.normal;  // rod.h: from the wall into the lumen (p.normal: into the wall)
  s.in_contact[k] = 1;
  return true;
}

// (b, c) (rod.x, proxies, wall) => proxies, tracked, wall_contacts, in_contact, cs:
// every tracked node's proxy and contact spring (step.h). Returns the contact count.
// The collision data of the step's start are in the *_start arrays
// (begin_collision): each node's proxy is copied from there and updated in
// place, and every node's wall contact is written afresh (drop_contact or
// contact_response), so the start data survive for the contact correction.
int collide(const Model& m, State& s, int held, guidewire::ContactSet& cs) {
  const anatomy::AnatomyModel& a = *m.anatomy;
  // The proxies' surface (step.h "Wire radius"): the lumen offset by r_w, or the lumen itself when off.
  const std::vector<anatomy::Vec3>& surface = m.contact_vertices();
  const contact::SpaceBoxes& surface_boxes = m.contact_boxes();
  cs.clear();
  int contacts = 0;
  const double max_penetration = kMaxPenetrationFraction * m.boxes.scale;
  for (size_t k = 0; k < s.proxies.size(); ++k) {
    s.proxies[k] = s.proxies_start[k];
    s.tracked[k] = s.tracked_start[k];
    if (static_cast<int>(k) < held) {  // in the sheath: prescribed, not tracked
      s.tracked[k] = 0;
      drop_contact(s, k);
      continue;
    }
    const Vector3d& hip = s.rod.x[k];
    contact::Proxy& p = s.proxies[k];
    if (!s.tracked[k]) {  // first contact with the anatomy: place from scratch (broad phase)
      if (!contact::place_proxy(a.topology, surface, surface_boxes, p, hip)) {
        ++s.faults.proxy_faults;
        drop_contact(s, k);
        continue;
      }
      s.tracked[k] = 1;
    } else {
      const contact::ProxyStatus st =
          contact::update_proxy(a.topology, surface, surface_boxes, p, hip, m.params.proxy);
      if (st == contact::ProxyStatus::Fault) {
        ++s.faults.proxy_faults;
        drop_contact(s, k);
        continue;
      }
      if (st == contact::ProxyStatus::Relocalised) ++s.faults.relocalisations;
    }
    if (p.kind != contact::ElementKind::Free && p.penetration > max_penetration) {
      ++s.faults.proxy_faults;  // HIP far outside the anatomy (step.h)
      drop_contact(s, k);
      continue;
    }
    contacts += wall_stage(m, s, k, cs) ? 1 : 0;
  }

  return contacts;
}

// The collision stage's data at the start of the step move to the *_start
// arrays (vector swaps: no copy, no allocation); collide() reads the proxies
// and tracked flags from there and rewrites every entry of the live arrays.
void begin_collision(State& s) {
  std::swap(s.proxies, s.proxies_start);
  std::swap(s.tracked, s.tracked_start);
  std::swap(s.in_contact, s.in_contact_start);
  std::swap(s.wall_contacts, s.wall_contacts_start);
  s.faults_start = s.faults;
}

// Back to the start of the step (the contact correction redoes it): the start
// data return to the live arrays, as before begin_collision.
void restore_collision_state(State& s) {
  std::swap(s.proxies, s.proxies_start);
  std::swap(s.tracked, s.tracked_start);
  std::swap(s.in_contact, s.in_contact_start);
  std::swap(s.wall_contacts, s.wall_contacts_start);
  s.faults = s.faults_start;
}

// Residual of the loaded contact model at the step's end x̃: the contact force
// there, f̃ (contacts_predicted), against what the loaded linearisation about the
// start x₀ predicted, f₀ − K₀ (x̃ − x₀) (zero for a node not loaded). Only nodes in
// contact at x̃ count (a node that left the wall leaves its loaded spring as it
// was). A node free at x₀ (a new contact: the active-set change) counts with the
// whole residual r, |r| = |f̃|; a node in contact at both ends with r split along
// its loaded lumen normal n₀ and across it: |n₀·r| against the tolerance, the
// tangential part against the larger of the tolerance and |f̃|/2 (step.h,
// "Which residual").
bool needs_correction(const Model& m, const State& s) {
  const double tol = kContactCorrectionTolerance * m.coupling_stiffness;
  for (size_t k = 0; k < s.in_contact.size(); ++k) {
    if (!s.in_contact[k]) continue;
    const Vector3d r = s.contacts_predicted.force[k] -
                       (s.contacts.force[k] - s.contacts.stiffness[k] * (s.rod.x[k] - s.rod_start.x[k]));
    const Vector3d& n0 = s.contacts.normal[k];
    const bool loaded = s.in_contact_start[k] && n0.squaredNorm() > 0.0;
    if (!loaded) {
      if (r.squaredNorm() > tol * tol) return true;
      continue;
    }
    const double rn = n0.dot(r);
    const double rt = std::sqrt(std::max(0.0, r.squaredNorm() - rn * rn));
    if (std::abs(rn) > tol || rt > std::max(tol, 0.5 * s.contacts_predicted.force[k].norm())) return true;
  }
  return false;
}

// The contact set linearised at x̃ and carried back to the start x₀ of the step,
// where rod_step evaluates it: f(x) ≈ f̃ − K̃ (x − x̃) = [f̃ + K̃ (x̃ − x₀)] − K̃ (x − x₀);
// its friction load the normal force at x̃, |f̃·n|. Nodes not in contact at x̃ keep
// the loaded entry.
void build_corrected_contacts(State& s) {
  guidewire::ContactSet& c = s.contacts_corrected;
  for (size_t k = 0; k < s.in_contact.size(); ++k) {
    if (s.in_contact[k]) {
      const Vector3d& f = s.contacts_predicted.force[k];
      const Eigen::Matrix3d& K = s.contacts_predicted.stiffness[k];
      c.force[k] = f + K * (s.rod.x[k] - s.rod_start.x[k]);
      c.stiffness[k] = K;
      c.normal[k] = s.contacts_predicted.normal[k];
      c.normal_load[k] = std::abs(f.dot(c.normal[k]));
    } else {
      c.force[k] = s.contacts.force[k];
      c.stiffness[k] = s.contacts.stiffness[k];
      c.normal[k] = s.contacts.normal[k];
      c.normal_load[k] = std::abs(c.force[k].dot(c.normal[k]));
    }
  }
}

// (contacts, rod.v) => friction, spin_torque: rod.h's regularised Coulomb law, the
// forces the next rod step applies (rod_step forms them from the same data).
void friction_stage(const Model& m, State& s) {
  const guidewire::RodModel& r = m.rod;
  const double vs = r.friction_velocity;
  std::fill(s.spin_torque.begin(), s.spin_torque.end(), 0.0);
  const size_t N = s.friction.size(), Ne = s.spin_torque.size();
  for (size_t k = 0; k < N; ++k) {
    s.friction[k].setZero();
    const Vector3d& nrm = s.contacts.normal[k];
    if (!(r.friction_mu > 0.0) || nrm.squaredNorm() == 0.0) continue;
    const double mu_fn = r.friction_mu * std::abs(s.contacts.force[k].dot(nrm));
    const Vector3d vt = s.rod.v[k] - nrm.dot(s.rod.v[k]) * nrm;
    s.friction[k] = -mu_fn * vt / std::sqrt(vt.squaredNorm() + vs * vs);
    for (int side = 0; side < 2; ++side) {
      if ((side == 0 && k == 0) || (side == 1 && k == Ne)) continue;
      const size_t e = side == 0 ? k - 1 : k;
      const double rad = r.radius[e];
      const double vsurf = rad * s.rod.omega[e];
      s.spin_torque[e] += -guidewire::spin_friction_share(k, Ne) * mu_fn * rad * vsurf / std::sqrt(vsurf * vsurf + vs * vs);
    }
  }
}

// Fault: zero force to the device, and no contact set (nor friction) left for the
// next rod step, so a contact set that made the rod fail cannot make it fail again.
void grading_stage(const Model& m, const State& s, Output& out);

void zero_forces(State& s, Output& out) {
  s.contacts.clear();
  for (size_t k = 0; k < s.in_contact.size(); ++k) drop_contact(s, k);
  std::fill(s.friction.begin(), s.friction.end(), Vector3d::Zero());
  std::fill(s.spin_torque.begin(), s.spin_torque.end(), 0.0);
  out.axial_force_N = 0.0;
  out.torque_Nm = 0.0;
  out.contact_count = 0;
  out.fault = true;
}

}  // namespace

Output step(const Model& m, State& s, const Input& in) noexcept {
  Output out;
  if (!finite(in)) {
    ++s.faults.nonfinite_input;
    zero_forces(s, out);
    return out;
  }

  // (a) (rod, contacts, input) => rod: implicit Euler, contact springs in the matrix.
  const std::int64_t guards = s.rod.counters.nonfinite_guards;
  s.rod_start = s.rod;  // no allocation: same sizes
  guidewire::rod_step(m.rod, s.rod, guidewire::RodInput{in.insertion_m, in.rotation_rad}, &s.contacts);
  s.input = in;
  s.time += m.params.dt;
  ++s.steps;
  if (!rod_finite(s.rod)) {
    ++s.faults.nonfinite_state;
    zero_forces(s, out);
    return out;
  }
  if (s.rod.counters.nonfinite_guards != guards) {
    // The rod rejected the step (kept its configuration, at rest): its contact
    // loads are not valid for this configuration. Zero force, no contact set:
    // the next step integrates the rod free of contact and the collision stage
    // rebuilds the contacts from where it then is.
    ++s.faults.rod_rejected;
    zero_forces(s, out);
    grading_stage(m, s, out);
    return out;
  }

  // (b, c) (rod.x, proxies, wall) => proxies, wall_contacts, contacts_predicted:
  // the contacts where the step put the rod.
  const int held = guidewire::sheath_held_nodes(m.rod, guidewire::clamp_insertion(m.rod, in.insertion_m));
  begin_collision(s);
  int contacts = collide(m, s, held, s.contacts_predicted);

  // Contact correction (step.h): where the contact set the rod step loaded
  // mispredicts the contacts at the step's end by more than the tolerance, the
  // step is redone from its start with the contacts linearised at that end.
  if (needs_correction(m, s)) {
    ++s.corrections;
    build_corrected_contacts(s);
    restore_collision_state(s);
    s.rod = s.rod_start;
    const std::int64_t guards2 = s.rod.counters.nonfinite_guards;
    guidewire::rod_step(m.rod, s.rod, guidewire::RodInput{in.insertion_m, in.rotation_rad}, &s.contacts_corrected);
    if (!rod_finite(s.rod)) {
      ++s.faults.nonfinite_state;
      zero_forces(s, out);
      return out;
    }
    if (s.rod.counters.nonfinite_guards != guards2) {
      ++s.faults.rod_rejected;
      zero_forces(s, out);
      grading_stage(m, s, out);
      return out;
    }
    begin_collision(s);
    contacts = collide(m, s, held, s.contacts_predicted);
  }
  std::swap(s.contacts, s.contacts_predicted);  // the next step's loaded set (no allocation)

  // (d) (contacts, rod.v) => friction, feedback.
  friction_stage(m, s);
  const Vector3d d = m.rod.entry_direction, e = m.rod.entry_point;
  double axial = 0.0, moment = 0.0;
  for (size_t k = 0; k < s.proxies.size(); ++k) {
    if (!s.in_contact[k]) continue;
    const Vector3d f = s.contacts.force[k] + s.friction[k];
    axial += f.dot(d);
    moment += (s.rod.x[k] - e).cross(f).dot(d);
  }
  for (size_t ed = 0; ed < s.spin_torque.size(); ++ed) {
    if (s.spin_torque[ed] == 0.0) continue;
    const Vector3d t = (s.rod.x[ed + 1] - s.rod.x[ed]).normalized();
    moment += s.spin_torque[ed] * t.dot(d);
  }
  out.axial_force_N = -axial;
  out.torque_Nm = -moment;
  out.contact_count = contacts;
  if (!std::isfinite(out.axial_force_N) || !std::isfinite(out.torque_Nm)) {
    ++s.faults.nonfinite_state;
    zero_forces(s, out);
  }

  grading_stage(m, s, out);
  return out;
}

namespace {

// (e) (rod tip, centerline) => grade (seed 0 eq. 4: radial distance d from the
// nearest centerline point against its curvature-weighted thresholds).
void grading_stage(const Model& m, const State& s, Output& out) {
  const anatomy::AnatomyModel& a = *m.anatomy;
  out.tip_position = s.rod.x.back();
  const anatomy::CenterlineLookup::Nearest np = a.centerline_lookup->nearest(out.tip_position);
  out.tip_radial_distance = np.distance;
  out.tip_branch = np.branch;
  out.tip_grade = anatomy::grade(a.grading, np.distance, np.radius, np.curvature);
  if (np.branch >= 0) {
    const auto& pts = a.centerline.branches[static_cast<size_t>(np.branch)].points;
    const size_t i = static_cast<size_t>(np.segment);
    const double s0 = pts[i].arclength, s1 = i + 1 < pts.size() ? pts[i + 1].arclength : s0;
    out.tip_arclength = s0 + np.t * (s1 - s0);
  }
}

}  // namespace

}  // namespace endo
