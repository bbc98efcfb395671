// Session recorder: bit-exact round trip, crash safety under SIGKILL (issue 6
// acceptance), recovery of dead sessions, bad database paths.
#include <gtest/gtest.h>

#include <signal.h>
#include <sqlite3.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>

#include "engine/error.h"
#include "trainer/recorder.h"

namespace endo::trainer {
namespace {

namespace fs = std::filesystem;

class TempDir {
 public:
  explicit TempDir(const std::string& tag) {
    path_ = fs::temp_directory_path() / ("endo_recorder_" + tag + "_" + std::to_string(getpid()));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::permissions(path_, fs::perms::owner_all, fs::perm_options::add, ec);
    fs::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// A deterministic sample i with every field exercised, including values whose
// bits a text round trip would lose (non-terminating binary fractions,
// subnormals, −0, infinity, NaN payload-free quiet NaN in the target distance).
Sample sample(std::uint64_t i) {
  std::mt19937_64 rng(i * 0x9E3779B97F4A7C15ull + 1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Sample s;
  s.time = static_cast<double>(i) * 1e-3;
  s.insertion = 0.3 * u(rng);
  s.rotation = 3.0 * u(rng);
  s.tip_position = {0.1 * u(rng), 0.1 * u(rng), 0.1 * u(rng)};
  s.tip_speed = std::abs(u(rng)) * 0.05;
  s.feedback_force = i % 7 == 0 ? 4.9e-324 : std::abs(u(rng));
  s.contact_force = i % 11 == 0 ? -0.0 : std::abs(u(rng)) * 3.0;
  s.contact_count = static_cast<std::int32_t>(rng() % 40) - (i % 13 == 0 ? 100 : 0);
  s.grade = static_cast<anatomy::Grade>(i % 4);
  s.fluoroscopy_on = i % 3 == 0;
  s.contrast_flow = i % 5 == 0 ? 2e-6 : 0.0;
  s.target_distance = i % 17 == 0 ? std::numeric_limits<double>::infinity() : std::abs(u(rng)) * 0.2;
  return s;
}

bool bit_equal(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

void expect_bit_equal(const Sample& a, const Sample& b, std::uint64_t i) {
  EXPECT_TRUE(bit_equal(a.time, b.time)) << i;
  EXPECT_TRUE(bit_equal(a.insertion, b.insertion)) << i;
  EXPECT_TRUE(bit_equal(a.rotation, b.rotation)) << i;
  for (int k = 0; k < 3; ++k) EXPECT_TRUE(bit_equal(a.tip_position[k], b.tip_position[k])) << i;
  EXPECT_TRUE(bit_equal(a.tip_speed, b.tip_speed)) << i;
  EXPECT_TRUE(bit_equal(a.feedback_force, b.feedback_force)) << i;
  EXPECT_TRUE(bit_equal(a.contact_force, b.contact_force)) << i;
  EXPECT_EQ(a.contact_count, b.contact_count) << i;
  EXPECT_EQ(a.grade, b.grade) << i;
  EXPECT_EQ(a.fluoroscopy_on, b.fluoroscopy_on) << i;
  EXPECT_TRUE(bit_equal(a.contrast_flow, b.contrast_flow)) << i;
  EXPECT_TRUE(bit_equal(a.target_distance, b.target_distance)) << i;
}

SessionStart start(const char* source = "script") {
  SessionStart s;
  s.scenario_id = "renal_artery_cannulation";
  s.scenario_digest = 0xFEDCBA9876543210ull;
  s.seed = 0xFFFFFFFFFFFFFFFFull;  // the full uint64 range survives SQLite's signed INTEGER
  s.input_source = source;
  return s;
}

TEST(Recorder, SampleEncodingIsBitExact) {
  unsigned char buf[kSampleRecordBytes + 1];
  buf[kSampleRecordBytes] = 0xA5;  // sentinel: the record is exactly kSampleRecordBytes
  for (std::uint64_t i = 0; i < 500; ++i) {
    const Sample s = sample(i);
    encode_sample(s, buf);
    EXPECT_EQ(buf[kSampleRecordBytes], 0xA5);
    expect_bit_equal(decode_sample(buf), s, i);
  }
  // Little-endian on disk: the time 1.0 (0x3FF0000000000000) ends with 0xF0 0x3F.
  Sample one;
  one.time = 1.0;
  encode_sample(one, buf);
  EXPECT_EQ(buf[6], 0xF0);
  EXPECT_EQ(buf[7], 0x3F);
}

TEST(Recorder, RoundTripSamplesEventsMetricsScores) {
  TempDir dir("roundtrip");
  const std::string path = dir.file("sessions.db");
  std::int64_t id = 0;
  std::vector<Event> events;
  {
    SessionDatabase db(path);
    const std::int64_t trainee = db.trainee("A. Trainee");
    EXPECT_EQ(db.trainee("A. Trainee"), trainee);
    SessionStart st = start();
    st.trainee_id = trainee;
    SessionWriter w(db, st);
    id = w.session_id();
    for (std::uint64_t i = 0; i < 1234; ++i) {
      w.append(sample(i));
      if (i % 97 == 0) {
        const Event e{sample(i).time, static_cast<EventKind>(i % 10), static_cast<std::int32_t>(i), i * 0.5};
        w.append_event(e);
        events.push_back(e);
      }
    }
    EXPECT_EQ(w.committed_batches(), 12);  // 12 full batches of 100, 34 buffered
    w.finish();
    EXPECT_EQ(w.committed_batches(), 13);
    Metrics m;
    m.path_length = 0.123;
    m.sparc = -1.41403;
    m.time_to_target = std::nan("");
    db.store_metrics(id, m);
    db.store_metrics(id, m);  // replaces, no duplicate rows
    Score sc;
    sc.items.push_back({"path_length_mm", MetricGroup::Efficiency, 0.123, 0.4, Direction::LowerIsBetter, 2.0, true, true, 100.0});
    sc.efficiency = 100.0;
    sc.safety = std::nan("");
    sc.overall = 100.0;
    sc.passed = true;
    db.store_score(id, sc);
  }
  SessionDatabase db(path);
  EXPECT_TRUE(db.recovered_sessions().empty());
  const SessionInfo info = db.session(id);
  EXPECT_EQ(info.status, SessionStatus::Complete);
  EXPECT_EQ(info.scenario_id, "renal_artery_cannulation");
  EXPECT_EQ(info.scenario_digest, 0xFEDCBA9876543210ull);
  EXPECT_EQ(info.seed, 0xFFFFFFFFFFFFFFFFull);
  EXPECT_EQ(info.input_source, "script");
  EXPECT_EQ(info.batches, 13);
  EXPECT_EQ(info.samples, 1234);
  EXPECT_FALSE(info.ended_utc.empty());
  const std::vector<Sample> back = db.load_samples(id);
  ASSERT_EQ(back.size(), 1234u);
  for (std::uint64_t i = 0; i < back.size(); ++i) expect_bit_equal(back[i], sample(i), i);
  const std::vector<Event> ev = db.load_events(id);
  ASSERT_EQ(ev.size(), events.size());
  for (std::size_t i = 0; i < ev.size(); ++i) {
    EXPECT_EQ(ev[i].kind, events[i].kind);
    EXPECT_EQ(ev[i].value, events[i].value);
    EXPECT_TRUE(bit_equal(ev[i].time, events[i].time));
    EXPECT_TRUE(bit_equal(ev[i].magnitude, events[i].magnitude));
  }
  const auto metrics = db.load_metrics(id);
  EXPECT_EQ(metrics.size(), metric_catalogue().size());
  for (const auto& [name, value] : metrics) {
    if (name == "path_length_mm") {
      EXPECT_EQ(value, 0.123);
    } else if (name == "sparc") {
      EXPECT_EQ(value, -1.41403);
    } else if (name == "time_to_target_s") {
      EXPECT_TRUE(std::isnan(value));
    }
  }
  const ScoreSummary s = db.load_score(id);
  EXPECT_TRUE(s.passed);
  EXPECT_EQ(s.overall, 100.0);
  EXPECT_TRUE(std::isnan(s.safety));
  ASSERT_EQ(s.items.size(), 1u);
  EXPECT_EQ(s.items[0].metric, "path_length_mm");
  EXPECT_EQ(s.items[0].weight, 2.0);
  EXPECT_TRUE(s.items[0].required);
}

TEST(Recorder, DatabaseIsWalAndSchemaVersioned) {
  TempDir dir("pragma");
  const std::string path = dir.file("s.db");
  { SessionDatabase db(path); }
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &h), SQLITE_OK);
  auto scalar = [&](const char* sql) {
    sqlite3_stmt* s = nullptr;
    sqlite3_prepare_v2(h, sql, -1, &s, nullptr);
    std::string out;
    if (sqlite3_step(s) == SQLITE_ROW) out = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
    sqlite3_finalize(s);
    return out;
  };
  EXPECT_EQ(scalar("PRAGMA journal_mode"), "wal");
  EXPECT_EQ(scalar("PRAGMA user_version"), std::to_string(kRecorderSchemaVersion));
  // A database from a newer endotrainer is refused, not silently misread.
  sqlite3_exec(h, "PRAGMA user_version = 99", nullptr, nullptr, nullptr);
  sqlite3_close(h);
  try {
    SessionDatabase db(path);
    FAIL() << "opened a schema from the future";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), path);
    EXPECT_NE(std::string(e.what()).find("schema version 99"), std::string::npos) << e.what();
  }
}

// Issue 6 acceptance: a recording session killed with SIGKILL keeps every
// committed batch intact and is marked incomplete.
TEST(Recorder, SigkillKeepsCommittedBatchesAndMarksIncomplete) {
  TempDir dir("crash");
  const std::string path = dir.file("sessions.db");
  constexpr int kBatchesBeforeKill = 5;
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    close(fds[0]);
    try {
      SessionDatabase db(path);
      SessionWriter w(db, start("autopilot"));
      const std::int64_t id = w.session_id();
      if (write(fds[1], &id, sizeof id) != sizeof id) _exit(3);
      // Record forever; report each committed batch through the pipe.
      for (std::uint64_t i = 0;; ++i) {
        const std::int64_t before = w.committed_batches();
        w.append(sample(i));
        if (i % 50 == 0) w.append_event({sample(i).time, EventKind::GradeChange, static_cast<std::int32_t>(i), 0.0});
        const std::int64_t after = w.committed_batches();
        if (after != before && write(fds[1], &after, sizeof after) != sizeof after) _exit(4);
      }
    } catch (...) {
      _exit(2);
    }
  }
  close(fds[1]);
  std::int64_t id = 0, committed = 0;
  ASSERT_EQ(read(fds[0], &id, sizeof id), static_cast<ssize_t>(sizeof id));
  while (committed < kBatchesBeforeKill) ASSERT_EQ(read(fds[0], &committed, sizeof committed), static_cast<ssize_t>(sizeof committed));
  // The child is mid-run: it keeps appending samples (and committing batches) until killed.
  ASSERT_EQ(kill(child, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "the child died otherwise: " << status;
  // Batches it reported after our last read are committed too.
  std::int64_t more = 0;
  while (read(fds[0], &more, sizeof more) == static_cast<ssize_t>(sizeof more)) committed = more;
  close(fds[0]);

  SessionDatabase db(path);
  ASSERT_EQ(db.recovered_sessions(), std::vector<std::int64_t>{id});
  const SessionInfo info = db.session(id);
  EXPECT_EQ(info.status, SessionStatus::Incomplete);
  EXPECT_EQ(info.input_source, "autopilot");
  EXPECT_TRUE(info.ended_utc.empty());
  // Every committed batch is there, whole; at most one more committed between
  // its pipe write and the kill.
  EXPECT_GE(info.batches, committed);
  EXPECT_LE(info.batches, committed + 1);
  const std::vector<Sample> back = db.load_samples(id);
  ASSERT_EQ(back.size(), static_cast<std::size_t>(info.batches) * 100u);
  for (std::uint64_t i = 0; i < back.size(); ++i) expect_bit_equal(back[i], sample(i), i);
  // The events committed with those batches: one per 50 samples.
  const std::vector<Event> ev = db.load_events(id);
  EXPECT_EQ(ev.size(), back.size() / 50);
  for (std::size_t k = 0; k < ev.size(); ++k) EXPECT_EQ(ev[k].value, static_cast<std::int32_t>(50 * k));
  // The file is a sound database.
  sqlite3* h = db.handle();
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(h, "PRAGMA integrity_check", -1, &s, nullptr);
  ASSERT_EQ(sqlite3_step(s), SQLITE_ROW);
  EXPECT_STREQ(reinterpret_cast<const char*>(sqlite3_column_text(s, 0)), "ok");
  sqlite3_finalize(s);
  // A second open finds nothing more to recover.
  SessionDatabase again(path);
  EXPECT_TRUE(again.recovered_sessions().empty());
}

TEST(Recorder, LiveWriterIsNotRecoveredAndAbandonedWriterIsIncomplete) {
  TempDir dir("live");
  const std::string path = dir.file("s.db");
  SessionDatabase db(path);
  auto w = std::make_unique<SessionWriter>(db, start());
  for (std::uint64_t i = 0; i < 150; ++i) w->append(sample(i));
  // Another connection of this (live) process must not steal the session.
  {
    SessionDatabase other(path);
    EXPECT_TRUE(other.recovered_sessions().empty());
    EXPECT_EQ(other.session(w->session_id()).status, SessionStatus::Running);
    EXPECT_EQ(other.session(w->session_id()).samples, 100);  // the second batch is still buffered
  }
  const std::int64_t id = w->session_id();
  w.reset();  // destroyed without finish(): flushed and marked incomplete
  EXPECT_EQ(db.session(id).status, SessionStatus::Incomplete);
  EXPECT_EQ(db.load_samples(id).size(), 150u);
}

TEST(Recorder, BadDatabasePathsGiveClearErrors) {
  TempDir dir("bad");
  auto message = [](const std::string& p) {
    try {
      SessionDatabase db(p);
    } catch (const InputError& e) {
      EXPECT_EQ(e.where(), p);
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message(dir.file("no/such/folder/s.db")).find("does not exist"), std::string::npos);
  EXPECT_NE(message(dir.path().string()).find("a directory"), std::string::npos);
  std::ofstream(dir.file("text.db")) << "this is not a database, just some text that is long enough to have a header";
  EXPECT_NE(message(dir.file("text.db")).find("not a database"), std::string::npos) << message(dir.file("text.db"));
  if (geteuid() != 0) {
    fs::create_directories(dir.path() / "ro");
    fs::permissions(dir.path() / "ro", fs::perms::owner_read | fs::perms::owner_exec);
    EXPECT_NE(message((dir.path() / "ro" / "s.db").string()), "no error");
  }
  // Nothing was left behind in the folder that does not exist or beside the text file.
  EXPECT_FALSE(fs::exists(dir.path() / "no"));
}

}  // namespace
}  // namespace endo::trainer
