// Scripted skill runs (trainer/skill_runs.h) from a synthetic autopilot
// profile: the careful replay's time stretch and smoothing, the novices'
// defining faults (abrupt speed changes and oscillation, the tip turned the
// wrong way, pushing past the deepest insertion), a hand's limits, and
// determinism from the seed.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "engine/error.h"
#include "trainer/skill_runs.h"

namespace endo::trainer {
namespace {

constexpr double kDt = 1e-3;

// 10 s: advance 0 → 100 mm at 10 mm/s with a 5 mm pull-back at t = 6–6.5 s and
// a quarter turn over t = 2–3 s.
std::vector<Sample> synthetic_profile() {
  std::vector<Sample> s(10000);
  for (std::size_t i = 0; i < s.size(); ++i) {
    const double t = static_cast<double>(i) * kDt;
    s[i].time = t;
    double ins = 0.010 * t;
    if (t >= 6.0 && t < 6.5) ins = 0.060 - 0.010 * (t - 6.0);
    else if (t >= 6.5) ins = 0.055 + 0.010 * (t - 6.5) * (0.045 / 0.035);
    s[i].insertion = ins;
    s[i].rotation = std::clamp(t - 2.0, 0.0, 1.0) * 0.5 * std::numbers::pi;
    s[i].fluoroscopy_on = true;
  }
  return s;
}

void expect_hand_limits(const InputProfile& p) {
  ASSERT_EQ(p.inputs.size(), p.fluoroscopy.size());
  for (std::size_t i = 1; i < p.inputs.size(); ++i) {
    ASSERT_LE(std::abs(p.inputs[i].insertion_m - p.inputs[i - 1].insertion_m), 0.05 * kDt * (1 + 1e-12)) << i;
    ASSERT_LE(std::abs(p.inputs[i].rotation_rad - p.inputs[i - 1].rotation_rad), std::numbers::pi * kDt * (1 + 1e-12)) << i;
    ASSERT_GE(p.inputs[i].insertion_m, 0.0);
  }
}

double max_insertion(const InputProfile& p) {
  double m = 0.0;
  for (const Input& in : p.inputs) m = std::max(m, in.insertion_m);
  return m;
}

TEST(SkillRuns, CarefulIsTheProfileSlowedDownAndSmoothed) {
  const auto base = synthetic_profile();
  SkillRunParams sp;
  sp.careful_slowdown = 1.5;
  const InputProfile p = make_skill_profile(base, SkillProfile::Careful, 1, kDt, sp);
  expect_hand_limits(p);
  // Length: (N − 1)·1.5 + 1 steps, then the end hold.
  const auto stretched = static_cast<std::size_t>(std::ceil(9999.0 * sp.careful_slowdown)) + 1;
  EXPECT_EQ(p.inputs.size(), stretched + static_cast<std::size_t>(std::llround(sp.end_hold / kDt)));
  // On a linear stretch the centred average is exact: at t = 3 s of the replay
  // (2 s of the base, 20 mm) the insertion is 20 mm.
  EXPECT_NEAR(p.inputs[3000].insertion_m, 0.020, 1e-9);
  // Peak speed ≤ the base's 10 mm/s / 1.5 (the pull-back's corners are rounded).
  double vmax = 0.0;
  for (std::size_t i = 1; i < stretched; ++i)
    vmax = std::max(vmax, std::abs(p.inputs[i].insertion_m - p.inputs[i - 1].insertion_m) / kDt);
  EXPECT_LE(vmax, 0.010 / sp.careful_slowdown * 1.3 + 1e-9);
  EXPECT_NEAR(p.inputs.back().rotation_rad, 0.5 * std::numbers::pi, 1e-9);
  // Fluoroscopy off in the final hold.
  EXPECT_FALSE(p.fluoroscopy.back());
}

TEST(SkillRuns, JerkyChangesSpeedAbruptlyAndOscillates) {
  const auto base = synthetic_profile();
  SkillRunParams sp;
  const InputProfile p = make_skill_profile(base, SkillProfile::Jerky, 7, kDt, sp);
  expect_hand_limits(p);
  // Abrupt speed changes: the step-to-step speed change (acceleration) reaches
  // far beyond a smooth hand's (the careful run's).
  auto max_accel = [](const InputProfile& q) {
    double a = 0.0;
    for (std::size_t i = 2; i < q.inputs.size(); ++i)
      a = std::max(a, std::abs(q.inputs[i].insertion_m - 2 * q.inputs[i - 1].insertion_m + q.inputs[i - 2].insertion_m) /
                          (kDt * kDt));
    return a;
  };
  const InputProfile careful = make_skill_profile(base, SkillProfile::Careful, 7, kDt, sp);
  EXPECT_GT(max_accel(p), 20.0);  // m/s²: a ≥ 20 mm/s speed jump within one step
  EXPECT_GT(max_accel(p), 5.0 * max_accel(careful));
  // Mean pace = jerky_speedup × the mean factor (1.35) = 1: about the base's length.
  EXPECT_NEAR(static_cast<double>(p.inputs.size()) / static_cast<double>(base.size()), 1.0, 0.25);
  // Same seed → same profile; another seed → another.
  const InputProfile again = make_skill_profile(base, SkillProfile::Jerky, 7, kDt, sp);
  ASSERT_EQ(again.inputs.size(), p.inputs.size());
  for (std::size_t i = 0; i < p.inputs.size(); ++i) ASSERT_EQ(again.inputs[i].insertion_m, p.inputs[i].insertion_m);
  const InputProfile other = make_skill_profile(base, SkillProfile::Jerky, 8, kDt, sp);
  bool differs = other.inputs.size() != p.inputs.size();
  for (std::size_t i = 0; !differs && i < p.inputs.size(); ++i) differs = other.inputs[i].insertion_m != p.inputs[i].insertion_m;
  EXPECT_TRUE(differs);
}

TEST(SkillRuns, WallHuggingTurnsTheTipAwayAndNeverPullsBack) {
  const auto base = synthetic_profile();
  SkillRunParams sp;
  const InputProfile p = make_skill_profile(base, SkillProfile::WallHugging, 1, kDt, sp);
  expect_hand_limits(p);
  // The whole rotation profile is shifted by the offset (the rate limiter starts from the first sample).
  EXPECT_NEAR(p.inputs.front().rotation_rad, sp.wall_rotation_offset, 1e-12);
  EXPECT_NEAR(p.inputs.back().rotation_rad, 0.5 * std::numbers::pi + sp.wall_rotation_offset, 1e-9);
  for (std::size_t i = 1; i < p.inputs.size(); ++i) ASSERT_GE(p.inputs[i].insertion_m, p.inputs[i - 1].insertion_m) << i;
  EXPECT_NEAR(max_insertion(p), base.back().insertion, 1e-12);  // the deepest base insertion
}

TEST(SkillRuns, PushingGoesOnPastTheDeepestInsertion) {
  const auto base = synthetic_profile();
  SkillRunParams sp;
  const InputProfile p = make_skill_profile(base, SkillProfile::Pushing, 1, kDt, sp);
  expect_hand_limits(p);
  EXPECT_NEAR(max_insertion(p), base.back().insertion + sp.push_extra, 1e-12);
  for (std::size_t i = 1; i < p.inputs.size(); ++i) ASSERT_GE(p.inputs[i].insertion_m, p.inputs[i - 1].insertion_m) << i;
}

TEST(SkillRuns, ScriptedRunPlaysEveryInputOnceThenFinishes) {
  InputProfile prof;
  for (int i = 0; i < 5; ++i) {
    prof.inputs.push_back(Input{0.001 * i, 0.01 * i});
    prof.fluoroscopy.push_back(static_cast<unsigned char>(i % 2));
  }
  ScriptedRun run(prof);
  EXPECT_STREQ(run.source_name(), "script");
  const Model model;  // a script ignores the simulation
  const State state;
  const Output last;
  for (int i = 0; i < 5; ++i) {
    EXPECT_FALSE(run.finished());
    Aux aux;
    const Input in = run.next(ControlContext{model, state, last, static_cast<std::uint64_t>(i), i * kDt}, aux);
    EXPECT_EQ(in.insertion_m, 0.001 * i);
    EXPECT_EQ(aux.fluoroscopy_on, i % 2 == 1);
  }
  EXPECT_TRUE(run.finished());
}

TEST(SkillRuns, BadInputIsRejected) {
  EXPECT_THROW(make_skill_profile({}, SkillProfile::Careful, 1, kDt), endo::InputError);
  SkillRunParams sp;
  sp.push_speed = 0.1;
  EXPECT_THROW(make_skill_profile(synthetic_profile(), SkillProfile::Pushing, 1, kDt, sp), endo::InputError);
  EXPECT_STREQ(skill_profile_name(SkillProfile::WallHugging), "novice_wall_hugging");
}

}  // namespace
}  // namespace endo::trainer
