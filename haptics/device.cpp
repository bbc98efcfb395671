#include "haptics/device.h"

namespace endo::haptics {

// Force and stiffness limits: CHAI3D's device specs as quoted in
// VERIFICATION.md G. Workspace and damping are left 0 ("not specified") where
// VERIFICATION.md gives no figure; fill them from the vendor's data sheet.
DeviceSpec novint_falcon_spec() {
  DeviceSpec s;
  s.name = "Novint Falcon";
  s.kind = DeviceKind::Stylus3Dof;
  s.max_force_n = 8.0;
  s.max_stiffness_n_per_m = 3000.0;
  s.sensed = kDofX | kDofY | kDofZ | kDofButtons;
  s.actuated = kDofX | kDofY | kDofZ;
  return s;
}

DeviceSpec phantom_touch_spec() {
  DeviceSpec s;
  s.name = "3D Systems Phantom Touch";
  s.kind = DeviceKind::Stylus3Dof;
  s.max_force_n = 3.3;
  s.max_stiffness_n_per_m = 400.0;
  s.sensed = kDofX | kDofY | kDofZ | kDofButtons;
  s.actuated = kDofX | kDofY | kDofZ;
  s.native_units = "OpenHaptics: mm, N, N/mm (converted by the driver)";
  return s;
}

DeviceSpec omega3_spec() {
  DeviceSpec s;
  s.name = "Force Dimension omega.3";
  s.kind = DeviceKind::Stylus3Dof;
  s.max_force_n = 12.0;
  s.max_stiffness_n_per_m = 5000.0;
  s.sensed = kDofX | kDofY | kDofZ | kDofButtons;
  s.actuated = kDofX | kDofY | kDofZ;
  return s;
}

// Our own virtual coaxial device (the spec the scripted, replay and UDP
// drivers carry when no hardware spec is given). Stiffness bound: the exact
// sampled-data limit of VERIFICATION.md G at T = 1 ms (m = 0.1 kg, b = 1 N·s/m)
// is 2003.3 N/m; we advertise 2000 N/m.
DeviceSpec coaxial_device_spec() {
  DeviceSpec s;
  s.name = "virtual coaxial 2-DOF";
  s.kind = DeviceKind::Coaxial2Dof;
  s.max_force_n = 5.0;
  s.max_torque_nm = 0.02;
  s.max_stiffness_n_per_m = 2000.0;
  s.max_damping_n_s_per_m = 1.0;
  s.workspace.insertion_min_m = 0.0;
  s.workspace.insertion_max_m = 0.2;
  s.sensed = kDofInsertion | kDofRotation | kDofButtons;
  s.actuated = kDofInsertion | kDofRotation;
  return s;
}

}  // namespace endo::haptics
