// Issue 6 acceptance on the scenario library: every scenarios/*.yaml validates,
// bakes, is solved by the autopilot (target_reached = 1), and its scripted
// careful run scores above every scripted novice run on every safety metric.
//
//
// "Scores above on every safety metric" is read per rubric item: the
// autopilot's and the careful run's item score is at least the novice's on
// every safety item (items every run passes score 100 for all), and the
// safety group score is strictly higher.
//
// left_common_carotid_access is selected by pull-back selection (trainer/
// autopilot.h): its plan must say so (the left common carotid leaves the
// arch's outer curvature), and the run must enter the left common carotid.
// Each scenario costs about 30–90 s of CPU (bake, make_model, 5 runs of
// 20–30 s simulated); the tests below are one per scenario so that ctest runs
// them side by side.
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <numbers>
#include <string>
#include <vector>
#include <cstdio>
#include <iterator>
#include <filesystem>
#include <unistd.h>

#include "tests/allocation_counter.h"
#include "trainer/autopilot.h"
#include "trainer/library.h"
#include "trainer/offline.h"
#include "trainer/scenario.h"
#include "trainer/scenario_model.h"
#include "trainer/scoring.h"
#include "trainer/skill_runs.h"

namespace endo::trainer {
namespace {

namespace fs = std::filesystem;

Score run_and_score(const ScenarioModel& sm, Controller& c, std::vector<Sample>* keep = nullptr) {
  State st = make_state(*sm.model);
  OfflineOptions o;
  o.max_time_s = sm.scenario.limits.time;
  o.sample.target = sm.scenario.targets[0].point;
  o.sample.has_target = true;
  OfflineRun r = run_offline(*sm.model, st, c, o);
  const Score s = score_session(compute_metrics(r.samples, metric_params(sm.scenario)), sm.scenario.rubric);
  if (keep) *keep = std::move(r.samples);
  return s;
}

// The autopilot as the session sees it, watched: heap allocations inside
// next() (none allowed: it runs in the haptic step), the hand's limits on every
// command, and the phases it went through.
class WatchedPilot final : public Controller {
 public:
  explicit WatchedPilot(Autopilot& pilot) : pilot_(pilot) {}
  Input next(const ControlContext& c, Aux& aux) noexcept override {
    const long before = test_support::heap_allocations();
    const Input in = pilot_.next(c, aux);
    allocations += test_support::heap_allocations() - before;
    if (c.step > 0) {
      max_speed = std::max(max_speed, std::abs(in.insertion_m - last_.insertion_m) / c.model.params.dt);
      max_rotation_rate = std::max(max_rotation_rate, std::abs(in.rotation_rad - last_.rotation_rad) / c.model.params.dt);
    }
    last_ = in;
    phases |= 1u << static_cast<unsigned>(pilot_.phase());
    return in;
  }
  bool finished() const noexcept override { return pilot_.finished(); }
  const char* source_name() const noexcept override { return pilot_.source_name(); }
  bool visited(Autopilot::Phase p) const { return (phases >> static_cast<unsigned>(p)) & 1u; }

  long allocations = 0;
  double max_speed = 0.0, max_rotation_rate = 0.0;
  unsigned phases = 0;

 private:
  Autopilot& pilot_;
  Input last_;
};

std::vector<std::string> library_files() {
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(fs::path(ENDO_SOURCE_DIR) / "scenarios"))
    if (e.path().extension() == ".yaml") files.push_back(e.path().filename().string());
  std::sort(files.begin(), files.end());
  return files;
}

// The issue's three: renal cannulation, carotid access over the arch, one from a CT volume.
TEST(LibraryAutopilot, TheLibraryHoldsTheIssuesScenarios) {
  const std::vector<std::string> files = library_files();
  for (const char* f : {"renal_artery_cannulation.yaml", "left_common_carotid_access.yaml", "ct_renal_from_volume.yaml"})
    EXPECT_NE(std::find(files.begin(), files.end(), f), files.end()) << f;
}

class LibraryScenario : public ::testing::TestWithParam<std::string> {};

TEST_P(LibraryScenario, IsSolvedByTheAutopilotAndSeparatesCarefulFromNovice) {
  const std::string name = GetParam();
  const fs::path root = fs::temp_directory_path() / ("endo_library_autopilot_" + std::to_string(getpid()));
  fs::remove_all(root);
  fs::create_directories(root / "scenarios");
  fs::copy_file(fs::path(ENDO_SOURCE_DIR) / "scenarios" / name, root / "scenarios" / name);
  generate_library_volumes(root.string());
  ValidateOptions vo;
  vo.devices_dir = (fs::path(ENDO_SOURCE_DIR) / "assets" / "devices").string();
  const std::string path = (root / "scenarios" / name).string();
  ASSERT_TRUE(validate_scenario_file(path, vo).empty());
  const Scenario sc = load_scenario(path, vo);
  ScenarioModelOptions mo;
  mo.cache_dir = (fs::path(ENDO_SOURCE_DIR) / "out" / "cache").string();
  mo.devices_dir = vo.devices_dir;
  const ScenarioModel sm = build_scenario_model(sc, mo);
  Autopilot pilot(*sm.model, sm.scenario);
  if (name == "left_common_carotid_access.yaml") {
    // The left common carotid leaves the arch's outer curvature (its roof) as a
    // branch narrower than the aorta going on: selected by pull-back.
    const AutopilotPlan& plan = pilot.plan();
    ASSERT_FALSE(plan.junctions.empty());
    const PathJunction& j = plan.junctions.back();
    EXPECT_EQ(sm.model->anatomy->centerline.branches[static_cast<std::size_t>(j.child)].name, "left_common_carotid");
    EXPECT_TRUE(j.pullback);
    EXPECT_GT(j.outer_alignment, 0.8);
    EXPECT_GT(j.steer.z(), 0.7);  // the ostium is cranial: the roof
  }
  std::vector<Sample> samples;
  WatchedPilot watched(pilot);
  const Score pilot_score = run_and_score(sm, watched, &samples);
  EXPECT_TRUE(pilot.reached());
  EXPECT_EQ(watched.allocations, 0);
  EXPECT_LE(watched.max_speed, 0.05 * (1 + 1e-9));                        // m/s, a hand's insertion speed
  EXPECT_LE(watched.max_rotation_rate, std::numbers::pi * (1 + 1e-9));    // rad/s
  if (name == "left_common_carotid_access.yaml") EXPECT_TRUE(watched.visited(Autopilot::Phase::Overshoot));
  else EXPECT_FALSE(watched.visited(Autopilot::Phase::Overshoot));  // no pull-back junction on a renal path
  ScriptedRun careful_run(make_skill_profile(samples, SkillProfile::Careful, sm.scenario.seed, sm.model->params.dt));
  const Score careful = run_and_score(sm, careful_run);
  for (SkillProfile novice : kNoviceProfiles) {
    ScriptedRun nr(make_skill_profile(samples, novice, sm.scenario.seed, sm.model->params.dt));
    const Score n = run_and_score(sm, nr);
    for (std::size_t i = 0; i < n.items.size(); ++i) {
      if (n.items[i].group != MetricGroup::Safety) continue;
      EXPECT_GE(pilot_score.items[i].score, n.items[i].score) << "autopilot " << n.items[i].metric << " vs " << skill_profile_name(novice);
      EXPECT_GE(careful.items[i].score, n.items[i].score) << "careful " << n.items[i].metric << " vs " << skill_profile_name(novice);
    }
    EXPECT_GT(pilot_score.safety, n.safety) << "autopilot vs " << skill_profile_name(novice);
    EXPECT_GT(careful.safety, n.safety) << "careful vs " << skill_profile_name(novice);
    std::printf("[ SCORES   ] %s: autopilot safety %.1f, careful %.1f, %s %.1f\n", name.c_str(), pilot_score.safety,
                careful.safety, skill_profile_name(novice), n.safety);
  }
  fs::remove_all(root);
}

INSTANTIATE_TEST_SUITE_P(Library, LibraryScenario, ::testing::ValuesIn(library_files()),
                         [](const ::testing::TestParamInfo<std::string>& info) {
                           std::string n = fs::path(info.param).stem().string();
                           for (char& c : n)
                             if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
                           return n;
                         });

}  // namespace
}  // namespace endo::trainer
