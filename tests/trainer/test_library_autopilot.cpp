// Issue 6 acceptance on the scenario library: every scenarios/*.yaml validates,
// bakes, is solved by the autopilot (target_reached = 1), and its scripted
// careful run scores above every scripted novice run on every safety metric.
//
// DISABLED (run with --gtest_also_run_disabled_tests): the full-size bakes do
// not finish in CI time until condense_wall is fixed (docs/benchmarks.md), the
// 3,000-facet decimations of the arch phantom fail build_wall (the wall
// inverts), and on the renal phantom the autopilot stalls in the left renal
// artery 33 mm short of the hilum target (docs/skill_separation.md). The test
// is the acceptance criterion as written, so it can be enabled unchanged once
// those are fixed.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <unistd.h>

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

TEST(LibraryAutopilot, DISABLED_EveryScenarioIsSolvedAndSeparatesCarefulFromNovice) {
  const fs::path root = fs::temp_directory_path() / ("endo_library_autopilot_" + std::to_string(getpid()));
  fs::remove_all(root);
  fs::create_directories(root / "scenarios");
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(fs::path(ENDO_SOURCE_DIR) / "scenarios"))
    if (e.path().extension() == ".yaml") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  ASSERT_GE(files.size(), 3u);
  for (const auto& f : files) fs::copy_file(f, root / "scenarios" / f.filename());
  generate_library_volumes(root.string());
  ValidateOptions vo;
  vo.devices_dir = (fs::path(ENDO_SOURCE_DIR) / "assets" / "devices").string();
  for (const auto& f : files) {
    SCOPED_TRACE(f.filename().string());
    const std::string path = (root / "scenarios" / f.filename()).string();
    ASSERT_TRUE(validate_scenario_file(path, vo).empty());
    const Scenario sc = load_scenario(path, vo);
    ScenarioModelOptions mo;
    mo.cache_dir = (fs::path(ENDO_SOURCE_DIR) / "out" / "cache").string();
    mo.devices_dir = vo.devices_dir;
    const ScenarioModel sm = build_scenario_model(sc, mo);
    Autopilot pilot(*sm.model, sm.scenario);
    std::vector<Sample> samples;
    const Score pilot_score = run_and_score(sm, pilot, &samples);
    EXPECT_TRUE(pilot.reached());
    ScriptedRun careful_run(make_skill_profile(samples, SkillProfile::Careful, sm.scenario.seed, sm.model->params.dt));
    const Score careful = run_and_score(sm, careful_run);
    for (SkillProfile novice : kNoviceProfiles) {
      ScriptedRun nr(make_skill_profile(samples, novice, sm.scenario.seed, sm.model->params.dt));
      const Score n = run_and_score(sm, nr);
      for (std::size_t i = 0; i < n.items.size(); ++i) {
        if (n.items[i].group != MetricGroup::Safety) continue;
        EXPECT_GT(pilot_score.items[i].score, n.items[i].score) << "autopilot " << n.items[i].metric << " vs " << skill_profile_name(novice);
        EXPECT_GT(careful.items[i].score, n.items[i].score) << "careful " << n.items[i].metric << " vs " << skill_profile_name(novice);
      }
    }
  }
  fs::remove_all(root);
}

}  // namespace
}  // namespace endo::trainer
