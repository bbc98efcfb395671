// Coupling stiffness against the Colgate–Schenkel bound (VERIFICATION.md G).
#include <gtest/gtest.h>

#include "engine/contact/stability.h"

namespace endo::contact {
namespace {

TEST(Stability, PassivityBound) {
  // b > K T/2 + |B|  →  K_max = 2 (b − |B|)/T.
  EXPECT_NEAR(passivity_max_stiffness(1.0, 0.0, 1e-3), 2000.0, 1e-9);
  EXPECT_NEAR(passivity_max_stiffness(1.0, 0.0, 1e-4), 20000.0, 1e-8);
  EXPECT_NEAR(passivity_max_stiffness(1.0, 0.5, 1e-3), 1000.0, 1e-9);
  EXPECT_NEAR(passivity_max_stiffness(1.0, -0.5, 1e-3), 1000.0, 1e-9);
  EXPECT_EQ(passivity_max_stiffness(1.0, 1.5, 1e-3), 0.0);
}

TEST(Stability, ExactSampledDataLimits) {
  // VERIFICATION G: m = 0.1 kg, b = 1 N·s/m: 2003.3 N/m at 1 ms, 20003 N/m
  // at 0.1 ms; with B = 0.5 N·s/m, 2990 N/m (stable but not passive above 1000).
  const double k1 = sampled_stability_max_stiffness(0.1, 1.0, 0.0, 1e-3);
  const double k2 = sampled_stability_max_stiffness(0.1, 1.0, 0.0, 1e-4);
  const double k3 = sampled_stability_max_stiffness(0.1, 1.0, 0.5, 1e-3);
  EXPECT_NEAR(k1, 2003.3, 0.05);
  EXPECT_NEAR(k2, 20003.0, 0.5);
  EXPECT_NEAR(k3, 2990.0, 0.5);
  std::printf("K_max: %.4f (1 ms), %.4f (0.1 ms), %.4f (1 ms, B = 0.5)\n", k1, k2, k3);
  // Either side of the limit.
  EXPECT_LT(sampled_loop_spectral_radius(0.1, 1.0, 0.999 * k1, 0.0, 1e-3), 1.0);
  EXPECT_GT(sampled_loop_spectral_radius(0.1, 1.0, 1.001 * k1, 0.0, 1e-3), 1.0);
  EXPECT_LT(sampled_loop_spectral_radius(0.1, 1.0, 0.999 * k3, 0.5, 1e-3), 1.0);
  EXPECT_GT(sampled_loop_spectral_radius(0.1, 1.0, 1.001 * k3, 0.5, 1e-3), 1.0);
  // The passivity bound is conservative: below the exact limit.
  EXPECT_LT(passivity_max_stiffness(1.0, 0.0, 1e-3), k1);
  EXPECT_LT(passivity_max_stiffness(1.0, 0.5, 1e-3), k3);
  // As T → 0 the limit approaches 2b/T (Colgate's bound becomes exact).
  EXPECT_NEAR(k2 / 20000.0, 1.0, 2e-4);
}

}  // namespace
}  // namespace endo::contact
