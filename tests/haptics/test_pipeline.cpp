// The haptic step around the physics (haptics/pipeline.h) on a ManualClock:
// determinism, and the faults of issue 4 at pipeline level — NaN from the
// step, a step that overruns, a device that stops sending — each giving zero
// force and a reported fault, never a spike.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <vector>

#include "haptics/loop.h"
#include "haptics/pipeline.h"
#include "haptics/replay_device.h"
#include "haptics/scripted_device.h"

namespace eh = endo::haptics;

namespace {

constexpr double kT = 1e-3;

// A stiff wall at 8 mm insertion (1500 N/m) with torque from rotation; NaN
// on `nan_step`, a stall of `stall_ns` on `stall_step`.
class WallStepper final : public eh::Stepper {
 public:
  explicit WallStepper(eh::ManualClock& clock) : clock_(clock) {}
  eh::HapticOutput step(const eh::HapticInput& in) noexcept override {
    eh::HapticOutput out;
    const double pen = in.device.insertion_m - 0.008;
    out.force.axial_force_n = pen > 0 ? -1500.0 * pen : 0.0;
    out.force.torque_nm = -0.01 * in.device.rotation_rad;
    if (in.step == nan_step) out.force.axial_force_n = std::numeric_limits<double>::quiet_NaN();
    clock_.advance(in.step == stall_step ? stall_ns : 100'000);
    return out;
  }
  std::uint64_t nan_step = ~0ull, stall_step = ~0ull;
  std::int64_t stall_ns = 0;

 private:
  eh::ManualClock& clock_;
};

const char* kScript = "0 0 0\n0.4 20 180\n0.8 5 -90\n1.5 25 0\n";

struct Rig {
  eh::ManualClock clock;
  std::unique_ptr<eh::Device> device;
  WallStepper stepper{clock};
  eh::ForceSafety safety;
  eh::TripleBuffer<eh::HapticSample> snapshots;
  std::unique_ptr<eh::SampleRing> ring = std::make_unique<eh::SampleRing>();
  eh::CommandMailbox commands;
  eh::HapticPipeline pipeline;

  Rig(std::unique_ptr<eh::Device> dev, const eh::ForceLimits& lim)
      : device(std::move(dev)),
        safety(device->spec(), lim, kT),
        pipeline(*device, stepper, safety, snapshots, *ring, commands) {
    device->open();
    commands.try_push({eh::CommandKind::EngageForces});
  }
  // Runs `steps` steps in this thread; returns every sample.
  std::vector<eh::HapticSample> run(std::uint64_t steps) {
    eh::LoopConfig c;
    c.realtime = false;
    c.max_steps = steps;
    eh::FixedRateLoop<eh::ManualClock> loop(pipeline, clock, c);
    std::vector<eh::HapticSample> out;
    loop.run();
    eh::HapticSample s;
    while (ring->try_pop(s)) out.push_back(s);
    return out;
  }
};

eh::ForceLimits limits() {
  eh::ForceLimits l;
  l.max_force_n = 4.0;
  l.force_slew_n_per_s = 200.0;
  l.ramp_in_s = 0.1;
  l.stale_input_s = 0.010;
  l.max_period_error_s = 0.004;
  return l;
}

std::unique_ptr<eh::Device> scripted() {
  return std::make_unique<eh::ScriptedDevice>(eh::parse_script(kScript, eh::DeviceKind::Coaxial2Dof, "p.script"), kT);
}

// Clamp and slew over a run, with a fault's drop to exactly zero the only
// exception to the slew limit.
void expect_never_a_spike(const std::vector<eh::HapticSample>& v, const eh::ForceSafety& fs) {
  double prev = 0.0, prev_t = 0.0;
  for (const auto& s : v) {
    const double f = s.rendered.axial_force_n, t = s.rendered.torque_nm;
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

bool same(const eh::HapticSample& a, const eh::HapticSample& b) {
  return a.step == b.step && std::memcmp(&a.input, &b.input, sizeof a.input) == 0 &&
         std::memcmp(&a.commanded, &b.commanded, sizeof a.commanded) == 0 &&
         std::memcmp(&a.rendered, &b.rendered, sizeof a.rendered) == 0 && a.safety_faults == b.safety_faults;
}

}  // namespace

TEST(HapticPipeline, TwoRunsOfTheSameScriptAreBitIdentical) {
  Rig a(scripted(), limits()), b(scripted(), limits());
  const auto ra = a.run(2000), rb = b.run(2000);
  ASSERT_EQ(ra.size(), 2000u);
  ASSERT_EQ(rb.size(), 2000u);
  for (std::size_t i = 0; i < ra.size(); ++i) ASSERT_TRUE(same(ra[i], rb[i])) << i;
  // The wall was felt, and at the clamp.
  double peak = 0.0;
  for (const auto& s : ra) peak = std::max(peak, std::abs(s.rendered.axial_force_n));
  EXPECT_DOUBLE_EQ(peak, 4.0);
  expect_never_a_spike(ra, a.safety);
  // The snapshot reader sees the newest step.
  ASSERT_TRUE(a.snapshots.update());
  EXPECT_EQ(a.snapshots.read_buffer().step, 1999u);
}

TEST(HapticPipeline, NaNFromTheStepZeroesAndLatchesUntilReset) {
  Rig r(scripted(), limits());
  r.stepper.nan_step = 500;  // in contact (insertion 16.25 mm at 0.5 s, wall at 8 mm)
  auto v = r.run(700);
  ASSERT_EQ(v.size(), 700u);
  EXPECT_NE(v[499].rendered.axial_force_n, 0.0);
  for (std::size_t i = 500; i < 700; ++i) {
    ASSERT_TRUE(v[i].safety_faults & eh::kFaultNonFinite) << i;
    ASSERT_EQ(v[i].rendered.axial_force_n, 0.0) << i;
  }
  r.commands.try_push({eh::CommandKind::ResetFaults});
  const auto w = r.run(300);
  EXPECT_EQ(w.front().safety_faults, 0u);
  EXPECT_LE(std::abs(w.front().rendered.axial_force_n), 4.0 * kT / 0.1 + 1e-12);  // ramps in again
  v.insert(v.end(), w.begin(), w.end());
  expect_never_a_spike(v, r.safety);
}

TEST(HapticPipeline, AnOverrunningStepZeroesTheForceForThatStepOnly) {
  Rig r(scripted(), limits());
  r.stepper.stall_step = 600;
  r.stepper.stall_ns = 6'000'000;  // 6 ms: step 601 starts 5 ms after its deadline
  const auto v = r.run(1000);
  ASSERT_EQ(v.size(), 1000u);
  EXPECT_TRUE(v[601].overrun);
  EXPECT_TRUE(v[601].safety_faults & eh::kFaultLoopStall);
  EXPECT_EQ(v[601].rendered.axial_force_n, 0.0);
  EXPECT_NE(v[600].rendered.axial_force_n, 0.0);
  EXPECT_EQ(v[602].safety_faults, 0u);  // back on time: clears, ramps in
  int overruns = 0;
  for (const auto& s : v) overruns += s.overrun ? 1 : 0;
  EXPECT_EQ(overruns, 1);
  expect_never_a_spike(v, r.safety);
}

TEST(HapticPipeline, ADeviceThatStopsSendingIsZeroedByTheWatchdog) {
  // A recording of 600 steps in contact, then nothing fresh.
  eh::ScriptedDevice src(eh::parse_script("0 20 0\n1 20 0\n", eh::DeviceKind::Coaxial2Dof, "hold"), kT);
  src.open();
  eh::Recording rec;
  eh::DeviceInput in;
  for (int i = 0; i < 600; ++i) {
    src.read(in);
    rec.samples.push_back(in);
  }
  Rig r(std::make_unique<eh::ReplayDevice>(rec), limits());
  const auto v = r.run(700);
  ASSERT_EQ(v.size(), 700u);
  EXPECT_NEAR(v[599].rendered.axial_force_n, -4.0, 1e-12);  // 12 mm into the wall: clamped
  // Stale from step 600 on: 10 reads tolerated, zero from the 11th.
  for (std::size_t i = 600; i < 610; ++i) EXPECT_EQ(v[i].safety_faults, 0u) << i;
  for (std::size_t i = 610; i < 700; ++i) {
    ASSERT_TRUE(v[i].safety_faults & eh::kFaultStaleInput) << i;
    ASSERT_EQ(v[i].rendered.axial_force_n, 0.0) << i;
  }
  expect_never_a_spike(v, r.safety);
}

TEST(HapticPipeline, DisengageCommandZeroesAndEngageRampsIn) {
  // Held 12 mm into the wall: the command is a constant -18 N, clamped to 4 N.
  Rig r(std::make_unique<eh::ScriptedDevice>(eh::parse_script("0 20 0\n", eh::DeviceKind::Coaxial2Dof, "hold"), kT),
        limits());
  auto v = r.run(600);
  EXPECT_NE(v.back().rendered.axial_force_n, 0.0);
  r.commands.try_push({eh::CommandKind::DisengageForces});
  const auto off = r.run(50);
  for (const auto& s : off) ASSERT_EQ(s.rendered.axial_force_n, 0.0);
  r.commands.try_push({eh::CommandKind::EngageForces});
  const auto on = r.run(200);
  EXPECT_LE(std::abs(on.front().rendered.axial_force_n), 4.0 * kT / 0.1 + 1e-12);
  EXPECT_NEAR(std::abs(on.back().rendered.axial_force_n), 4.0, 1e-9);
}
