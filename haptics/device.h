// Haptic devices behind one interface, in the style of CHAI3D's
// cGenericHapticDevice (open / close / calibrate / read / write /
// enableForces) with an explicit spec (REFERENCES.md "Haptic devices").
//
// Units are SI at this boundary, stated once: metres, radians, newtons,
// newton-metres, seconds. A driver whose source speaks other units (a script in
// mm and degrees, OpenHaptics in mm and N/mm) converts in the driver and says
// so in DeviceSpec::native_units.
//
// Two kinds: a coaxial 2-DOF device (insertion and axial rotation of the wire
// in; axial force and torque out, as endovascular simulators such as Mentice
// VSP and research catheter robots) and a 3-DOF stylus (position in; force
// vector out, as Falcon / Touch / omega.3).
//
// read() and write() are called from the haptic thread every step: they must
// not allocate, lock or throw. open() / calibrate() may throw endo::InputError.
#pragma once

#include <array>
#include <cstdint>
#include <string>

namespace endo::haptics {

enum class DeviceKind : std::uint8_t { Coaxial2Dof = 1, Stylus3Dof = 2 };

// Degrees of freedom, as bit flags for DeviceSpec::sensed / ::actuated.
enum Dof : std::uint32_t {
  kDofInsertion = 1u << 0,  // sensed: insertion depth (m); actuated: axial force (N)
  kDofRotation = 1u << 1,   // sensed: axial rotation (rad); actuated: axial torque (N·m)
  kDofX = 1u << 2,          // stylus position / force components
  kDofY = 1u << 3,
  kDofZ = 1u << 4,
  kDofButtons = 1u << 5,    // user switches (sensed only)
};

struct DeviceWorkspace {
  double insertion_min_m = 0.0;  // coaxial: travel of the insertion axis
  double insertion_max_m = 0.0;
  double radius_m = 0.0;         // stylus: radius of the workspace sphere about the origin
};

struct DeviceSpec {
  std::string name;
  DeviceKind kind = DeviceKind::Coaxial2Dof;
  double max_force_n = 0.0;               // continuous max (axial force, or force-vector norm)
  double max_torque_nm = 0.0;             // coaxial axial torque; 0 when not actuated
  double max_stiffness_n_per_m = 0.0;     // highest stable rendered stiffness at 1 kHz
  double max_damping_n_s_per_m = 0.0;
  DeviceWorkspace workspace;
  std::uint32_t sensed = 0;               // Dof flags
  std::uint32_t actuated = 0;             // Dof flags
  std::string native_units = "SI (m, rad, N, N·m)";  // what the driver converts from
};

// One device sample. Coaxial devices fill insertion/rotation, styli position.
struct DeviceInput {
  double insertion_m = 0.0;
  double rotation_rad = 0.0;
  std::array<double, 3> position_m{0.0, 0.0, 0.0};
  std::uint32_t buttons = 0;
  std::uint64_t sequence = 0;  // driver's sample number (UDP: sender's sequence)
};

// One force command. Coaxial devices use axial force/torque, styli force_n.
struct DeviceForce {
  double axial_force_n = 0.0;
  double torque_nm = 0.0;
  std::array<double, 3> force_n{0.0, 0.0, 0.0};
};

// Fault flags a device reports (DeviceStatus::faults).
enum DeviceFault : std::uint32_t {
  kDeviceNotOpen = 1u << 0,
  kDeviceTimeout = 1u << 1,  // no fresh sample for longer than the driver's timeout
  kDeviceEnded = 1u << 2,    // scripted/replay input ran out (holding the last sample)
};

struct DeviceStatus {
  std::uint32_t faults = 0;
  std::uint64_t samples = 0;         // fresh samples read
  std::uint64_t dropped = 0;         // stale, out-of-order, malformed or corrupt packets
};

class Device {
 public:
  virtual ~Device() = default;
  virtual const DeviceSpec& spec() const noexcept = 0;
  virtual void open() = 0;
  virtual void close() noexcept = 0;
  virtual void calibrate() = 0;
  // Reads the newest sample into `input`. Returns true when it is fresh (a new
  // sample since the previous read); false leaves the last sample in `input`.
  virtual bool read(DeviceInput& input) noexcept = 0;
  // Commands a force (ignored while forces are disabled: the device gets zero).
  virtual void write(const DeviceForce& force) noexcept = 0;
  virtual void enable_forces(bool enabled) noexcept = 0;
  virtual DeviceStatus status() const noexcept = 0;
};

// Specs of the devices named in VERIFICATION.md G (CHAI3D's published
// figures) and of a generic coaxial endovascular device.
DeviceSpec novint_falcon_spec();    // 8 N, 3000 N/m
DeviceSpec phantom_touch_spec();    // 3.3 N, 400 N/m
DeviceSpec omega3_spec();           // 12 N, 5000 N/m
// A research 2-DOF coaxial device: 200 mm travel, 5 N axial, 20 mN·m torque.
DeviceSpec coaxial_device_spec();

}  // namespace endo::haptics
