// Force safety: clamp, ramp-in, slew limit, NaN/Inf latch, watchdog; and the
// invariant over long adversarial sequences that the output never exceeds the
// clamp nor changes faster than the slew limit, except a drop to exactly zero
// on a fault.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "engine/error.h"
#include "haptics/force_safety.h"

namespace eh = endo::haptics;

namespace {

constexpr double kT = 1e-3;  // 1 kHz
const double kNaN = std::numeric_limits<double>::quiet_NaN();
const double kInf = std::numeric_limits<double>::infinity();

eh::DeviceSpec coax() {
  eh::DeviceSpec s = eh::coaxial_device_spec();  // 5 N, 0.02 N·m
  return s;
}

eh::ForceLimits limits() {
  eh::ForceLimits l;
  l.max_force_n = 3.0;        // scenario below the device's 5 N
  l.max_torque_nm = 0.05;     // above the device's 0.02 N·m
  l.force_slew_n_per_s = 100.0;
  l.torque_slew_nm_per_s = 1.0;
  l.ramp_in_s = 0.5;
  l.stale_input_s = 0.010;
  l.max_period_error_s = 0.005;
  return l;
}

eh::DeviceForce axial(double f, double t = 0.0) {
  eh::DeviceForce d;
  d.axial_force_n = f;
  d.torque_nm = t;
  return d;
}

const eh::SafetyInput kOk{};

}  // namespace

TEST(ForceSafety, ClampIsTheMinimumOfDeviceAndScenario) {
  eh::ForceSafety fs(coax(), limits(), kT);
  EXPECT_DOUBLE_EQ(fs.force_limit_n(), 3.0);     // scenario 3 N < device 5 N
  EXPECT_DOUBLE_EQ(fs.torque_limit_nm(), 0.02);  // device 0.02 < scenario 0.05
  EXPECT_DOUBLE_EQ(fs.max_force_step_n(), 0.1);
  fs.engage();
  eh::DeviceForce out;
  for (int k = 0; k < 2000; ++k) out = fs.filter(axial(100.0, -1.0), kOk);
  EXPECT_DOUBLE_EQ(out.axial_force_n, 3.0);
  EXPECT_DOUBLE_EQ(out.torque_nm, -0.02);
  EXPECT_GT(fs.status().clamped_steps, 0u);
  // A stylus keeps the force's direction when clamped.
  eh::ForceSafety st(eh::novint_falcon_spec(), eh::ForceLimits{}, kT);  // 8 N device, no scenario limit
  st.engage();
  eh::DeviceForce cmd;
  cmd.force_n = {30.0, -40.0, 0.0};  // 50 N
  for (int k = 0; k < 2000; ++k) out = st.filter(cmd, kOk);
  EXPECT_NEAR(out.force_n[0], 8.0 * 0.6, 1e-12);
  EXPECT_NEAR(out.force_n[1], -8.0 * 0.8, 1e-12);
  EXPECT_EQ(out.force_n[2], 0.0);
  EXPECT_EQ(out.axial_force_n, 0.0);  // not actuated on a stylus
}

TEST(ForceSafety, RampInRisesLinearlyOverRampTime) {
  eh::ForceLimits l = limits();
  l.force_slew_n_per_s = 1e9;  // take the slew limit out of the way
  eh::ForceSafety fs(coax(), l, kT);
  EXPECT_DOUBLE_EQ(fs.filter(axial(2.0), kOk).axial_force_n, 0.0);  // not engaged: zero
  fs.engage();
  for (int k = 0; k < 600; ++k) {
    const double ramp = std::min(1.0, (k + 1) * kT / 0.5);
    const double want = std::min(2.0, 3.0 * ramp);
    ASSERT_NEAR(fs.filter(axial(2.0), kOk).axial_force_n, want, 1e-12) << k;
  }
}

TEST(ForceSafety, SlewLimitBoundsEveryStep) {
  eh::ForceLimits l = limits();
  l.ramp_in_s = 1e-3;  // full clamp after one step
  eh::ForceSafety fs(coax(), l, kT);
  fs.engage();
  for (int k = 0; k < 40; ++k) {
    ASSERT_NEAR(fs.filter(axial(3.0), kOk).axial_force_n, std::min(3.0, 0.1 * (k + 1)), 1e-12) << k;
  }
  // Sign flip -3 N: down by 0.1 N per step, 60 steps to reach -3 N.
  double f = 3.0;
  for (int k = 0; k < 60; ++k) {
    const double out = fs.filter(axial(-3.0), kOk).axial_force_n;
    ASSERT_NEAR(out, f - 0.1, 1e-9);
    f = out;
  }
  EXPECT_NEAR(f, -3.0, 1e-9);
  EXPECT_GT(fs.status().slewed_steps, 0u);
}

TEST(ForceSafety, NaNAndInfZeroTheForceAndLatchUntilReset) {
  for (const double bad : {kNaN, kInf, -kInf}) {
    eh::ForceSafety fs(coax(), limits(), kT);
    fs.engage();
    for (int k = 0; k < 1000; ++k) fs.filter(axial(1.0), kOk);
    EXPECT_NEAR(fs.filter(axial(1.0), kOk).axial_force_n, 1.0, 1e-12);
    eh::DeviceForce cmd = axial(1.0);
    cmd.torque_nm = bad;  // anywhere in the command
    const eh::DeviceForce out = fs.filter(cmd, kOk);
    EXPECT_EQ(out.axial_force_n, 0.0);
    EXPECT_EQ(out.torque_nm, 0.0);
    EXPECT_TRUE(fs.status().latched & eh::kFaultNonFinite);
    EXPECT_EQ(fs.status().fault_onsets[0], 1u);
    for (int k = 0; k < 100; ++k) ASSERT_EQ(fs.filter(axial(1.0), kOk).axial_force_n, 0.0);  // latched
    fs.reset();
    EXPECT_EQ(fs.status().latched, 0u);
    const double first = fs.filter(axial(1.0), kOk).axial_force_n;  // ramps in again from zero
    EXPECT_GT(first, 0.0);
    EXPECT_LE(first, 3.0 * kT / 0.5 + 1e-15);
  }
  // A stylus force vector with NaN in one component.
  eh::ForceSafety st(eh::omega3_spec(), eh::ForceLimits{}, kT);
  st.engage();
  eh::DeviceForce v;
  v.force_n = {1.0, kNaN, 1.0};
  const eh::DeviceForce out = st.filter(v, kOk);
  EXPECT_EQ(out.force_n[0], 0.0);
  EXPECT_EQ(out.force_n[2], 0.0);
  EXPECT_TRUE(st.status().active & eh::kFaultNonFinite);
}

TEST(ForceSafety, WatchdogZeroesOnStaleDeviceLoopStallAndDeviceFault) {
  eh::ForceSafety fs(coax(), limits(), kT);
  fs.engage();
  for (int k = 0; k < 1000; ++k) fs.filter(axial(2.0), kOk);
  // Stale input: 10 ms allowed; the 11th read without a fresh sample trips it.
  eh::SafetyInput stale;
  stale.fresh_sample = false;
  for (int k = 1; k <= 10; ++k) ASSERT_NEAR(fs.filter(axial(2.0), stale).axial_force_n, 2.0, 1e-12) << k;
  EXPECT_EQ(fs.filter(axial(2.0), stale).axial_force_n, 0.0);
  EXPECT_TRUE(fs.status().active & eh::kFaultStaleInput);
  // A fresh sample clears it; the force comes back through the ramp, not a jump.
  const double back = fs.filter(axial(2.0), kOk).axial_force_n;
  EXPECT_EQ(fs.status().active, 0u);
  EXPECT_LE(back, 3.0 * kT / 0.5 + 1e-15);
  for (int k = 0; k < 1000; ++k) fs.filter(axial(2.0), kOk);
  // Loop stall: a step starting 6 ms late.
  eh::SafetyInput late;
  late.period_error_s = 0.006;
  EXPECT_EQ(fs.filter(axial(2.0), late).axial_force_n, 0.0);
  EXPECT_TRUE(fs.status().active & eh::kFaultLoopStall);
  for (int k = 0; k < 1000; ++k) fs.filter(axial(2.0), kOk);
  // Device timeout reported by the driver.
  eh::SafetyInput dev;
  dev.device_faults = eh::kDeviceTimeout;
  EXPECT_EQ(fs.filter(axial(2.0), dev).axial_force_n, 0.0);
  EXPECT_TRUE(fs.status().active & eh::kFaultDevice);
  EXPECT_EQ(fs.status().fault_onsets[1], 1u);
  EXPECT_EQ(fs.status().fault_onsets[2], 1u);
  EXPECT_EQ(fs.status().fault_onsets[3], 1u);
}

TEST(ForceSafety, BadLimitsAreInputErrors) {
  eh::ForceLimits l = limits();
  l.force_slew_n_per_s = 0.0;
  EXPECT_THROW(eh::ForceSafety(coax(), l, kT), endo::InputError);
  l = limits();
  l.ramp_in_s = kNaN;
  EXPECT_THROW(eh::ForceSafety(coax(), l, kT), endo::InputError);
  EXPECT_THROW(eh::ForceSafety(coax(), limits(), 0.0), endo::InputError);
  eh::DeviceSpec no_max = coax();
  no_max.max_force_n = kInf;
  EXPECT_THROW(eh::ForceSafety(no_max, limits(), kT), endo::InputError);
}

namespace {

// Draws an adversarial command component.
double adversarial(std::mt19937_64& rng, double scale) {
  std::uniform_int_distribution<int> pick(0, 19);
  std::normal_distribution<double> normal(0.0, scale);
  switch (pick(rng)) {
    case 0: return kNaN;
    case 1: return kInf;
    case 2: return -kInf;
    case 3: return 1e300;
    case 4: return -1e300;
    case 5: return std::numeric_limits<double>::denorm_min();
    case 6: case 7: return (rng() & 1) ? 10 * scale : -10 * scale;  // sign flips at full scale
    default: return normal(rng);
  }
}

}  // namespace

TEST(ForceSafety, NeverExceedsClampNorSlewOverAdversarialSequences) {
  for (const bool stylus : {false, true}) {
    const eh::DeviceSpec spec = stylus ? eh::novint_falcon_spec() : coax();
    eh::ForceLimits l = limits();
    l.ramp_in_s = 0.05;
    eh::ForceSafety fs(spec, l, kT);
    const double F = fs.force_limit_n(), Tq = fs.torque_limit_nm();
    const double dF = fs.max_force_step_n(), dTq = fs.max_torque_step_nm();
    const double tol = 1e-12;
    std::mt19937_64 rng(stylus ? 7 : 3);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    eh::DeviceForce prev;
    std::uint64_t faulted_steps = 0, moving_steps = 0;
    for (int k = 0; k < 300000; ++k) {
      // Long benign stretches, then bursts of garbage, random faults and commands.
      const bool garbage = (k / 500) % 4 == 3;
      eh::DeviceForce cmd;
      if (garbage) {
        cmd.axial_force_n = adversarial(rng, F);
        cmd.torque_nm = adversarial(rng, Tq);
        for (double& c : cmd.force_n) c = adversarial(rng, F);
      } else {
        cmd.axial_force_n = 2 * F * std::sin(k * 0.01);
        cmd.torque_nm = 2 * Tq * std::cos(k * 0.013);
        cmd.force_n = {2 * F * std::sin(k * 0.01), F * std::cos(k * 0.02), (k % 700 < 350) ? F : -F};
      }
      eh::SafetyInput in;
      in.fresh_sample = u(rng) > 0.02;
      in.period_error_s = u(rng) < 0.001 ? 0.02 : 0.0;
      in.device_faults = u(rng) < 0.0005 ? eh::kDeviceTimeout : 0u;
      const double r = u(rng);
      if (r < 0.002) fs.reset();
      else if (r < 0.003) fs.disengage();
      else if (r < 0.01) fs.engage();
      const eh::DeviceForce out = fs.filter(cmd, in);
      const bool fault = fs.status().active != 0 || !fs.status().engaged;
      // Finite, within the clamp, always.
      ASSERT_TRUE(std::isfinite(out.axial_force_n) && std::isfinite(out.torque_nm)) << k;
      ASSERT_LE(std::abs(out.axial_force_n), F * (1 + tol)) << k;
      ASSERT_LE(std::abs(out.torque_nm), Tq * (1 + tol) + 1e-300) << k;
      ASSERT_LE(std::hypot(out.force_n[0], out.force_n[1], out.force_n[2]), F * (1 + tol)) << k;
      if (fault) {
        ++faulted_steps;
        ASSERT_EQ(out.axial_force_n, 0.0) << k;
        ASSERT_EQ(out.torque_nm, 0.0) << k;
        ASSERT_EQ(std::hypot(out.force_n[0], out.force_n[1], out.force_n[2]), 0.0) << k;
      } else {
        // The slew limit holds on every step that is not a fault's drop to zero.
        ASSERT_LE(std::abs(out.axial_force_n - prev.axial_force_n), dF * (1 + tol)) << k;
        ASSERT_LE(std::abs(out.torque_nm - prev.torque_nm), dTq * (1 + tol)) << k;
        ASSERT_LE(std::hypot(out.force_n[0] - prev.force_n[0], out.force_n[1] - prev.force_n[1],
                             out.force_n[2] - prev.force_n[2]),
                  dF * (1 + tol))
            << k;
        if (out.axial_force_n != prev.axial_force_n || out.force_n != prev.force_n) ++moving_steps;
      }
      prev = out;
    }
    // The sequence exercised both regimes.
    EXPECT_GT(faulted_steps, 1000u);
    EXPECT_GT(moving_steps, 10000u);
    EXPECT_GT(fs.status().fault_onsets[0], 10u);  // NaN/Inf latches
    EXPECT_GT(fs.status().clamped_steps, 1000u);
  }
}
