#include "engine/state.h"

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
  return s;
}

}  // namespace endo
