// `endotrainer run | replay | score | report` end to end (issue 6 item 8): the
// exit codes each --help documents, on a small scenario (the decimated small
// renal phantom, a 1.5 s script): 3 = completed but not passed, 0 = replay
// identical, 5 = replay mismatch after one recorded byte is changed, 1 = a
// changed scenario file, 4 = interrupted by SIGINT, 2 = usage; the reports
// `run` and `report` write.
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "trainer/recorder.h"

namespace {

namespace fs = std::filesystem;

// Tests run in <build>/tests (tests/CMakeLists.txt); the command is <build>/bin/endotrainer.
// ctest runs the tests of this file as parallel processes: each test works in
// its own folder (kWork, set per test); they share the bake cache (its writes
// are atomic, engine/file_util.h).
const fs::path kBinary = fs::absolute("../bin/endotrainer");
const fs::path kRoot = fs::absolute("session_cli");
fs::path kWork;

struct Outcome {
  int code = -1;
  std::string out, err;
};

pid_t spawn(const std::vector<std::string>& args, const fs::path& out, const fs::path& err) {
  const pid_t pid = fork();
  if (pid == 0) {
    if (!freopen(out.c_str(), "w", stdout) || !freopen(err.c_str(), "w", stderr)) _exit(127);
    if (chdir(kWork.c_str()) != 0) _exit(127);
    std::vector<char*> argv;
    std::string bin = kBinary.string();
    argv.push_back(bin.data());
    std::vector<std::string> copy = args;
    for (std::string& a : copy) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(bin.c_str(), argv.data());
    _exit(127);
  }
  return pid;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

Outcome finish(pid_t pid) {
  Outcome r;
  int status = 0;
  waitpid(pid, &status, 0);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  r.out = slurp(kWork / "out.txt");
  r.err = slurp(kWork / "err.txt");
  return r;
}

Outcome endotrainer(const std::vector<std::string>& args) {
  return finish(spawn(args, kWork / "out.txt", kWork / "err.txt"));
}

// The renal scenario made small: 0.8 mm grid, supersampling 2, 3000 facets.
void write_scenario(const fs::path& path, double max_force_n = 1.5) {
  std::ofstream f(path);
  f << "endotrainer_scenario: 1\nid: cli_small_renal\ntitle: small renal\n"
       "anatomy:\n  phantom:\n    kind: renal\n    spacing_mm: 0.8\n    supersampling: 2\n"
       "bake:\n  decimate_to_facets: 3000\n"
       "grading:\n  w_s_mm: 1\n  w_d_mm: 1\n"
       "targets:\n  - name: left_renal_hilum\n    branch: left_renal\n    success_radius_mm: 4\n"
       "device:\n  preset: standard_035_angled\n"
       "limits:\n  time_s: 600\n  fluoroscopy_time_s: 300\n  contrast_ml: 50\n  max_force_n: "
    << max_force_n
    << "\n  perforation_force_n: 3.0\n  perforation_dwell_s: 0.2\n"
       "scoring:\n  metrics:\n"
       "    - {metric: target_reached, threshold: 1, better: higher, weight: 1, group: efficiency, required: true}\n"
       "    - {metric: fluoroscopy_time_s, threshold: 60, better: lower, weight: 1, group: efficiency}\n";
}

class SessionCli : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(kBinary)) GTEST_SKIP() << kBinary << " is not built (build the endotrainer target)";
    kWork = kRoot / ::testing::UnitTest::GetInstance()->current_test_info()->name();
    fs::remove_all(kWork);
    fs::create_directories(kWork / "scenarios");
    fs::create_directories(kRoot / "cache");
    fs::create_directory_symlink(fs::path(ENDO_SOURCE_DIR) / "assets", kWork / "assets");
    fs::create_directory_symlink(kRoot / "cache", kWork / "cache");
    write_scenario(kWork / "scenarios" / "small.yaml");
    std::ofstream(kWork / "push.txt") << "0 0 0 0\n0.5 12 0 1\n1.5 37 90 0\n";
    std::ofstream(kWork / "long.txt") << "0 0 0 0\n300 150 180 0\n";
  }
  void TearDown() override {
    if (!HasFailure() && !kWork.empty()) fs::remove_all(kWork);  // kept for inspection when a test failed
  }
};

TEST_F(SessionCli, UsageAndHelp) {
  for (const char* cmd : {"run", "replay", "score", "report"}) {
    const Outcome h = endotrainer({cmd, "--help"});
    EXPECT_EQ(h.code, 0) << cmd;
    EXPECT_NE(h.out.find("exit codes"), std::string::npos) << cmd << ": " << h.out;
  }
  EXPECT_EQ(endotrainer({"run", "scenarios/small.yaml"}).code, 2);  // no input
  EXPECT_EQ(endotrainer({"run", "scenarios/small.yaml", "--script", "push.txt", "--udp", "5000"}).code, 2);
  EXPECT_EQ(endotrainer({"run", "scenarios/small.yaml", "--udp", "5000", "--fast"}).code, 2);
  EXPECT_EQ(endotrainer({"replay"}).code, 2);
  const Outcome missing = endotrainer({"run", "scenarios/small.yaml", "--script", "nope.txt"});
  EXPECT_EQ(missing.code, 1);
  EXPECT_NE(missing.err.find("nope.txt"), std::string::npos) << missing.err;
}

TEST_F(SessionCli, RunReplayScoreAndTheirExitCodes) {
  // The target is not reached in 1.5 s: completed but not passed.
  const Outcome run = endotrainer(
      {"run", "scenarios/small.yaml", "--script", "push.txt", "--db", "s.sqlite", "--cache", "cache", "--out", "report1"});
  ASSERT_EQ(run.code, 3) << run.out << run.err;
  EXPECT_NE(run.out.find("session 1: complete (controller finished)"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("NOT PASSED"), std::string::npos) << run.out;
  // The report of the session, where the output says.
  EXPECT_NE(run.out.find("report: report1/report.html"), std::string::npos) << run.out;
  const std::string json = slurp(kWork / "report1" / "report.json");
  EXPECT_NE(json.find("\"endotrainer_report\":1"), std::string::npos) << json.substr(0, 200);
  EXPECT_NE(json.find("\"sample_count\":1502"), std::string::npos);  // 1.5 s script: steps 0…1501
  EXPECT_TRUE(fs::exists(kWork / "report1" / "report.html"));

  const Outcome replay = endotrainer({"replay", "s.sqlite", "--cache", "cache"});
  EXPECT_EQ(replay.code, 0) << replay.out << replay.err;
  EXPECT_NE(replay.out.find("samples: identical, bit for bit"), std::string::npos) << replay.out;
  EXPECT_NE(replay.out.find("final state digest"), std::string::npos);

  const Outcome score = endotrainer({"score", "s.sqlite", "--session", "1"});
  EXPECT_EQ(score.code, 3) << score.out << score.err;
  EXPECT_NE(score.out.find("target_reached"), std::string::npos) << score.out;

  // One recorded byte changed (batch 3, sample 10, the tip's x): a mismatch.
  {
    sqlite3* h = nullptr;
    ASSERT_EQ(sqlite3_open((kWork / "s.sqlite").c_str(), &h), SQLITE_OK);
    const int offset = 10 * static_cast<int>(endo::trainer::kSampleRecordBytes) + 24 + 1;  // time, insertion, rotation, then tip x
    const std::string sql = "UPDATE sample_batches SET data = substr(data, 1, " + std::to_string(offset) +
                            ") || x'5a' || substr(data, " + std::to_string(offset + 2) + ") WHERE session_id = 1 AND batch = 3";
    ASSERT_EQ(sqlite3_exec(h, sql.c_str(), nullptr, nullptr, nullptr), SQLITE_OK) << sqlite3_errmsg(h);
    sqlite3_close(h);
  }
  const Outcome bad = endotrainer({"replay", "s.sqlite", "--session", "1", "--cache", "cache"});
  EXPECT_EQ(bad.code, 5) << bad.out << bad.err;
  EXPECT_NE(bad.out.find("first at step 310: tip_position.x"), std::string::npos) << bad.out;

  // The autopilot: 2 s of it (the time limit ends the session), replayed bit for bit.
  const Outcome ap = endotrainer({"run", "scenarios/small.yaml", "--autopilot", "--max-time-s", "2", "--db", "ap.sqlite",
                                  "--cache", "cache", "--out", "report_ap"});
  EXPECT_EQ(ap.code, 3) << ap.out << ap.err;  // target not reached in 2 s
  EXPECT_NE(ap.out.find("complete (time limit reached)"), std::string::npos) << ap.out;
  {
    endo::trainer::SessionDatabase adb((kWork / "ap.sqlite").string());
    const auto info = adb.session(1);
    EXPECT_EQ(info.input_source, "autopilot");
    EXPECT_EQ(info.samples, 2000);
  }
  const Outcome ap_replay = endotrainer({"replay", "ap.sqlite", "--cache", "cache"});
  EXPECT_EQ(ap_replay.code, 0) << ap_replay.out << ap_replay.err;

  // The scenario file edited since: refused (bad input).
  write_scenario(kWork / "scenarios" / "small.yaml", 1.4);
  const Outcome changed = endotrainer({"replay", "s.sqlite", "--session", "1", "--cache", "cache"});
  write_scenario(kWork / "scenarios" / "small.yaml");
  EXPECT_EQ(changed.code, 1) << changed.out << changed.err;
  EXPECT_NE(changed.err.find("changed since it was recorded"), std::string::npos) << changed.err;
}

TEST_F(SessionCli, RenderWritesEveryFrameAndTheReportHasKeyFrames) {
  const Outcome r = endotrainer({"run", "scenarios/small.yaml", "--script", "push.txt", "--db", "render.sqlite", "--cache",
                                 "cache", "--out", "report3", "--render", "--frames", "frames", "--max-time-s", "1"});
  ASSERT_EQ(r.code, 3) << r.out << r.err;
  const std::string html = slurp(kWork / "report3" / "report.html");
  if (r.err.find("render: visual thread on") != std::string::npos) {
    // The report's key frames (the session replayed and both views drawn at
    // each key moment, the last one its end), and every frame the visual
    // thread rendered as a numbered PNG.
    std::size_t pngs = 0;
    for (std::size_t at = html.find("data:image/png"); at != std::string::npos; at = html.find("data:image/png", at + 1)) ++pngs;
    EXPECT_GE(pngs, 2u);
    EXPECT_EQ(pngs % 2, 0u);
    EXPECT_NE(r.err.find("key frames: " + std::to_string(pngs / 2) + " moments, " + std::to_string(pngs) + " frames"),
              std::string::npos) << r.err;
    EXPECT_NE(html.find("fluoroscopy: "), std::string::npos);
    EXPECT_NE(html.find("3D view: "), std::string::npos);
    EXPECT_NE(html.find("end of the session</figcaption>"), std::string::npos);  // the last moment (maybe merged)
    EXPECT_TRUE(fs::exists(kWork / "frames" / "fluoro_000001.png"));
    EXPECT_TRUE(fs::exists(kWork / "frames" / "view3d_000001.png"));
    // run_timing.json counts the frames the visual thread rendered: one PNG per view each.
    const std::string timing = slurp(kWork / "report3" / "run_timing.json");
    std::size_t fluoro_pngs = 0, view3d_pngs = 0;
    for (const auto& e : fs::directory_iterator(kWork / "frames")) {
      if (e.path().filename().string().rfind("fluoro_", 0) == 0) ++fluoro_pngs;
      if (e.path().filename().string().rfind("view3d_", 0) == 0) ++view3d_pngs;
    }
    EXPECT_NE(timing.find("\"mode\": \"fast\""), std::string::npos) << timing;
    // The 3D view every rendered tick, the fluoroscopy when a pulse was due (pulsed, last image held).
    EXPECT_NE(timing.find("\"frames_rendered\": " + std::to_string(view3d_pngs) + ","), std::string::npos) << timing;
    EXPECT_NE(timing.find("\"fluoro_frames\": " + std::to_string(fluoro_pngs) + ","), std::string::npos) << timing;
    EXPECT_NE(timing.find("\"view3d_frames\": " + std::to_string(view3d_pngs) + ","), std::string::npos) << timing;
    EXPECT_GE(fluoro_pngs, 1u);
    EXPECT_NE(timing.find("\"real_time_factor\": "), std::string::npos) << timing;
    EXPECT_NE(r.err.find("render: " + std::to_string(view3d_pngs) + " frames in "), std::string::npos) << r.err;
  } else {
    // Without EGL the session runs without video and says so.
    EXPECT_NE(r.err.find("render: no visual thread"), std::string::npos) << r.err;
    EXPECT_EQ(html.find("data:image/png"), std::string::npos);
  }
  EXPECT_EQ(endotrainer({"run", "scenarios/small.yaml", "--script", "push.txt", "--frames", "x"}).code, 2);
}

TEST_F(SessionCli, SigintFinishesTheSessionAsIncomplete) {
  const fs::path db = kWork / "int.sqlite";
  const pid_t pid = spawn({"run", "scenarios/small.yaml", "--script", "long.txt", "--db", "int.sqlite", "--cache", "cache"},
                          kWork / "out.txt", kWork / "err.txt");
  // Wait until the session has committed a batch (the bake may come first).
  bool started = false;
  for (int i = 0; i < 6000 && !started; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    if (!fs::exists(db)) continue;
    sqlite3* h = nullptr;
    if (sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK) {
      sqlite3_stmt* s = nullptr;
      if (sqlite3_prepare_v2(h, "SELECT COUNT(*) FROM sample_batches", -1, &s, nullptr) == SQLITE_OK &&
          sqlite3_step(s) == SQLITE_ROW && sqlite3_column_int(s, 0) > 0)
        started = true;
      sqlite3_finalize(s);
    }
    sqlite3_close(h);
  }
  ASSERT_TRUE(started) << slurp(kWork / "err.txt");
  ASSERT_EQ(kill(pid, SIGINT), 0);
  const Outcome r = finish(pid);
  EXPECT_EQ(r.code, 4) << r.out << r.err;
  EXPECT_NE(r.out.find("incomplete (interrupted (signal 2))"), std::string::npos) << r.out;
  endo::trainer::SessionDatabase sdb(db.string());
  const auto sessions = sdb.sessions();
  ASSERT_EQ(sessions.size(), 1u);
  EXPECT_EQ(sessions[0].status, endo::trainer::SessionStatus::Incomplete);
  EXPECT_TRUE(sessions[0].has_final_digest);
  EXPECT_GT(sessions[0].samples, 0);
  // An incomplete session still gets its report.
  const Outcome rep = endotrainer({"report", "int.sqlite", "--out", "report2", "--cache", "cache"});
  EXPECT_EQ(rep.code, 0) << rep.out << rep.err;
  EXPECT_NE(slurp(kWork / "report2" / "report.json").find("\"status\":\"incomplete\""), std::string::npos);
  EXPECT_TRUE(fs::exists(kWork / "report2" / "report.html"));
}

}  // namespace
