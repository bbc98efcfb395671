// The autopilot (trainer/autopilot.h) on the small renal phantom (cropped,
// 0.8 mm, decimated to 3,000 lumen facets) with the library's renal scenario
// and its angled wire: the path plan against the centerline graph, the tip's
// bend read from the material frame against its shape, the hand's limits, the
// cannulation of the target branch, determinism and an allocation-free next().
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "tests/allocation_counter.h"
#include "engine/error.h"
#include "tests/step/step_fixtures.h"
#include "trainer/autopilot.h"
#include "trainer/offline.h"
#include "trainer/scenario.h"
#include "trainer/scenario_model.h"
#include "trainer/scoring.h"
#include "trainer/skill_runs.h"

namespace endo::trainer {
namespace {

// The renal scenario on the step tests' small phantom: same targets, device,
// limits and rubric; the anatomy cropped and decimated so it bakes in seconds.
const ScenarioModel& small_renal_scenario() {
  static const ScenarioModel sm = [] {
    Scenario sc = load_scenario(std::string(ENDO_SOURCE_DIR) + "/scenarios/renal_artery_cannulation.yaml");
    sc.anatomy = step_testing::small_renal();
    sc.bake.decimate_to_facets = 3000;
    ScenarioModelOptions mo;
    mo.cache_dir = "";
    return build_scenario_model(sc, mo);
  }();
  return sm;
}

OfflineOptions options_for(const ScenarioModel& sm, double max_time) {
  OfflineOptions o;
  o.max_time_s = max_time;
  o.sample.target = sm.scenario.targets[0].point;
  o.sample.has_target = true;
  return o;
}

struct PilotRun {
  OfflineRun run;
  double max_sigma = 0.0;           // deepest path coordinate of the tip
  double min_target_distance = 1e9; // m
  bool finished = false, reached = false;
  int retries = 0;
};

// The autopilot's full run, once per executable.
const PilotRun& full_pilot_run() {
  static const PilotRun r = [] {
    const ScenarioModel& sm = small_renal_scenario();
    Autopilot pilot(*sm.model, sm.scenario);
    PilotRun out;
    OfflineOptions o = options_for(sm, 120.0);
    o.on_sample = [&](const Sample& s, const State& state, const Output&) {
      out.max_sigma = std::max(out.max_sigma, project_on_path(pilot.plan(), state.rod.x.back()).sigma);
      out.min_target_distance = std::min(out.min_target_distance, s.target_distance);
    };
    State st = make_state(*sm.model);
    out.run = run_offline(*sm.model, st, pilot, o);
    out.finished = pilot.finished();
    out.reached = pilot.reached();
    out.retries = pilot.retries();
    return out;
  }();
  return r;
}

TEST(Autopilot, PlanFollowsTheBranchTreeFromTheEntryToTheTarget) {
  const ScenarioModel& sm = small_renal_scenario();
  const anatomy::AnatomyModel& a = *sm.model->anatomy;
  const AutopilotPlan plan = plan_path(*sm.model, sm.scenario.targets[0].point, sm.scenario.targets[0].success_radius);
  // The extracted centerline of the renal phantom: root right_common_iliac →
  // aorta → left_renal (bake names branches after the truth, bake.cpp).
  ASSERT_EQ(plan.branches.size(), 3u);
  EXPECT_EQ(a.centerline.branches[static_cast<std::size_t>(plan.branches[0])].name, "right_common_iliac");
  EXPECT_EQ(a.centerline.branches[static_cast<std::size_t>(plan.branches[0])].parent, -1);
  EXPECT_EQ(a.centerline.branches[static_cast<std::size_t>(plan.branches[1])].name, "aorta");
  EXPECT_EQ(a.centerline.branches[static_cast<std::size_t>(plan.branches[2])].name, "left_renal");
  // σ of the target = the scenario model's entry → target centerline distance.
  EXPECT_NEAR(plan.target_sigma, sm.target_path_length[0], 1e-12);
  ASSERT_EQ(plan.junctions.size(), 2u);
  for (std::size_t k = 0; k < plan.junctions.size(); ++k) {
    const PathJunction& j = plan.junctions[k];
    const anatomy::CenterlineBranch& parent = a.centerline.branches[static_cast<std::size_t>(j.parent)];
    const anatomy::CenterlineBranch& child = a.centerline.branches[static_cast<std::size_t>(j.child)];
    EXPECT_EQ(child.parent, j.parent);
    EXPECT_NEAR(j.sigma, plan.offset[k] + parent.points[static_cast<std::size_t>(child.parent_point)].arclength, 1e-12);
    EXPECT_NEAR(plan.offset[k + 1], j.sigma, 1e-12);
    EXPECT_GT(j.ostium_sigma, j.sigma);
    EXPECT_NEAR(j.tangent.norm(), 1.0, 1e-12);
    if (j.steered) {
      EXPECT_NEAR(j.steer.norm(), 1.0, 1e-12);
      EXPECT_NEAR(j.steer.dot(j.tangent), 0.0, 1e-12);
    }
  }
  // The left renal leaves the aorta at a right angle to the patient's left (+x, LPS).
  EXPECT_TRUE(plan.junctions[1].steered);
  EXPECT_GT(plan.junctions[1].steer.x(), 0.8);
  // The polyline runs from the entry to the target branch's end, σ non-decreasing.
  EXPECT_LT((plan.polyline.front().position - a.entry_point).norm(), 1e-3);
  for (std::size_t i = 1; i < plan.polyline.size(); ++i) EXPECT_GE(plan.polyline[i].sigma, plan.polyline[i - 1].sigma);
  EXPECT_NEAR(plan.polyline.back().sigma, plan.offset.back() + a.centerline.branches[static_cast<std::size_t>(plan.branches[2])].points.back().arclength, 1e-12);
}

// Pull-back selection's geometry on the renal path: each junction's reference
// polyline is the path up to the junction and then the parent going on past
// it; neither junction qualifies — the aorta is wider than the left common
// iliac it would continue into, and the aorta runs straight past the renal
// ostium — so the renal artery is entered forwards.
TEST(Autopilot, RenalJunctionsAreNotSelectedByPullBack) {
  const ScenarioModel& sm = small_renal_scenario();
  const anatomy::CenterlineGraph& g = sm.model->anatomy->centerline;
  const AutopilotPlan plan = plan_path(*sm.model, sm.scenario.targets[0].point, sm.scenario.targets[0].success_radius);
  ASSERT_EQ(plan.junctions.size(), 2u);
  for (const PathJunction& j : plan.junctions) {
    EXPECT_FALSE(j.pullback);
    ASSERT_GE(j.over.size(), 2u);
    EXPECT_LT((j.over.front().position - plan.polyline.front().position).norm(), 1e-15);
    for (std::size_t i = 1; i < j.over.size(); ++i) ASSERT_GE(j.over[i].sigma, j.over[i - 1].sigma) << i;
    EXPECT_NEAR(j.level, j.ostium_sigma - j.parent_radius, 1e-15);
    EXPECT_EQ(j.over_branch[static_cast<std::size_t>(j.parent)], 1);
    EXPECT_EQ(j.over_branch[static_cast<std::size_t>(j.child)], 0);
  }
  // iliac → aorta: the continuation is the left common iliac, narrower than the aorta.
  const PathJunction& bif = plan.junctions[0];
  EXPECT_GT(bif.child_radius, bif.continuation_radius / AutopilotParams{}.pullback_radius_ratio);
  // aorta → left renal: the aorta goes on straight above the renal ostium (the
  // extracted centerline's short kinks at the junction keep the turn below 0.35 rad).
  const PathJunction& renal = plan.junctions[1];
  EXPECT_EQ(g.branches[static_cast<std::size_t>(renal.parent)].name, "aorta");
  EXPECT_LT(renal.continuation_turn, AutopilotParams{}.pullback_min_turn);
  EXPECT_GT(renal.over.back().sigma, renal.level + AutopilotParams{}.overshoot_distance);
}

TEST(Autopilot, ProjectionOnThePathReturnsThePolylinePoints) {
  const ScenarioModel& sm = small_renal_scenario();
  const AutopilotPlan plan = plan_path(*sm.model, sm.scenario.targets[0].point, sm.scenario.targets[0].success_radius);
  for (std::size_t i = 0; i < plan.polyline.size(); i += 7) {
    const PathProjection pr = project_on_path(plan, plan.polyline[i].position);
    EXPECT_LT(pr.distance, 1e-12) << i;
    EXPECT_LT((path_point(plan, pr.sigma) - plan.polyline[i].position).norm(), 1e-9) << i;
  }
  EXPECT_LT((path_point(plan, -1.0) - plan.polyline.front().position).norm(), 1e-15);
  EXPECT_LT((path_point(plan, 10.0) - plan.polyline.back().position).norm(), 1e-15);
}

// With the shaped tip out of the sheath and free of the wall, the measured bend
// (m1 of the most curved edge, ⊥ the shaft) points where the tip's node lies
// off the shaft's line.
TEST(Autopilot, TipBendFromTheMaterialFrameMatchesTheTipShape) {
  const ScenarioModel& sm = small_renal_scenario();
  const Model& m = *sm.model;
  Autopilot pilot(m, sm.scenario);
  State st = make_state(m);
  for (int k = 0; k < 600; ++k) step(m, st, Input{0.012 * std::min(1.0, k / 300.0), 0.3 * k / 600.0});
  Eigen::Vector3d bend, shaft;
  pilot.tip_bend(st, bend, shaft);
  ASSERT_NEAR(bend.norm(), 1.0, 1e-12);
  EXPECT_NEAR(bend.dot(shaft), 0.0, 1e-12);
  const int n = m.rod.n_nodes;
  Eigen::Vector3d off = st.rod.x[static_cast<std::size_t>(n - 1)] - st.rod.x[static_cast<std::size_t>(n - 6)];
  off -= off.dot(shaft) * shaft;
  ASSERT_GT(off.norm(), 1e-3);  // the 45° tip sticks out ≥ 1 mm
  EXPECT_GT(bend.dot(off.normalized()), 0.95);
}

TEST(Autopilot, CannulatesTheTargetBranchWithinAHandsLimits) {
  const ScenarioModel& sm = small_renal_scenario();
  const PilotRun& r = full_pilot_run();
  const double dt = sm.model->params.dt;
  ASSERT_GT(r.run.samples.size(), 1000u);
  for (std::size_t i = 1; i < r.run.samples.size(); ++i) {
    const Sample& a = r.run.samples[i - 1];
    const Sample& b = r.run.samples[i];
    ASSERT_LE(std::abs(b.insertion - a.insertion), 0.05 * dt * (1 + 1e-9)) << i;
    ASSERT_LE(std::abs(b.rotation - a.rotation), std::numbers::pi * dt * (1 + 1e-9)) << i;
  }
  const AutopilotPlan plan = plan_path(*sm.model, sm.scenario.targets[0].point, sm.scenario.targets[0].success_radius);
  // Past the left renal ostium, at least 10 mm into the branch.
  EXPECT_GT(r.max_sigma, plan.junctions.back().ostium_sigma + 0.010);
  EXPECT_TRUE(r.finished);
  const Metrics mt = compute_metrics(r.run.samples, metric_params(sm.scenario));
  EXPECT_EQ(mt.suspected_perforations, 0.0);
  // Fluoroscopy only while the wire moves (and the tail after it): never the
  // whole session, never off while the wire moves.
  EXPECT_GT(mt.fluoroscopy_time, 0.0);
  for (std::size_t i = 1; i < r.run.samples.size(); ++i) {
    const Sample& a = r.run.samples[i - 1];
    const Sample& b = r.run.samples[i];
    if (b.insertion != a.insertion || b.rotation != a.rotation) {
      ASSERT_TRUE(b.fluoroscopy_on) << i;
    }
  }
}

TEST(Autopilot, RunsAreDeterministic) {
  const ScenarioModel& sm = small_renal_scenario();
  const Model& m = *sm.model;
  std::uint64_t digest[2];
  std::vector<Sample> samples[2];
  for (int k = 0; k < 2; ++k) {
    Autopilot pilot(m, sm.scenario);
    State st = make_state(m);
    OfflineRun r = run_offline(m, st, pilot, options_for(sm, 4.0));
    digest[k] = r.final_digest;
    samples[k] = std::move(r.samples);
  }
  EXPECT_EQ(digest[0], digest[1]);
  ASSERT_EQ(samples[0].size(), samples[1].size());
  for (std::size_t i = 0; i < samples[0].size(); ++i) {
    ASSERT_EQ(samples[0][i].insertion, samples[1][i].insertion) << i;
    ASSERT_EQ(samples[0][i].rotation, samples[1][i].rotation) << i;
  }
}

TEST(Autopilot, NextAllocatesNothing) {
  const ScenarioModel& sm = small_renal_scenario();
  const Model& m = *sm.model;
  Autopilot pilot(m, sm.scenario);
  State st = make_state(m);
  Output last;
  long allocations = 0;
  for (std::uint64_t n = 0; n < 3000; ++n) {
    Aux aux;
    const ControlContext ctx{m, st, last, n, static_cast<double>(n) * m.params.dt};
    const long before = test_support::heap_allocations();
    const Input in = pilot.next(ctx, aux);
    allocations += test_support::heap_allocations() - before;
    last = step(m, st, in);
  }
  EXPECT_EQ(allocations, 0);
}

TEST(Autopilot, RejectsInputsBeyondAHandsLimits) {
  const ScenarioModel& sm = small_renal_scenario();
  AutopilotParams p;
  p.cruise_speed = 0.06;
  EXPECT_THROW(Autopilot(*sm.model, sm.scenario, 0, p), endo::InputError);
  p = AutopilotParams{};
  p.max_rotation_rate = 4.0;
  EXPECT_THROW(Autopilot(*sm.model, sm.scenario, 0, p), endo::InputError);
  p = AutopilotParams{};
  p.pullback_speed = 0.06;
  EXPECT_THROW(Autopilot(*sm.model, sm.scenario, 0, p), endo::InputError);
  p = AutopilotParams{};
  p.pullback_outer_alignment = 1.5;
  EXPECT_THROW(Autopilot(*sm.model, sm.scenario, 0, p), endo::InputError);
  EXPECT_THROW(Autopilot(*sm.model, sm.scenario, 1), endo::InputError);  // one target only
}

// Issue 6: the autopilot reaches the scenario's target (the main left renal
// artery, 15 mm past the ostium) on the small model too.
TEST(Autopilot, ReachesTheTarget) {
  const PilotRun& r = full_pilot_run();
  EXPECT_TRUE(r.reached);
  const Metrics mt = compute_metrics(r.run.samples, metric_params(small_renal_scenario().scenario));
  EXPECT_EQ(mt.target_reached, 1.0);
}

// On every safety item the careful run scores at least the novice's, and its
// safety group strictly higher (items every run passes score 100 for all).
TEST(Autopilot, CarefulScoresAboveEveryNoviceOnEverySafetyMetric) {
  const ScenarioModel& sm = small_renal_scenario();
  const Model& m = *sm.model;
  const PilotRun& r = full_pilot_run();
  auto score = [&](SkillProfile p) {
    ScriptedRun s(make_skill_profile(r.run.samples, p, sm.scenario.seed, m.params.dt));
    State st = make_state(m);
    const OfflineRun run = run_offline(m, st, s, options_for(sm, 120.0));
    return score_session(compute_metrics(run.samples, metric_params(sm.scenario)), sm.scenario.rubric);
  };
  const Score careful = score(SkillProfile::Careful);
  for (SkillProfile novice : kNoviceProfiles) {
    const Score n = score(novice);
    for (std::size_t i = 0; i < careful.items.size(); ++i) {
      if (careful.items[i].group != MetricGroup::Safety) continue;
      EXPECT_GE(careful.items[i].score, n.items[i].score) << careful.items[i].metric << " vs " << skill_profile_name(novice);
    }
    EXPECT_GT(careful.safety, n.safety) << skill_profile_name(novice);
  }
}

}  // namespace
}  // namespace endo::trainer
