// The threadless session loop and what it shares with the live session:
// state_digest, make_sample, centerline_path_length, run_offline.
#include <gtest/gtest.h>

#include <cmath>

#include "engine/anatomy/centerline_lookup.h"
#include "tests/step/step_fixtures.h"
#include "trainer/offline.h"
#include "trainer/sampling.h"
#include "trainer/scenario_model.h"

namespace endo::trainer {
namespace {

using step_testing::renal_model;

// Constant-speed insertion with a slow turn, finished after `duration`.
class RampController final : public Controller {
 public:
  RampController(double speed, double turn_rate, double duration)
      : speed_(speed), turn_(turn_rate), duration_(duration) {}
  Input next(const ControlContext& c, Aux& aux) noexcept override {
    finished_ = c.time_s >= duration_;
    aux.fluoroscopy_on = c.step % 2 == 0;
    return Input{speed_ * c.time_s, turn_ * c.time_s};
  }
  bool finished() const noexcept override { return finished_; }
  const char* source_name() const noexcept override { return "script"; }

 private:
  double speed_, turn_, duration_;
  bool finished_ = false;
};

TEST(StateDigest, EqualForEqualStatesAndChangesWithOneStep) {
  const Model& m = renal_model();
  State a = make_state(m), b = make_state(m);
  EXPECT_EQ(state_digest(a), state_digest(b));
  for (int n = 1; n <= 50; ++n) {
    step(m, a, Input{0.02 * n * 1e-3, 0.0});
    step(m, b, Input{0.02 * n * 1e-3, 0.0});
  }
  EXPECT_EQ(state_digest(a), state_digest(b));
  const std::uint64_t before = state_digest(b);
  step(m, b, Input{0.02 * 51 * 1e-3, 0.0});
  EXPECT_NE(state_digest(b), before);
  // A one-ulp change of one coordinate changes the digest.
  State c = make_state(m), d = make_state(m);
  d.rod.x[3].x() = std::nextafter(d.rod.x[3].x(), 1.0);
  EXPECT_NE(state_digest(c), state_digest(d));
}

TEST(MakeSample, TimeSpeedForceAndTargetDistance) {
  const Model& m = renal_model();
  State s = make_state(m);
  SampleContext sc;
  sc.has_target = true;
  sc.target = Eigen::Vector3d(0.01, 0.02, 0.03);
  const Input in{1e-4, 0.2};
  Aux aux;
  aux.fluoroscopy_on = true;
  aux.contrast_flow = 2e-6;
  const Output o1 = step(m, s, in);
  const Sample s1 = make_sample(m, s, o1, in, aux, -0.25, sc);
  EXPECT_DOUBLE_EQ(s1.time, 0.0);
  EXPECT_EQ(s1.tip_speed, 0.0);  // no previous tip
  EXPECT_EQ(s1.feedback_force, 0.25);
  EXPECT_EQ(s1.insertion, 1e-4);
  EXPECT_EQ(s1.rotation, 0.2);
  EXPECT_TRUE(s1.fluoroscopy_on);
  EXPECT_EQ(s1.contrast_flow, 2e-6);
  EXPECT_DOUBLE_EQ(s1.target_distance, (o1.tip_position - sc.target).norm());
  const Output o2 = step(m, s, Input{2e-4, 0.2});
  const Sample s2 = make_sample(m, s, o2, Input{2e-4, 0.2}, aux, 0.0, sc);
  EXPECT_NEAR(s2.time, m.params.dt, 1e-15);
  EXPECT_DOUBLE_EQ(s2.tip_speed, (o2.tip_position - o1.tip_position).norm() / m.params.dt);
  EXPECT_EQ(s2.contact_count, o2.contact_count);
  EXPECT_EQ(s2.grade, o2.tip_grade);
  EXPECT_DOUBLE_EQ(s2.contact_force, total_contact_force(s));
}

TEST(CenterlinePathLength, SumsArclengthUpTheParentChain) {
  // Root along +x, 0..10 mm; child leaves at its point 5 (x = 5 mm) along +y, 4 mm;
  // grandchild leaves the child's point 2 (y = 2 mm) along +z, 3 mm.
  anatomy::CenterlineGraph g;
  auto line = [](Eigen::Vector3d start, Eigen::Vector3d dir, int n) {
    anatomy::CenterlineBranch b;
    for (int i = 0; i <= n; ++i) {
      anatomy::CenterlinePoint p;
      p.position = start + 1e-3 * i * dir;
      p.radius = 0.5e-3;
      p.arclength = 1e-3 * i;
      b.points.push_back(p);
    }
    return b;
  };
  g.branches.push_back(line({0, 0, 0}, {1, 0, 0}, 10));
  anatomy::CenterlineBranch c = line({5e-3, 0, 0}, {0, 1, 0}, 4);
  c.parent = 0;
  c.parent_point = 5;
  g.branches.push_back(c);
  anatomy::CenterlineBranch gc = line({5e-3, 2e-3, 0}, {0, 0, 1}, 3);
  gc.parent = 1;
  gc.parent_point = 2;
  g.branches.push_back(gc);
  const anatomy::CenterlineLookup lookup(g);
  EXPECT_NEAR(centerline_path_length(g, lookup, {7.5e-3, 0.2e-3, 0}), 7.5e-3, 1e-12);
  EXPECT_NEAR(centerline_path_length(g, lookup, {5e-3, 4e-3, 0}), 9e-3, 1e-12);
  EXPECT_NEAR(centerline_path_length(g, lookup, {5e-3, 2e-3, 2.5e-3}), 5e-3 + 2e-3 + 2.5e-3, 1e-12);
}

TEST(RunOffline, StopsAtTheLimitOrWhenFinishedAndIsDeterministic) {
  const Model& m = renal_model();
  OfflineOptions opt;
  opt.max_time_s = 0.3;
  opt.sample.has_target = true;
  opt.sample.target = m.anatomy->entry_point;
  int seen = 0;
  opt.on_sample = [&](const Sample&, const State&, const Output&) { ++seen; };
  RampController slow(0.02, 0.5, 10.0);
  State s1 = make_state(m);
  const OfflineRun r1 = run_offline(m, s1, slow, opt);
  ASSERT_EQ(r1.steps, 300);
  EXPECT_EQ(seen, 300);
  EXPECT_EQ(r1.samples.size(), 300u);
  EXPECT_EQ(r1.final_digest, state_digest(s1));
  EXPECT_NEAR(r1.samples.back().time, 0.299, 1e-12);
  EXPECT_NEAR(r1.samples.back().insertion, 0.02 * 0.299, 1e-15);
  EXPECT_TRUE(r1.samples[0].fluoroscopy_on);
  EXPECT_FALSE(r1.samples[1].fluoroscopy_on);

  RampController again(0.02, 0.5, 10.0);
  State s2 = make_state(m);
  opt.on_sample = nullptr;
  const OfflineRun r2 = run_offline(m, s2, again, opt);
  EXPECT_EQ(r2.final_digest, r1.final_digest);
  for (std::size_t i = 0; i < r1.samples.size(); ++i) {
    ASSERT_EQ(r1.samples[i].tip_position, r2.samples[i].tip_position) << i;
    ASSERT_EQ(r1.samples[i].feedback_force, r2.samples[i].feedback_force) << i;
  }

  // Finished after 0.1 s: the step at t = 0.1 s is the last one run.
  RampController shorter(0.02, 0.5, 0.1);
  State s3 = make_state(m);
  const OfflineRun r3 = run_offline(m, s3, shorter, opt);
  EXPECT_EQ(r3.steps, 101);
}

}  // namespace
}  // namespace endo::trainer
