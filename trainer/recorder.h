// Session recording (issue 6 item 6): a SQLite database of trainees, sessions,
// the full 1 kHz sample stream (device input plus what each step produced),
// events, metrics and scores; and the reader API for replay and scoring.
//
// Durability. The database runs in WAL mode with synchronous=NORMAL. In WAL
// mode a COMMIT appends the transaction's pages to the -wal file with write()
// before it returns; with NORMAL, SQLite fsyncs the WAL only at checkpoints.
// A process killed at any point (SIGKILL, abort, a crash of the simulator)
// therefore loses nothing it committed: the bytes are in the kernel's page
// cache and the next open replays the WAL. Only an operating-system crash or a
// power loss can roll back the last transactions — never corrupt the file.
// FULL would add an fsync to every commit (10 per second here) to cover power
// loss too; on these VMs an fsync can take tens of milliseconds and the
// session thread must keep draining the haptic thread's ring, so NORMAL is the
// default and `durable_commits` selects FULL for deployments that want it.
//
// Batching. The writer buffers samples and commits one batch (default 100
// samples = 100 ms at 1 kHz) per transaction, together with the events
// appended since the last commit. A batch is one row holding the samples as a
// little-endian BLOB (kSampleRecordBytes each): one row per sample would cost
// an index entry and a row header per millisecond. The append path reuses a
// buffer reserved at start and prepared statements (no per-sample allocation).
//
// Schema history. Version 2 added to `sessions`: scenario_path, input_detail,
// target_index, final_digest (state_digest after the last step, 16 hex
// digits) and message (why a session ended as it did). A version-1 file is
// migrated in place when opened (ALTER TABLE ADD COLUMN; its sessions keep
// NULL there and read back as "no final digest"); a newer version is refused.
//
// Crash recovery. Each session row names its writer (host, pid, process start
// time from /proc/<pid>/stat). Opening the database marks every `running`
// session whose writer process is gone on this host as `incomplete`; its
// committed batches stay readable.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "trainer/metrics.h"
#include "trainer/scoring.h"

struct sqlite3;
struct sqlite3_stmt;

namespace endo::trainer {

constexpr int kRecorderSchemaVersion = 2;
constexpr std::size_t kSampleRecordBytes = 94;  // 11 float64 + int32 + 2 uint8

enum class SessionStatus { Running, Complete, Incomplete, Failed };
const char* session_status_name(SessionStatus status);

struct SessionStart {
  std::int64_t trainee_id = 0;     // 0: no trainee (autopilot, CI)
  std::string scenario_id;
  std::uint64_t scenario_digest = 0;  // Scenario::digest (FNV-1a 64 of the file)
  std::uint64_t seed = 0;
  std::string input_source;        // "device", "script", "replay", "autopilot"
  double sample_period = 1e-3;     // s
  std::string scenario_path;       // the scenario file as given (replay reloads it)
  std::string input_detail;        // e.g. the script file, the UDP port, the replayed session
  std::int64_t target_index = 0;   // the active target (metrics' target_distance)
};

// How a session ended (SessionWriter::finish).
struct SessionEnd {
  SessionStatus status = SessionStatus::Complete;
  bool has_final_digest = false;
  std::uint64_t final_digest = 0;  // state_digest after the last recorded step
  std::string message;             // why it ended so ("controller finished", "interrupted (SIGINT)", …)
};

struct SessionInfo {
  std::int64_t id = 0;
  std::int64_t trainee_id = 0;
  std::string scenario_id;
  std::uint64_t scenario_digest = 0;
  std::uint64_t seed = 0;
  std::string input_source;
  double sample_period = 1e-3;
  std::string started_utc;         // ISO 8601
  std::string ended_utc;           // "" while running / when it never ended
  SessionStatus status = SessionStatus::Running;
  std::int64_t batches = 0;
  std::int64_t samples = 0;
  std::string scenario_path;       // "" in version-1 files
  std::string input_detail;
  std::int64_t target_index = 0;
  bool has_final_digest = false;
  std::uint64_t final_digest = 0;
  std::string message;
};

struct ScoreSummary {
  double efficiency = 0.0, safety = 0.0, overall = 0.0;  // NaN when absent
  bool passed = false;
  std::vector<ItemScore> items;
};

// Encoding of one sample record (exposed for tests): exactly kSampleRecordBytes.
void encode_sample(const Sample& s, unsigned char* out);
Sample decode_sample(const unsigned char* in);

// The database: schema, crash recovery at open, trainees, and the readers.
// One connection; use it from one thread at a time.
class SessionDatabase {
 public:
  struct Options {
    bool durable_commits = false;  // synchronous=FULL instead of NORMAL (see above)
  };
  // Opens or creates the database. Throws endo::InputError naming the path for
  // a folder that does not exist, an unwritable location, a file that is not a
  // SQLite database, or a schema newer than kRecorderSchemaVersion.
  explicit SessionDatabase(const std::string& path);
  SessionDatabase(const std::string& path, const Options& options);
  ~SessionDatabase();
  SessionDatabase(const SessionDatabase&) = delete;
  SessionDatabase& operator=(const SessionDatabase&) = delete;

  const std::string& path() const { return path_; }
  // Sessions that were `running` with a dead writer and were marked
  // `incomplete` when this connection opened.
  const std::vector<std::int64_t>& recovered_sessions() const { return recovered_; }

  // The trainee's id, created if new.
  std::int64_t trainee(const std::string& name);

  std::vector<SessionInfo> sessions();
  SessionInfo session(std::int64_t id);
  std::vector<Sample> load_samples(std::int64_t session);
  std::vector<Event> load_events(std::int64_t session);

  // Metrics (by metric_catalogue() name, SI values; NaN stored as NULL) and the
  // score of a session; each replaces what was stored before, in one transaction.
  void store_metrics(std::int64_t session, const Metrics& metrics);
  std::vector<std::pair<std::string, double>> load_metrics(std::int64_t session);
  void store_score(std::int64_t session, const Score& score);
  ScoreSummary load_score(std::int64_t session);

  sqlite3* handle() { return db_; }  // for the writer

 private:
  void exec(const char* sql);
  void recover_dead_sessions();
  void migrate_from_v1();
  std::string path_;
  sqlite3* db_ = nullptr;
  std::vector<std::int64_t> recovered_;
};

// Records one session. Not thread-safe: the session thread owns it. The
// SessionDatabase must outlive its writers.
class SessionWriter {
 public:
  struct Options {
    std::size_t batch_samples = 100;  // samples per committed batch (100 ms at 1 kHz)
  };
  // Inserts the session row (status running). Throws InputError on failure.
  SessionWriter(SessionDatabase& db, const SessionStart& start);
  SessionWriter(SessionDatabase& db, const SessionStart& start, const Options& options);
  // Without finish(): flushes and marks the session incomplete (errors swallowed).
  ~SessionWriter();
  SessionWriter(const SessionWriter&) = delete;
  SessionWriter& operator=(const SessionWriter&) = delete;

  std::int64_t session_id() const { return session_; }
  std::int64_t committed_batches() const { return next_batch_; }

  // Buffers a sample; commits a batch (with the pending events) when full.
  void append(const Sample& sample);
  void append_event(const Event& event);
  // Commits the buffered samples and events now (a short batch).
  void flush();
  // Flushes, then sets status and end time.
  void finish(SessionStatus status = SessionStatus::Complete);
  // Flushes, then sets status, end time, final state digest and message.
  void finish(const SessionEnd& end);

 private:
  void commit();
  void step(sqlite3_stmt* stmt, const char* what);
  SessionDatabase& db_;
  Options options_;
  std::int64_t session_ = 0;
  std::int64_t next_batch_ = 0;
  std::int64_t next_event_ = 0;
  std::vector<unsigned char> buffer_;
  std::size_t buffered_ = 0;
  double first_time_ = 0.0;
  std::vector<Event> events_;
  sqlite3_stmt* insert_batch_ = nullptr;
  sqlite3_stmt* insert_event_ = nullptr;
  sqlite3_stmt* begin_ = nullptr;
  sqlite3_stmt* commit_ = nullptr;
  bool finished_ = false;
};

}  // namespace endo::trainer
