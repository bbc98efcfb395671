#include "engine/state.h"

#include <string_view>
#include <type_traits>

#include "engine/binary_io.h"

namespace endo {

State make_state(const Model& model, const Input& initial) {
  State s;
  const int n = model.rod.n_nodes;
  s.rod = guidewire::make_rod_state(model.rod, guidewire::RodInput{initial.insertion_m, initial.rotation_rad});
  s.proxies.assign(static_cast<size_t>(n), contact::Proxy{});
  s.tracked.assign(static_cast<size_t>(n), 0);
  s.wall_contacts.assign(static_cast<size_t>(n), contact::WallContact{});
  s.in_contact.assign(static_cast<size_t>(n), 0);
  s.contacts.resize(n);
  s.friction.assign(static_cast<size_t>(n), Eigen::Vector3d::Zero());
  s.spin_torque.assign(static_cast<size_t>(model.rod.n_edges()), 0.0);
  s.input = initial;
  s.rod_start = s.rod;  // sizes the scratch copies once
  s.proxies_start = s.proxies;
  s.tracked_start = s.tracked;
  s.in_contact_start = s.in_contact;
  s.wall_contacts_start = s.wall_contacts;
  s.contacts_predicted.resize(n);
  s.contacts_corrected.resize(n);
  s.contacts_corrected.normal_load.assign(static_cast<size_t>(n), 0.0);
  return s;
}

namespace {

template <class T>
std::uint64_t hash_bytes(const T* data, std::size_t count, std::uint64_t h) noexcept {
  static_assert(std::is_trivially_copyable_v<T>);
  return fnv1a64(std::string_view(reinterpret_cast<const char*>(data), count * sizeof(T)), h);
}

template <class T>
std::uint64_t hash_vector(const std::vector<T>& v, std::uint64_t h) noexcept {
  return hash_bytes(v.data(), v.size(), h);
}

// Proxies and wall contacts hold padding; hash their fields, not their bytes.
// A proxy's ball_facet (a search hint that changes no result) and its
// diagnostics (hops, casts, cast_from, counts) are left out.
std::uint64_t hash_proxy(const contact::Proxy& p, std::uint64_t h) noexcept {
  h = hash_bytes(p.ssp.data(), 3, h);
  h = hash_bytes(p.hip.data(), 3, h);
  const int ints[5] = {static_cast<int>(p.kind), p.element, p.facet, p.vertices[0], p.vertices[1]};
  h = hash_bytes(ints, 5, h);
  h = hash_bytes(&p.vertices[2], 1, h);
  h = hash_bytes(p.weights.data(), 3, h);
  h = hash_bytes(p.normal.data(), 3, h);
  h = hash_bytes(&p.penetration, 1, h);
  h = hash_bytes(p.ball_center.data(), 3, h);
  return hash_bytes(&p.ball_radius, 1, h);
}

}  // namespace

std::uint64_t state_digest(const State& s) noexcept {
  std::uint64_t h = 14695981039346656037ull;
  const guidewire::RodState& r = s.rod;
  for (const auto& x : r.x) h = hash_bytes(x.data(), 3, h);
  for (const auto& v : r.v) h = hash_bytes(v.data(), 3, h);
  h = hash_vector(r.theta, h);
  h = hash_vector(r.omega, h);
  for (const auto& d : r.d1) h = hash_bytes(d.data(), 3, h);
  for (const auto& t : r.tangent) h = hash_bytes(t.data(), 3, h);
  h = hash_vector(r.ref_twist, h);
  h = hash_vector(r.kappa_release, h);
  for (const auto& p : s.proxies) h = hash_proxy(p, h);
  h = hash_vector(s.tracked, h);
  h = hash_vector(s.in_contact, h);
  for (const auto& f : s.contacts.force) h = hash_bytes(f.data(), 3, h);
  for (const auto& k : s.contacts.stiffness) h = hash_bytes(k.data(), 9, h);
  for (const auto& n : s.contacts.normal) h = hash_bytes(n.data(), 3, h);
  for (const auto& f : s.friction) h = hash_bytes(f.data(), 3, h);
  h = hash_vector(s.spin_torque, h);
  const double scalars[3] = {s.input.insertion_m, s.input.rotation_rad, s.time};
  h = hash_bytes(scalars, 3, h);
  return hash_bytes(&s.steps, 1, h);
}

}  // namespace endo
