// Issue 4's faults through the whole pipeline: device → HapticPipeline →
// HapticStepper (endo::step on the small renal phantom, the wire pushed into
// the iliac's capped end) → force safety → device, on a ManualClock (no real
// time: every test is deterministic). Each fault gives zero force and a
// reported fault, never a spike.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>
#include <vector>

#include "haptics/loop.h"
#include "haptics/pipeline.h"
#include "haptics/replay_device.h"
#include "haptics/scripted_device.h"
#include "haptics/udp_device.h"
#include "tests/step/haptic_fixtures.h"
#include "trainer/haptic_stepper.h"

namespace eh = endo::haptics;

namespace endo {
namespace {

constexpr double kT = 1e-3;
constexpr std::uint64_t kFaultStep = 1750;  // 17 mm inserted: the tip held against the cap
// Insert 17 mm at 10 mm/s (first contact with the cap near 15.5 mm), then hold.
const char* kScript = "0 0 0\n1.7 17 0\n";

eh::ForceLimits limits() {
  eh::ForceLimits l;
  l.max_force_n = 4.0;
  l.force_slew_n_per_s = 5.0;  // 5 mN per step: the step's forces here are tens of mN
  l.ramp_in_s = 0.05;
  l.stale_input_s = 0.010;
  l.max_period_error_s = 0.004;
  return l;
}

// The physics with faults injected at a given step: the ManualClock advanced
// (a long step), or the tip node teleported.
class FaultyStepper final : public eh::Stepper {
 public:
  FaultyStepper(trainer::HapticStepper& inner, eh::ManualClock& clock) : inner_(inner), clock_(clock) {}
  eh::HapticOutput step(const eh::HapticInput& in) noexcept override {
    if (in.step == teleport_step) inner_.state().rod.x.back() += teleport;
    const eh::HapticOutput out = inner_.step(in);
    clock_.advance(in.step == stall_step ? stall_ns : 100'000);
    ++steps;
    if (before_step) before_step(in.step);
    return out;
  }
  std::uint64_t stall_step = ~0ull, teleport_step = ~0ull;
  std::int64_t stall_ns = 0;
  Eigen::Vector3d teleport = Eigen::Vector3d::Zero();
  std::uint64_t steps = 0;
  std::function<void(std::uint64_t)> before_step;  // test hook (e.g. the UDP sender), not real time

 private:
  trainer::HapticStepper& inner_;
  eh::ManualClock& clock_;
};

// A device that reports NaN insertion on one read.
class NaNDevice final : public eh::Device {
 public:
  NaNDevice(std::unique_ptr<eh::Device> inner, std::uint64_t nan_read) : inner_(std::move(inner)), nan_read_(nan_read) {}
  const eh::DeviceSpec& spec() const noexcept override { return inner_->spec(); }
  void open() override { inner_->open(); }
  void close() noexcept override { inner_->close(); }
  void calibrate() override { inner_->calibrate(); }
  bool read(eh::DeviceInput& in) noexcept override {
    const bool fresh = inner_->read(in);
    if (reads_++ == nan_read_) in.insertion_m = std::numeric_limits<double>::quiet_NaN();
    return fresh;
  }
  void write(const eh::DeviceForce& f) noexcept override { inner_->write(f); }
  void enable_forces(bool e) noexcept override { inner_->enable_forces(e); }
  eh::DeviceStatus status() const noexcept override { return inner_->status(); }

 private:
  std::unique_ptr<eh::Device> inner_;
  std::uint64_t nan_read_, reads_ = 0;
};

struct Rig {
  eh::ManualClock clock;
  std::unique_ptr<eh::Device> device;
  trainer::HapticStepper physics{haptic_testing::capped_iliac_model()};
  FaultyStepper stepper{physics, clock};
  eh::ForceSafety safety;
  eh::TripleBuffer<eh::HapticSample> snapshots;
  std::unique_ptr<eh::SampleRing> ring = std::make_unique<eh::SampleRing>();
  eh::CommandMailbox commands;
  eh::HapticPipeline pipeline;
  eh::LoopReport report;

  explicit Rig(std::unique_ptr<eh::Device> dev)
      : device(std::move(dev)), safety(device->spec(), limits(), kT),
        pipeline(*device, stepper, safety, snapshots, *ring, commands) {
    device->open();
    commands.try_push({eh::CommandKind::EngageForces});
  }
  std::vector<eh::HapticSample> run(std::uint64_t steps) {
    eh::LoopConfig c;
    c.realtime = false;
    c.max_steps = steps;
    eh::FixedRateLoop<eh::ManualClock> loop(pipeline, clock, c);
    std::vector<eh::HapticSample> out;
    out.reserve(steps);
    // The ring holds 4096 samples: drain it from the stepper hook as we go.
    stepper.before_step = [&, prev = stepper.before_step](std::uint64_t s) {
      if (prev) prev(s);
      eh::HapticSample x;
      while (ring->try_pop(x)) out.push_back(x);
    };
    loop.run();
    eh::HapticSample x;
    while (ring->try_pop(x)) out.push_back(x);
    report = loop.report();
    return out;
  }
};

std::unique_ptr<eh::Device> scripted() {
  return std::make_unique<eh::ScriptedDevice>(eh::parse_script(kScript, eh::DeviceKind::Coaxial2Dof, "cap.script"),
                                              kT);
}

// Clamp and slew hold at every step; a fault's drop to exactly zero is the
// only change larger than the slew limit.
void expect_never_a_spike(const std::vector<eh::HapticSample>& v, const eh::ForceSafety& fs) {
  double prev = 0.0, prev_t = 0.0;
  for (const auto& s : v) {
    const double f = s.rendered.axial_force_n, t = s.rendered.torque_nm;
    ASSERT_TRUE(std::isfinite(f) && std::isfinite(t)) << s.step;
    ASSERT_LE(std::abs(f), fs.force_limit_n() * (1 + 1e-12)) << s.step;
    ASSERT_LE(std::abs(t), fs.torque_limit_nm() * (1 + 1e-12)) << s.step;
    if (s.safety_faults != 0) {
      ASSERT_EQ(f, 0.0) << s.step;
      ASSERT_EQ(t, 0.0) << s.step;
    } else {
      ASSERT_LE(std::abs(f - prev), fs.max_force_step_n() * (1 + 1e-12)) << s.step;
      ASSERT_LE(std::abs(t - prev_t), fs.max_torque_step_nm() * (1 + 1e-12)) << s.step;
    }
    prev = f;
    prev_t = t;
  }
}

// Before the fault the wire is held against the cap and the hand feels it.
void expect_in_contact_before(const std::vector<eh::HapticSample>& v, std::uint64_t step) {
  ASSERT_GT(v.size(), step);
  EXPECT_LT(v[step - 1].rendered.axial_force_n, -0.01);  // N, resisting insertion
  EXPECT_EQ(v[step - 1].safety_faults, 0u);
  EXPECT_EQ(v[step - 1].stepper_faults, 0u);
}

TEST(HapticFaults, UdpDeviceThatStopsSendingIsZeroedWithinTheWatchdogTime) {
  eh::UdpDeviceConfig cfg;
  cfg.timeout_reads = 50;
  auto udp = std::make_unique<eh::UdpDevice>(eh::coaxial_device_spec(), cfg);
  eh::UdpDevice& dev = *udp;
  Rig r(std::move(udp));
  eh::UdpBridgeEndpoint bridge("127.0.0.1", dev.bound_port());
  const eh::Script script = eh::parse_script(kScript, eh::DeviceKind::Coaxial2Dof, "cap.script");
  // The bridge sends sample n before step n reads it, until kFaultStep; then silence.
  std::uint64_t forces_back = 0;
  auto send = [&](std::uint64_t n) {
    eh::udp_protocol::Packet f;
    while (bridge.receive_force(f)) ++forces_back;
    if (n >= kFaultStep) return;
    ASSERT_TRUE(bridge.send_input(eh::sample_script(script, static_cast<double>(n) * kT), eh::DeviceKind::Coaxial2Dof, n));
    ASSERT_TRUE(dev.wait_readable(2000));  // loopback delivery, before the next read
  };
  send(0);
  r.stepper.before_step = [&](std::uint64_t s) { send(s + 1); };
  const auto v = r.run(kFaultStep + 100);
  ASSERT_EQ(v.size(), kFaultStep + 100);
  for (std::uint64_t i = 0; i < kFaultStep; ++i) ASSERT_TRUE(v[i].fresh) << i;
  expect_in_contact_before(v, kFaultStep);
  EXPECT_GT(forces_back, kFaultStep - 10);  // force commands came back over UDP
  // No fresh sample from step kFaultStep on: stale_input_s = 10 ms tolerates
  // 10 reads, the 11th is zero force; the UDP device's own timeout (50 reads)
  // follows.
  for (std::uint64_t i = kFaultStep; i < kFaultStep + 10; ++i) EXPECT_EQ(v[i].safety_faults, 0u) << i;
  for (std::uint64_t i = kFaultStep + 10; i < v.size(); ++i) {
    ASSERT_TRUE(v[i].safety_faults & eh::kFaultStaleInput) << i;
    ASSERT_EQ(v[i].rendered.axial_force_n, 0.0) << i;
  }
  EXPECT_TRUE(v.back().device_faults & eh::kDeviceTimeout);
  EXPECT_TRUE(v.back().safety_faults & eh::kFaultDevice);
  EXPECT_EQ(r.safety.status().fault_onsets[1], 1u);  // stale: one onset
  expect_never_a_spike(v, r.safety);
}

TEST(HapticFaults, ScriptedDeviceThatStallsIsZeroedWithinTheWatchdogTime) {
  // The scripted stream recorded up to the fault, then a replay of it that runs dry.
  eh::ScriptedDevice src(eh::parse_script(kScript, eh::DeviceKind::Coaxial2Dof, "cap.script"), kT);
  src.open();
  eh::Recording rec;
  eh::DeviceInput in;
  for (std::uint64_t i = 0; i < kFaultStep; ++i) {
    src.read(in);
    rec.samples.push_back(in);
  }
  Rig r(std::make_unique<eh::ReplayDevice>(rec));
  const auto v = r.run(kFaultStep + 60);
  expect_in_contact_before(v, kFaultStep);
  for (std::uint64_t i = kFaultStep; i < kFaultStep + 10; ++i) EXPECT_EQ(v[i].safety_faults, 0u) << i;
  for (std::uint64_t i = kFaultStep + 10; i < v.size(); ++i) {
    ASSERT_TRUE(v[i].safety_faults & eh::kFaultStaleInput) << i;
    ASSERT_EQ(v[i].rendered.axial_force_n, 0.0) << i;
  }
  expect_never_a_spike(v, r.safety);
}

TEST(HapticFaults, NaNInputZeroesTheForceAtOnceAndIsReported) {
  Rig r(std::make_unique<NaNDevice>(scripted(), kFaultStep));
  const auto v = r.run(kFaultStep + 200);
  expect_in_contact_before(v, kFaultStep);
  const eh::HapticSample& f = v[kFaultStep];
  EXPECT_TRUE(std::isnan(f.input.insertion_m));
  EXPECT_TRUE(f.stepper_faults & eh::kStepperZeroed);
  EXPECT_TRUE(f.safety_faults & eh::kFaultPhysics);
  EXPECT_EQ(f.commanded.axial_force_n, 0.0);  // endo::step zeroes its output
  EXPECT_EQ(f.rendered.axial_force_n, 0.0);   // and the device gets exactly zero at once
  EXPECT_EQ(f.rendered.torque_nm, 0.0);
  EXPECT_EQ(r.physics.state().faults.nonfinite_input, 1);
  // The next input is finite: the fault clears by itself and the force ramps in.
  EXPECT_EQ(v[kFaultStep + 1].safety_faults, 0u);
  EXPECT_LE(std::abs(v[kFaultStep + 1].rendered.axial_force_n), 4.0 * kT / 0.05 + 1e-12);
  EXPECT_EQ(r.safety.status().fault_onsets[4], 1u);
  EXPECT_EQ(r.physics.state().faults.total(), 1);
  expect_never_a_spike(v, r.safety);
}

TEST(HapticFaults, AnOverrunningStepIsCountedSteppedOnceAndForceSafe) {
  Rig r(scripted());
  r.stepper.stall_step = kFaultStep;
  r.stepper.stall_ns = 6'000'000;  // 6 ms: the next step starts 5 ms after its deadline
  const auto v = r.run(kFaultStep + 200);
  ASSERT_EQ(v.size(), kFaultStep + 200);
  expect_in_contact_before(v, kFaultStep);
  EXPECT_EQ(r.report.overruns, 1u);
  EXPECT_TRUE(v[kFaultStep + 1].overrun);
  // Stepped once per tick: no catch-up burst of physics steps after the stall.
  EXPECT_EQ(r.stepper.steps, v.size());
  EXPECT_EQ(static_cast<std::uint64_t>(r.physics.state().steps), v.size());
  EXPECT_TRUE(v[kFaultStep + 1].safety_faults & eh::kFaultLoopStall);
  EXPECT_EQ(v[kFaultStep + 1].rendered.axial_force_n, 0.0);
  EXPECT_EQ(v[kFaultStep + 2].safety_faults, 0u);
  int overruns = 0;
  for (const auto& s : v) overruns += s.overrun ? 1 : 0;
  EXPECT_EQ(overruns, 1);
  const StepFaults& sf = r.physics.state().faults;
  EXPECT_EQ(sf.nonfinite_input + sf.nonfinite_state, 0);
  expect_never_a_spike(v, r.safety);
}

// The tip node teleported 141 mm out of the anatomy between two steps. The
// rod's implicit step pulls it back within the step (its stretch stiffness),
// so what reaches the contact stage is a tip slammed against the wall: the
// commanded force jumps, and force safety must turn that into a slewed,
// clamped ramp — never a spike at the hand — and the simulation must go on.
// Nodes the slam leaves where no proxy can hold them are proxy faults, reported.
// (When this test was written the rod step froze instead and the HIP stayed out.)
TEST(HapticFaults, ATeleportedTipIsNeverASpikeAtTheHand) {
  Rig r(scripted());
  r.stepper.teleport_step = kFaultStep;
  r.stepper.teleport = Eigen::Vector3d(0.1, 0.1, 0.0);  // 141 mm: far outside the phantom
  const auto v = r.run(kFaultStep + 100);
  expect_in_contact_before(v, kFaultStep);
  const State& s = r.physics.state();
  const double pre = std::abs(v[kFaultStep - 1].rendered.axial_force_n);
  const double slew = r.safety.max_force_step_n();
  EXPECT_LE(std::abs(v[kFaultStep].rendered.axial_force_n), pre + slew);
  std::uint64_t reported = 0;
  for (std::uint64_t i = kFaultStep; i < v.size(); ++i) reported += (v[i].stepper_faults & eh::kStepperProxyFault) ? 1 : 0;
  // Proxy faults (counted per node) are reported on the steps they happen.
  EXPECT_GE(reported, 1u);
  EXPECT_GE(s.faults.proxy_faults, static_cast<std::int64_t>(reported));
  for (const auto& x : s.rod.x) ASSERT_TRUE(x.allFinite());
  EXPECT_EQ(s.steps, static_cast<std::int64_t>(v.size()));  // stepped on, not frozen
  expect_never_a_spike(v, r.safety);
}

}  // namespace
}  // namespace endo
