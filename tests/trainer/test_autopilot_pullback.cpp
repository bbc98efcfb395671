// The autopilot's pull-back selection (trainer/autopilot.h) driven through
// every phase — Overshoot → Turn (the bend turned to the roof) → PullBack
// (pulled back at the pull-back speed until the tip drops into the ostium) →
// Advance into the left common carotid — on the library's carotid scenario
// (scenarios/left_common_carotid_access.yaml: its baked anatomy, centerline
// graph, plan and device), with a kinematic toy wire in place of the rod and
// contact solve (see ToyWire). Why not the physics: on this phantom the pushed
// wire drops into the left common carotid at its ostium level on every pass
// over the arch, whatever the bend (with engage_on_overshoot off the run backs
// out 13 times and gives up at max_retries; with it on it engages there, which
// test_library_autopilot covers), so a physics run never reaches Turn or
// PullBack. The toy feeds next() exactly what it reads (tip node, shaft tangent
// and shaped tip's material frame, Output.tip_branch from the centerline
// lookup), and decides on its own, from the commands, when the tip drops into
// the ostium — never from the autopilot's phase.
//
// Known answers asserted per step: the hand's limits; Turn entered at the
// overshoot point, the insertion decelerated at the acceleration limit and then
// held, the bend (Autopilot::tip_bend) turned to D_J within align_tolerance/2
// before the align timeout; PullBack at exactly −pullback_speed once the
// acceleration ramp is through, never pushing, the bend held on D_J; the
// engagement with the tip's nearest centerline branch the left common carotid
// and the tip outside the arch's lumen, between level − pullback_past and the
// overshoot point; the target reached and held. engage_on_overshoot both ways
// (a drop on the way over taken, or backed out of by retract_distance and
// followed by the pull-back), and a missed ostium taken over again with one
// retry per pass until max_retries. No allocation in next(). The model is
// built once per executable (bake cache out/cache; ~35 s of CPU in all).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>
#include <vector>

#include "tests/allocation_counter.h"
#include "trainer/autopilot.h"
#include "trainer/offline.h"
#include "trainer/scenario.h"
#include "trainer/scenario_model.h"

namespace endo::trainer {
namespace {

using Phase = Autopilot::Phase;

const ScenarioModel& carotid_scenario() {
  static const ScenarioModel sm = [] {
    ValidateOptions vo;
    vo.devices_dir = std::string(ENDO_SOURCE_DIR) + "/assets/devices";
    const Scenario sc = load_scenario(std::string(ENDO_SOURCE_DIR) + "/scenarios/left_common_carotid_access.yaml", vo);
    ScenarioModelOptions mo;
    mo.cache_dir = std::string(ENDO_SOURCE_DIR) + "/out/cache";
    mo.devices_dir = vo.devices_dir;
    return build_scenario_model(sc, mo);
  }();
  return sm;
}

// A point at path coordinate σ on a polyline of path points, and the unit
// direction there (over ±1 mm), clamped to the polyline.
Eigen::Vector3d at_sigma(const std::vector<PathPoint>& pl, double sigma) {
  sigma = std::clamp(sigma, pl.front().sigma, pl.back().sigma);
  std::size_t i = 1;
  while (i + 1 < pl.size() && pl[i].sigma < sigma) ++i;
  const PathPoint& a = pl[i - 1];
  const PathPoint& b = pl[i];
  const double t = b.sigma > a.sigma ? (sigma - a.sigma) / (b.sigma - a.sigma) : 0.0;
  return a.position + t * (b.position - a.position);
}

// The toy wire: a kinematic stand-in for the physics that feeds the autopilot
// exactly what it reads (the rod's tip node, the shaft tangent and the shaped
// tip's material frame, the step output's nearest centerline branch) without
// a rod or contact solve, so that every phase of the pull-back selection can be
// driven on purpose. The tip rides the centerline of the junction's `over`
// (the arch going on) at σ = σ0 + insertion; the tip's bend m1 turns with the
// commanded rotation 1:1 about the local tangent (d1 parallel-transported along
// the tip's path). The tip drops into the child (the left common carotid), then
// follows its centerline 4 mm past the ostium point plus the insertion since:
//  - drop_on_pull: while the insertion decreases with the tip within the
//    child's radius of the ostium level and the bend within 0.5 rad of D_J
//    (the hooked tip catching the ostium on the pull-back);
//  - drop_on_push_once: the first time the tip is pushed over the ostium level
//    (whatever the bend: the prolapse the physics shows on the library phantom).
// Pulled back out of the child (depth < 0), the tip is back on `over` at the
// ostium level.
struct ToyWire {
  bool drop_on_pull = true;
  bool drop_on_push_once = false;
};

// One step as the autopilot saw it and what it commanded.
struct StepRecord {
  double time = 0.0;
  Phase phase = Phase::Advance;        // after next()
  Phase phase_before = Phase::Advance;
  double insertion = 0.0, rotation = 0.0;
  int tip_branch = -1;                 // the Output.tip_branch next() read
  bool in_child = false;               // the toy tip in the child when next() read it
  double steer_error = 0.0;            // rad, bend → D_J (⊥ shaft) plus the retry offset, wrapped
  double over_sigma = 0.0, over_distance = 0.0, over_radius = 0.0;  // the tip on the junction's `over`
  int retries = 0;
  Eigen::Vector3d tip = Eigen::Vector3d::Zero();
};

// The retry offset of the header: 0, +Δ, −Δ, +2Δ, −2Δ, … after 0, 1, 2, … retries.
double retry_offset(int retries, double step) {
  const int k = (retries + 1) / 2;
  return retries == 0 ? 0.0 : (retries % 2 == 1 ? 1.0 : -1.0) * k * step;
}

struct ToyRun {
  AutopilotParams params;
  AutopilotPlan plan;
  std::vector<StepRecord> records;
  long allocations = 0;
  bool reached = false, finished = false;
  int retries = 0;
  int lcc = -1;                        // branch index of the left common carotid
  double dt = 1e-3;
  double sigma0 = 0.0;                 // σ of the toy tip at zero insertion
};

ToyRun run_toy(const ToyWire& wire, const AutopilotParams& params, double max_time) {
  const ScenarioModel& sm = carotid_scenario();
  const Model& m = *sm.model;
  const auto& graph = m.anatomy->centerline;
  ToyRun out;
  out.params = params;
  out.dt = m.params.dt;
  for (std::size_t b = 0; b < graph.branches.size(); ++b)
    if (graph.branches[b].name == "left_common_carotid") out.lcc = static_cast<int>(b);
  Autopilot pilot(m, sm.scenario, 0, params);
  out.plan = pilot.plan();
  const PathJunction& j = out.plan.junctions.back();
  const anatomy::CenterlineBranch& child = graph.branches[static_cast<std::size_t>(j.child)];
  // The child's centerline as path points (σ = its arclength) from the ostium point on.
  std::vector<PathPoint> child_line;
  double ostium_s = child.points.back().arclength;
  for (const anatomy::CenterlinePoint& cp : child.points)
    if ((cp.position - j.point).norm() >= j.parent_radius) {
      ostium_s = cp.arclength;
      break;
    }
  for (const anatomy::CenterlinePoint& cp : child.points) child_line.push_back(PathPoint{cp.position, cp.arclength, cp.radius});
  const double child_radius = j.child_radius;

  out.sigma0 = j.level - params.avoid_distance - 0.010;
  State st = make_state(m);
  const int n = static_cast<int>(st.rod.x.size());
  const int ne = n - 1;
  Output last;
  Input in;
  bool in_child = false, dropped_on_push = false;
  double drop_insertion = 0.0, prev_insertion = 0.0, sigma_prev = out.sigma0;
  Eigen::Vector3d d1 = Eigen::Vector3d::Zero();
  out.records.reserve(static_cast<std::size_t>(max_time / out.dt) + 1);
  for (std::uint64_t k = 0; static_cast<double>(k) * out.dt < max_time; ++k) {
    // --- the toy wire's state from the last command ---
    const double sigma = out.sigma0 + in.insertion_m;
    Eigen::Vector3d tip, t;
    if (in_child) {
      const double depth = 0.004 + (in.insertion_m - drop_insertion);
      if (depth < 0.0) {
        in_child = false;
      } else {
        const double s = ostium_s + depth;
        tip = at_sigma(child_line, s);
        t = (at_sigma(child_line, s + 0.001) - at_sigma(child_line, s - 0.001)).normalized();
      }
    }
    if (!in_child) {
      tip = at_sigma(j.over, sigma);
      t = (at_sigma(j.over, sigma + 0.001) - at_sigma(j.over, sigma - 0.001)).normalized();
    }
    // d1 parallel-transported: the previous one with its component along t removed.
    if (d1.isZero()) d1 = (std::abs(t.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY());
    d1 = (d1 - d1.dot(t) * t).normalized();
    for (int i = 0; i < n; ++i) st.rod.x[static_cast<std::size_t>(i)] = tip - 0.002 * (n - 1 - i) * t;
    for (int e = 0; e < ne; ++e) {
      st.rod.tangent[static_cast<std::size_t>(e)] = t;
      st.rod.d1[static_cast<std::size_t>(e)] = d1;
      st.rod.theta[static_cast<std::size_t>(e)] = in.rotation_rad;
    }
    if (k > 0) {
      last = Output{};
      last.tip_position = tip;
      last.tip_branch = m.anatomy->centerline_lookup->nearest(tip).branch;
    }
    // --- the autopilot ---
    StepRecord r;
    r.phase_before = pilot.phase();
    r.in_child = in_child;
    r.tip = tip;
    Aux aux;
    const ControlContext ctx{m, st, last, k, static_cast<double>(k) * out.dt};
    const long before = test_support::heap_allocations();
    in = pilot.next(ctx, aux);
    out.allocations += test_support::heap_allocations() - before;
    r.time = ctx.time_s;
    r.phase = pilot.phase();
    r.insertion = in.insertion_m;
    r.rotation = in.rotation_rad;
    r.tip_branch = last.tip_branch;
    r.retries = pilot.retries();
    Eigen::Vector3d bend, shaft;
    pilot.tip_bend(st, bend, shaft);
    const Eigen::Vector3d want = (j.steer - j.steer.dot(shaft) * shaft).normalized();
    const double raw = std::atan2(shaft.dot(bend.cross(want)), bend.dot(want));
    r.steer_error = std::remainder(raw + retry_offset(r.retries, params.retry_rotation_step), 2.0 * std::numbers::pi);
    const PathProjection o = project_on_polyline(j.over, tip);
    r.over_sigma = o.sigma;
    r.over_distance = o.distance;
    r.over_radius = o.radius;
    out.records.push_back(r);
    // --- the toy's drop into the ostium, seen with the new command ---
    const double sigma_new = out.sigma0 + in.insertion_m;
    if (!in_child) {
      const bool pulled = in.insertion_m < prev_insertion;
      const bool pushed_over = in.insertion_m > prev_insertion && sigma_prev < j.level && sigma_new >= j.level;
      if (wire.drop_on_pull && pulled && std::abs(sigma_new - j.level) <= child_radius && std::abs(raw) <= 0.5) in_child = true;
      if (wire.drop_on_push_once && !dropped_on_push && pushed_over) in_child = dropped_on_push = true;
      if (in_child) drop_insertion = in.insertion_m;
    }
    prev_insertion = in.insertion_m;
    sigma_prev = sigma_new;
    if (pilot.finished()) break;
  }
  out.reached = pilot.reached();
  out.finished = pilot.finished();
  out.retries = pilot.retries();
  return out;
}

void print_phases(const ToyRun& r, const char* name) {
  Phase last = Phase::Advance;
  for (const StepRecord& s : r.records)
    if (s.phase != last) {
      std::printf("[ %-8s ] t %7.3f s  %d -> %d  ins %6.1f mm  over σ %6.1f mm (level %.1f, overshoot %.1f)  "
                  "d %5.1f r %4.1f mm  branch %d  in child %d  err %5.2f rad  retries %d\n",
                  name, s.time, static_cast<int>(last), static_cast<int>(s.phase), 1e3 * s.insertion, 1e3 * s.over_sigma,
                  1e3 * r.plan.junctions.back().level, 1e3 * r.plan.junctions.back().overshoot_sigma, 1e3 * s.over_distance,
                  1e3 * s.over_radius, s.tip_branch, s.in_child ? 1 : 0, s.steer_error, s.retries);
      last = s.phase;
    }
}

// The toy wire that passes over the ostium and catches it on the pull-back, once per executable.
const ToyRun& pullback_run() {
  static const ToyRun r = [] {
    ToyRun t = run_toy(ToyWire{}, AutopilotParams{}, 120.0);
    print_phases(t, "PULLBACK");
    return t;
  }();
  return r;
}

TEST(AutopilotPullBack, TheCarotidJunctionIsSelectedByPullBack) {
  const ToyRun& r = pullback_run();
  ASSERT_GE(r.lcc, 0);
  ASSERT_FALSE(r.plan.junctions.empty());
  const PathJunction& j = r.plan.junctions.back();
  EXPECT_EQ(j.child, r.lcc);
  EXPECT_TRUE(j.pullback);
  EXPECT_GT(j.overshoot_sigma, j.level + 0.5 * r.params.overshoot_distance);
}

TEST(AutopilotPullBack, RunsOvershootTurnPullBackThenAdvancesIntoTheBranch) {
  const ToyRun& r = pullback_run();
  ASSERT_FALSE(r.records.empty());
  // The phase sequence with repeats collapsed holds Overshoot → Turn → PullBack → Advance.
  std::vector<Phase> seq;
  for (const StepRecord& s : r.records)
    if (seq.empty() || seq.back() != s.phase) seq.push_back(s.phase);
  bool found = false;
  for (std::size_t i = 0; i + 3 < seq.size() && !found; ++i)
    found = seq[i] == Phase::Overshoot && seq[i + 1] == Phase::Turn && seq[i + 2] == Phase::PullBack && seq[i + 3] == Phase::Advance;
  EXPECT_TRUE(found);
  EXPECT_TRUE(r.reached);
  EXPECT_TRUE(r.finished);
  EXPECT_EQ(r.allocations, 0);
}

TEST(AutopilotPullBack, CommandsStayWithinAHandsLimits) {
  const ToyRun& r = pullback_run();
  for (std::size_t i = 1; i < r.records.size(); ++i) {
    ASSERT_LE(std::abs(r.records[i].insertion - r.records[i - 1].insertion), 0.05 * r.dt * (1 + 1e-9)) << i;
    ASSERT_LE(std::abs(r.records[i].rotation - r.records[i - 1].rotation), std::numbers::pi * r.dt * (1 + 1e-9)) << i;
  }
}

TEST(AutopilotPullBack, OvershootTakesTheTipPastTheOstiumLevelBeforeTurning) {
  const ToyRun& r = pullback_run();
  const PathJunction& j = r.plan.junctions.back();
  int turns = 0;
  for (std::size_t i = 1; i < r.records.size(); ++i)
    if (r.records[i].phase == Phase::Turn && r.records[i - 1].phase != Phase::Turn) {
      ++turns;
      // Entered when the tip's σ on `over` reached the overshoot point (read from the state next() saw).
      EXPECT_GE(r.records[i].over_sigma, j.overshoot_sigma) << "turn " << turns;
      EXPECT_EQ(r.records[i - 1].phase, Phase::Overshoot);
    }
  EXPECT_GE(turns, 1);
}

TEST(AutopilotPullBack, TurnStopsTheInsertionAndTurnsTheBendToTheRoof) {
  const ToyRun& r = pullback_run();
  const AutopilotParams& p = r.params;
  int turns = 0;
  for (std::size_t i = 1; i < r.records.size(); ++i) {
    if (!(r.records[i].phase == Phase::Turn && r.records[i - 1].phase != Phase::Turn)) continue;
    ++turns;
    std::size_t e = i;
    while (e + 1 < r.records.size() && r.records[e + 1].phase == Phase::Turn) ++e;
    // The insertion decelerates at the acceleration limit and then stands still:
    // never increases by more than the speed it had, never goes back.
    const double v0 = (r.records[i].insertion - r.records[i - 1].insertion) / r.dt;
    const double stop_time = v0 / p.acceleration;
    for (std::size_t k = i + 1; k <= e; ++k) {
      const double dv = (r.records[k].insertion - r.records[k - 1].insertion) / r.dt;
      ASSERT_GE(dv, -1e-12) << k;
      if (r.records[k].time - r.records[i].time > stop_time + 2.0 * r.dt) {
        ASSERT_EQ(dv, 0.0) << k;
      }
    }
    // The turn ends aligned (the step after the last Turn step is the
    // PullBack the alignment started), before the align timeout.
    ASSERT_LT(e + 1, r.records.size());
    EXPECT_EQ(r.records[e + 1].phase_before, Phase::Turn);
    EXPECT_EQ(r.records[e + 1].phase, Phase::PullBack);
    EXPECT_LT(r.records[e].time - r.records[i].time, p.align_timeout) << "turn " << turns << " timed out";
    // The state that step read: the bend on D_J (plus the retry offset) within align_tolerance/2.
    EXPECT_LE(std::abs(r.records[e + 1].steer_error), 0.5 * p.align_tolerance + 1e-9) << "turn " << turns;
    // It had something to turn: the bend was off D_J by more than that when the turn began.
    EXPECT_GT(std::abs(r.records[i].steer_error), 0.5 * p.align_tolerance) << "turn " << turns;
    // The rotation turned it the short way, within a hand's rate (the command's change over the turn).
    EXPECT_LE(std::abs(r.records[e].rotation - r.records[i - 1].rotation), std::abs(r.records[i].steer_error) + 0.2);
    std::printf("[ TURN     ] %d: %.3f → %.3f s, error %.2f → %.2f rad\n", turns, r.records[i].time, r.records[e].time,
                r.records[i].steer_error, r.records[e + 1].steer_error);
  }
  EXPECT_GE(turns, 1);
}

TEST(AutopilotPullBack, PullBackRetractsAtThePullBackSpeedHoldingTheBendOnTheRoof) {
  const ToyRun& r = pullback_run();
  const AutopilotParams& p = r.params;
  int pullbacks = 0;
  for (std::size_t i = 1; i < r.records.size(); ++i) {
    if (!(r.records[i].phase == Phase::PullBack && r.records[i - 1].phase != Phase::PullBack)) continue;
    ++pullbacks;
    std::size_t e = i;
    while (e + 1 < r.records.size() && r.records[e + 1].phase == Phase::PullBack) ++e;
    const double ramp = p.pullback_speed / p.acceleration;  // s to reach the pull-back speed from rest
    double worst_error = 0.0;
    int steady = 0;
    for (std::size_t k = i; k <= e; ++k) {
      const double v = (r.records[k].insertion - r.records[k - 1].insertion) / r.dt;
      ASSERT_LE(v, 1e-12) << k;                                   // never pushes
      ASSERT_GE(v, -p.pullback_speed * (1 + 1e-9)) << k;          // never faster than the pull-back speed
      if (r.records[k].time - r.records[i].time > ramp + 2.0 * r.dt) {
        ASSERT_NEAR(v, -p.pullback_speed, 1e-9) << k;
        ++steady;
      }
      worst_error = std::max(worst_error, std::abs(r.records[k].steer_error));
    }
    std::printf("[ PULLBACK ] %d: %.3f → %.3f s, %.1f mm pulled back, worst bend error %.2f rad, ends in phase %d\n",
                pullbacks, r.records[i].time, r.records[e].time, 1e3 * (r.records[i - 1].insertion - r.records[e].insertion),
                worst_error, e + 1 < r.records.size() ? static_cast<int>(r.records[e + 1].phase) : -1);
    EXPECT_GT(steady, 0);
    // The bend stays on the roof while pulled back (aligned within the align tolerance).
    EXPECT_LE(worst_error, p.align_tolerance) << "pull-back " << pullbacks;
  }
  EXPECT_GE(pullbacks, 1);
}

TEST(AutopilotPullBack, EngagesTheLeftCommonCarotidFromThePullBackAndReachesTheTarget) {
  const ToyRun& r = pullback_run();
  const AutopilotParams& p = r.params;
  const PathJunction& j = r.plan.junctions.back();
  int engagements = 0;
  for (std::size_t i = 1; i < r.records.size(); ++i) {
    if (!(r.records[i].phase == Phase::Advance && r.records[i].phase_before == Phase::PullBack)) continue;
    ++engagements;
    const StepRecord& s = r.records[i];
    EXPECT_EQ(s.tip_branch, r.lcc);
    EXPECT_GT(s.over_distance, s.over_radius + p.engage_margin);
    // Dropped in on the way back: between the level less pullback_past and the overshoot point.
    EXPECT_GT(s.over_sigma, j.level - p.pullback_past);
    EXPECT_LT(s.over_sigma, j.overshoot_sigma);
  }
  EXPECT_GE(engagements, 1);
  // With the option off no engagement is taken during the overshoot or the turn.
  for (std::size_t i = 1; i < r.records.size(); ++i)
    ASSERT_FALSE(r.records[i].phase == Phase::Advance &&
                 (r.records[i].phase_before == Phase::Overshoot || r.records[i].phase_before == Phase::Turn)) << i;
  EXPECT_TRUE(r.reached);
}

std::vector<Phase> phase_sequence(const ToyRun& r) {
  std::vector<Phase> seq;
  for (const StepRecord& s : r.records)
    if (seq.empty() || seq.back() != s.phase) seq.push_back(s.phase);
  return seq;
}

bool visited(const ToyRun& r, Phase p) {
  return std::any_of(r.records.begin(), r.records.end(), [&](const StepRecord& s) { return s.phase == p; });
}

// The default (engage_on_overshoot on): a tip that drops into the left common
// carotid on the way over is taken as engaged there; no turn, no pull-back.
TEST(AutopilotPullBack, EngageOnOvershootTakesTheBranchAlreadyOnTheWayOver) {
  ToyWire w;
  w.drop_on_push_once = true;
  const ToyRun r = run_toy(w, AutopilotParams{}, 120.0);
  print_phases(r, "ENGAGE");
  int engagements = 0;
  for (const StepRecord& s : r.records)
    if (s.phase == Phase::Advance && s.phase_before == Phase::Overshoot) {
      ++engagements;
      EXPECT_TRUE(s.in_child);
      EXPECT_EQ(s.tip_branch, r.lcc);
      EXPECT_GT(s.over_distance, s.over_radius + r.params.engage_margin);
    }
  EXPECT_EQ(engagements, 1);
  EXPECT_FALSE(visited(r, Phase::Turn));
  EXPECT_FALSE(visited(r, Phase::PullBack));
  EXPECT_FALSE(visited(r, Phase::Retract));
  EXPECT_EQ(r.retries, 0);
  EXPECT_TRUE(r.reached);
  EXPECT_EQ(r.allocations, 0);
}

// engage_on_overshoot off: the same drop on the way over is a side branch off
// `over` (the child is not on it): backed out of by retract_distance, then the
// overshoot goes on with the next retry offset, and the branch is taken by the
// pull-back.
TEST(AutopilotPullBack, WithoutEngageOnOvershootADropOnTheWayOverIsBackedOutOf) {
  ToyWire w;
  w.drop_on_push_once = true;
  AutopilotParams p;
  p.engage_on_overshoot = false;
  const ToyRun r = run_toy(w, p, 120.0);
  print_phases(r, "NOENGAGE");
  const std::vector<Phase> seq = phase_sequence(r);
  const std::vector<Phase> want = {Phase::Advance, Phase::Overshoot, Phase::Retract, Phase::Overshoot, Phase::Turn,
                                   Phase::PullBack, Phase::Advance, Phase::Hold, Phase::Done};
  EXPECT_EQ(seq, want);
  // The retract started with the tip in the child, past the dwell, and ended
  // with it back on `over` short of the ostium level.
  for (std::size_t i = 1; i < r.records.size(); ++i) {
    if (r.records[i].phase == Phase::Retract && r.records[i - 1].phase == Phase::Overshoot) {
      EXPECT_TRUE(r.records[i].in_child);
      EXPECT_GT(r.records[i].over_distance, r.records[i].over_radius + p.overshoot_wrong_margin);
    }
    if (r.records[i].phase == Phase::Overshoot && r.records[i - 1].phase == Phase::Retract) {
      EXPECT_FALSE(r.records[i].in_child);
      EXPECT_LT(r.records[i].over_sigma, r.plan.junctions.back().level);
    }
  }
  EXPECT_EQ(r.retries, 1);
  EXPECT_TRUE(r.reached);
}

// A tip that never catches the ostium: pulled back past level − pullback_past,
// taken over again with the next rotation offset (one retry per pass), until
// max_retries.
TEST(AutopilotPullBack, AMissedOstiumIsOvershotAgainWithTheNextRotationOffset) {
  ToyWire w;
  w.drop_on_pull = false;
  AutopilotParams p;
  p.max_retries = 2;
  const ToyRun r = run_toy(w, p, 240.0);
  print_phases(r, "MISS");
  const PathJunction& j = r.plan.junctions.back();
  int passes = 0;
  for (std::size_t i = 1; i < r.records.size(); ++i)
    if (r.records[i].phase == Phase::Overshoot && r.records[i].phase_before == Phase::PullBack) {
      ++passes;
      EXPECT_LT(r.records[i].over_sigma, j.level - p.pullback_past);
      EXPECT_GE(r.records[i - 1].over_sigma, j.level - p.pullback_past - 0.0005);  // the first step past it
      EXPECT_EQ(r.records[i].retries, r.records[i - 1].retries + 1);
    }
  EXPECT_EQ(passes, p.max_retries + 1);
  EXPECT_FALSE(r.reached);
  EXPECT_TRUE(r.finished);
  EXPECT_EQ(r.records.back().phase, Phase::GaveUp);
}

}  // namespace
}  // namespace endo::trainer
