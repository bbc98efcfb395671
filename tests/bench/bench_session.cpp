// Headless sessions (issue 6 item 4): run_session in fast mode, rendering off,
// recording to SQLite, measured as simulated seconds per wall second
// ("x_real_time", target ≥ 5 on the renal scenario).
//
//   BM_SessionSmallRenal       the decimated small renal phantom of the step
//                              tests (151-node test wire), 4 s scripted push
//   BM_SessionRenalScenario    scenarios/renal_artery_cannulation.yaml as
//                              `endotrainer run --autopilot --fast` (scripts/run)
//                              runs it: bake cached in out/cache of the source
//                              tree, the autopilot to the target and its hold.
//                              Skipped (with a message)
//                              when ENDO_BENCH_RENAL is not set: the full bake
//                              takes minutes without a cache.
#include <benchmark/benchmark.h>
#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>

#include "haptics/scripted_device.h"
#include "trainer/autopilot.h"
#include "tests/step/step_fixtures.h"
#include "trainer/offline.h"
#include "trainer/recorder.h"
#include "trainer/scenario.h"
#include "trainer/scenario_model.h"
#include "trainer/session.h"

namespace {

using namespace endo;
using namespace endo::trainer;

std::string temp_db(const char* tag) {
  const auto p = std::filesystem::temp_directory_path() / (std::string("endo_bench_session_") + tag + "_" +
                                                           std::to_string(getpid()) + ".sqlite");
  std::filesystem::remove(p);
  return p.string();
}

// Runs sessions from make_controller() and reports x real time.
template <class MakeController>
void run_sessions(benchmark::State& bs, const ScenarioModel& sm, MakeController make_controller, const char* tag) {
  const std::string db_path = temp_db(tag);
  double sim = 0.0, wall = 0.0, cpu = 0.0;
  std::int64_t steps = 0;
  for (auto _ : bs) {
    SessionDatabase db(db_path);
    auto c = make_controller();
    SessionConfig cfg;
    cfg.mode = SessionMode::Fast;
    cfg.controller = c.get();
    cfg.db = &db;
    const SessionResult r = run_session(sm, cfg);
    sim += r.sim_time_s;
    wall += r.wall_s;
    cpu += r.haptic_cpu_s;
    steps += r.steps;
    benchmark::DoNotOptimize(r.final_digest);
  }
  bs.counters["x_real_time"] = wall > 0.0 ? sim / wall : 0.0;
  bs.counters["us_per_step"] = steps > 0 ? wall / static_cast<double>(steps) * 1e6 : 0.0;
  // The haptic thread's CPU time: what the step costs when the machine is shared.
  bs.counters["x_real_time_cpu"] = cpu > 0.0 ? sim / cpu : 0.0;
  bs.counters["sim_s"] = sim / static_cast<double>(bs.iterations());
  for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(db_path + suffix);
}

void run(benchmark::State& bs, const ScenarioModel& sm, const char* script_text, const char* tag) {
  run_sessions(
      bs, sm,
      [script_text] {
        return std::make_unique<ScriptController>(
            haptics::parse_script(script_text, haptics::DeviceKind::Coaxial2Dof, "bench script"));
      },
      tag);
}

void BM_SessionSmallRenal(benchmark::State& bs) {
  static const ScenarioModel sm = [] {
    ScenarioModel m;
    m.model = std::shared_ptr<const Model>(&step_testing::renal_model(), [](const Model*) {});
    m.scenario.id = "small_renal_bench";
    m.scenario.limits.time = 600.0;
    return m;
  }();
  run(bs, sm, "0 0 0 1\n4 80 180 1\n", "small");
}
BENCHMARK(BM_SessionSmallRenal)->Unit(benchmark::kSecond)->Iterations(1)->Repetitions(3)->UseRealTime();

// The same stream through run_offline (no threads, no recording): the
// session's overhead is the difference.
void BM_OfflineSmallRenal(benchmark::State& bs) {
  const Model& model = step_testing::renal_model();
  double sim = 0.0, wall = 0.0, cpu = 0.0;
  for (auto _ : bs) {
    ScriptController c(haptics::parse_script("0 0 0 1\n4 80 180 1\n", haptics::DeviceKind::Coaxial2Dof, "bench script"));
    State st = make_state(model);
    const auto t0 = std::chrono::steady_clock::now();
    timespec c0{}, c1{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c0);
    const OfflineRun r = run_offline(model, st, c, OfflineOptions{});
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c1);
    wall += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    cpu += static_cast<double>(c1.tv_sec - c0.tv_sec) + 1e-9 * static_cast<double>(c1.tv_nsec - c0.tv_nsec);
    sim += static_cast<double>(r.steps) * model.params.dt;
    benchmark::DoNotOptimize(r.final_digest);
  }
  bs.counters["x_real_time"] = wall > 0.0 ? sim / wall : 0.0;
  bs.counters["x_real_time_cpu"] = cpu > 0.0 ? sim / cpu : 0.0;
}
BENCHMARK(BM_OfflineSmallRenal)->Unit(benchmark::kSecond)->Iterations(1)->Repetitions(3)->UseRealTime();

void BM_SessionRenalScenario(benchmark::State& bs) {
  if (std::getenv("ENDO_BENCH_RENAL") == nullptr) {
    bs.SkipWithError("set ENDO_BENCH_RENAL=1 (the full renal bake takes minutes without out/cache)");
    return;
  }
  static const ScenarioModel sm = [] {
    const std::string root = ENDO_SOURCE_DIR;
    ScenarioModelOptions mo;
    mo.cache_dir = root + "/out/cache";
    return build_scenario_model(load_scenario(root + "/scenarios/renal_artery_cannulation.yaml"), mo);
  }();
  run_sessions(bs, sm, [] { return std::make_unique<Autopilot>(*sm.model, sm.scenario, 0); }, "renal");
}
BENCHMARK(BM_SessionRenalScenario)->Unit(benchmark::kSecond)->Iterations(1)->Repetitions(2)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
