// Session recording in SQLite (see recorder.h).
#include "trainer/recorder.h"

#include <algorithm>
#include <charconv>

#include <sqlite3.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "engine/error.h"

namespace endo::trainer {

namespace {

// A 64-bit digest stored as hexadecimal text; a corrupt one names the file and field.
std::uint64_t parse_hex_digest(const std::string& text, const std::string& path, const std::string& field) {
  std::uint64_t v = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, v, 16);
  if (text.empty() || text.size() > 16 || ec != std::errc() || ptr != end)
    throw InputError(path + ": " + field, "'" + text + "'", "1 to 16 hexadecimal digits");
  return v;
}

constexpr int kSampleFormat = 1;  // layout of a sample record in a batch BLOB

std::string utc_now() {
  const std::time_t t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string host_name() {
  char buf[256] = {};
  if (gethostname(buf, sizeof buf - 1) != 0) return "";
  return buf;
}

// Field 22 (starttime, clock ticks since boot) and field 3 (state) of
// /proc/<pid>/stat (proc(5)); start 0 when the process does not exist.
struct ProcessStamp {
  long long start = 0;
  char state = '?';
};
ProcessStamp process_stamp(long long pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ProcessStamp p;
  const std::size_t close = text.rfind(')');
  if (close == std::string::npos) return p;
  std::istringstream rest(text.substr(close + 1));
  std::string tok;
  for (int field = 3; rest >> tok; ++field) {
    if (field == 3) p.state = tok.empty() ? '?' : tok[0];
    if (field == 22) {
      p.start = std::stoll(tok);
      break;
    }
  }
  return p;
}

void put_u64(unsigned char*& p, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) *p++ = static_cast<unsigned char>(v >> (8 * i));
}
void put_f64(unsigned char*& p, double v) {
  std::uint64_t bits;
  std::memcpy(&bits, &v, sizeof bits);
  put_u64(p, bits);
}
std::uint64_t get_u64(const unsigned char*& p) {
  std::uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= static_cast<std::uint64_t>(*p++) << (8 * i);
  return v;
}
double get_f64(const unsigned char*& p) {
  const std::uint64_t bits = get_u64(p);
  double v;
  std::memcpy(&v, &bits, sizeof v);
  return v;
}

// RAII prepared statement.
class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql, const std::string& where) {
    if (sqlite3_prepare_v2(db, sql, -1, &s_, nullptr) != SQLITE_OK)
      throw InputError(where, std::string("SQLite: ") + sqlite3_errmsg(db), "a usable session database");
  }
  ~Stmt() { sqlite3_finalize(s_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  sqlite3_stmt* get() { return s_; }
  operator sqlite3_stmt*() { return s_; }

 private:
  sqlite3_stmt* s_ = nullptr;
};

void bind_real_or_null(sqlite3_stmt* s, int i, double v) {
  if (std::isnan(v)) sqlite3_bind_null(s, i);
  else sqlite3_bind_double(s, i, v);
}
double column_real_or_nan(sqlite3_stmt* s, int i) {
  return sqlite3_column_type(s, i) == SQLITE_NULL ? std::numeric_limits<double>::quiet_NaN() : sqlite3_column_double(s, i);
}
std::string column_text(sqlite3_stmt* s, int i) {
  const unsigned char* t = sqlite3_column_text(s, i);
  return t ? reinterpret_cast<const char*>(t) : "";
}

SessionStatus parse_status(const std::string& s) {
  if (s == "complete") return SessionStatus::Complete;
  if (s == "incomplete") return SessionStatus::Incomplete;
  if (s == "failed") return SessionStatus::Failed;
  return SessionStatus::Running;
}

const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS trainees (
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL UNIQUE,
  created_utc TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
  id INTEGER PRIMARY KEY,
  trainee_id INTEGER REFERENCES trainees(id),
  scenario_id TEXT NOT NULL,
  scenario_digest TEXT NOT NULL,          -- FNV-1a 64 of the scenario file, 16 hex digits
  seed INTEGER NOT NULL,                  -- stored as the signed 64-bit pattern of the uint64
  input_source TEXT NOT NULL,
  sample_period_s REAL NOT NULL,
  started_utc TEXT NOT NULL,
  ended_utc TEXT,
  status TEXT NOT NULL CHECK (status IN ('running', 'complete', 'incomplete', 'failed')),
  writer_host TEXT NOT NULL,
  writer_pid INTEGER NOT NULL,
  writer_start INTEGER NOT NULL,
  scenario_path TEXT,                     -- version 2 on
  input_detail TEXT,
  target_index INTEGER,
  final_digest TEXT,                      -- state_digest after the last step, 16 hex digits
  message TEXT);
CREATE TABLE IF NOT EXISTS sample_batches (
  session_id INTEGER NOT NULL REFERENCES sessions(id),
  batch INTEGER NOT NULL,
  first_time_s REAL NOT NULL,
  sample_count INTEGER NOT NULL,
  format INTEGER NOT NULL,                -- 1: records of 94 bytes, little-endian (recorder.cpp)
  data BLOB NOT NULL,
  PRIMARY KEY (session_id, batch)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS events (
  session_id INTEGER NOT NULL REFERENCES sessions(id),
  seq INTEGER NOT NULL,
  time_s REAL NOT NULL,
  kind TEXT NOT NULL,
  value INTEGER NOT NULL,
  magnitude REAL,
  PRIMARY KEY (session_id, seq)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS metrics (
  session_id INTEGER NOT NULL REFERENCES sessions(id),
  name TEXT NOT NULL,
  value REAL,                             -- SI; NULL = not defined
  PRIMARY KEY (session_id, name)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS scores (
  session_id INTEGER NOT NULL REFERENCES sessions(id),
  position INTEGER NOT NULL,
  metric TEXT NOT NULL,
  metric_group TEXT NOT NULL,
  value REAL,
  threshold REAL NOT NULL,
  better TEXT NOT NULL,
  weight REAL NOT NULL,
  required INTEGER NOT NULL,
  passed INTEGER NOT NULL,
  score REAL NOT NULL,
  PRIMARY KEY (session_id, position)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS session_scores (
  session_id INTEGER PRIMARY KEY REFERENCES sessions(id),
  efficiency REAL, safety REAL, overall REAL,
  passed INTEGER NOT NULL);
)sql";

}  // namespace

const char* session_status_name(SessionStatus status) {
  switch (status) {
    case SessionStatus::Running: return "running";
    case SessionStatus::Complete: return "complete";
    case SessionStatus::Incomplete: return "incomplete";
    case SessionStatus::Failed: return "failed";
  }
  return "running";
}

void encode_sample(const Sample& s, unsigned char* p) {
  put_f64(p, s.time);
  put_f64(p, s.insertion);
  put_f64(p, s.rotation);
  for (double x : s.tip_position) put_f64(p, x);
  put_f64(p, s.tip_speed);
  put_f64(p, s.feedback_force);
  put_f64(p, s.contact_force);
  const auto cc = static_cast<std::uint32_t>(s.contact_count);
  for (int i = 0; i < 4; ++i) *p++ = static_cast<unsigned char>(cc >> (8 * i));
  *p++ = static_cast<unsigned char>(s.grade);
  *p++ = s.fluoroscopy_on ? 1 : 0;
  put_f64(p, s.contrast_flow);
  put_f64(p, s.target_distance);
}

Sample decode_sample(const unsigned char* p) {
  Sample s;
  s.time = get_f64(p);
  s.insertion = get_f64(p);
  s.rotation = get_f64(p);
  for (double& x : s.tip_position) x = get_f64(p);
  s.tip_speed = get_f64(p);
  s.feedback_force = get_f64(p);
  s.contact_force = get_f64(p);
  std::uint32_t cc = 0;
  for (int i = 0; i < 4; ++i) cc |= static_cast<std::uint32_t>(*p++) << (8 * i);
  s.contact_count = static_cast<std::int32_t>(cc);
  s.grade = static_cast<anatomy::Grade>(*p++);
  s.fluoroscopy_on = *p++ != 0;
  s.contrast_flow = get_f64(p);
  s.target_distance = get_f64(p);
  return s;
}

// ---------------------------------------------------------------------------

SessionDatabase::SessionDatabase(const std::string& path) : SessionDatabase(path, Options{}) {}

SessionDatabase::SessionDatabase(const std::string& path, const Options& options) : path_(path) {
  namespace fs = std::filesystem;
  const fs::path parent = fs::path(path).parent_path();
  std::error_code ec;
  if (!parent.empty() && !fs::is_directory(parent, ec))
    throw InputError(path, "the folder '" + parent.string() + "' does not exist", "a database path in an existing folder");
  if (fs::is_directory(path, ec)) throw InputError(path, "a directory", "a database file path");
  const int rc = sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX, nullptr);
  if (rc != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : sqlite3_errstr(rc);
    sqlite3_close(db_);
    db_ = nullptr;
    throw InputError(path, "cannot open the database (SQLite: " + msg + ")", "a writable database path");
  }
  try {
    sqlite3_busy_timeout(db_, 5000);
    exec("PRAGMA foreign_keys = ON");
    // journal_mode returns the mode in force; anything but "wal" means the
    // location cannot hold a WAL (e.g. read-only or a network file system).
    {
      Stmt s(db_, "PRAGMA journal_mode = WAL", path_);
      const int r = sqlite3_step(s);
      if (r != SQLITE_ROW) throw InputError(path_, std::string("SQLite: ") + sqlite3_errmsg(db_), "a writable SQLite database");
      const std::string mode = column_text(s, 0);
      if (mode != "wal") throw InputError(path_, "journal mode '" + mode + "'", "a location where SQLite can use WAL mode");
    }
    exec(options.durable_commits ? "PRAGMA synchronous = FULL" : "PRAGMA synchronous = NORMAL");
    int version = 0;
    {
      Stmt s(db_, "PRAGMA user_version", path_);
      if (sqlite3_step(s) == SQLITE_ROW) version = sqlite3_column_int(s, 0);
    }
    if (version > kRecorderSchemaVersion)
      throw InputError(path_, "schema version " + std::to_string(version),
                       "version ≤ " + std::to_string(kRecorderSchemaVersion) + " (the database was written by a newer endotrainer)");
    exec("BEGIN IMMEDIATE");
    if (version == 1) migrate_from_v1();
    exec(kSchema);
    exec(("PRAGMA user_version = " + std::to_string(kRecorderSchemaVersion)).c_str());
    exec("COMMIT");
    recover_dead_sessions();
  } catch (...) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw;
  }
}

SessionDatabase::~SessionDatabase() {
  if (db_) sqlite3_close(db_);
}

void SessionDatabase::exec(const char* sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : sqlite3_errmsg(db_);
    sqlite3_free(err);
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw InputError(path_, "SQLite: " + msg, "a writable session database");
  }
}

// Version 1 → 2: the columns `sessions` gained (inside the open's transaction).
void SessionDatabase::migrate_from_v1() {
  bool have_sessions = false;
  {
    Stmt s(db_, "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'sessions'", path_);
    have_sessions = sqlite3_step(s) == SQLITE_ROW;
  }
  if (!have_sessions) return;  // kSchema creates the version-2 table
  for (const char* sql : {"ALTER TABLE sessions ADD COLUMN scenario_path TEXT",
                          "ALTER TABLE sessions ADD COLUMN input_detail TEXT",
                          "ALTER TABLE sessions ADD COLUMN target_index INTEGER",
                          "ALTER TABLE sessions ADD COLUMN final_digest TEXT",
                          "ALTER TABLE sessions ADD COLUMN message TEXT"})
    exec(sql);
}

void SessionDatabase::recover_dead_sessions() {
  const std::string host = host_name();
  std::vector<std::int64_t> dead;
  {
    Stmt s(db_, "SELECT id, writer_host, writer_pid, writer_start FROM sessions WHERE status = 'running'", path_);
    while (sqlite3_step(s) == SQLITE_ROW) {
      const std::int64_t id = sqlite3_column_int64(s, 0);
      if (column_text(s, 1) != host) continue;  // another machine's writer: cannot tell
      const ProcessStamp p = process_stamp(sqlite3_column_int64(s, 2));
      const bool alive = p.start != 0 && p.start == sqlite3_column_int64(s, 3) && p.state != 'Z' && p.state != 'X';
      if (!alive) dead.push_back(id);
    }
  }
  if (dead.empty()) return;
  exec("BEGIN IMMEDIATE");
  Stmt u(db_,
         "UPDATE sessions SET status = 'incomplete', message = 'the recording process ended without finishing it' "
         "WHERE id = ? AND status = 'running'",
         path_);
  for (std::int64_t id : dead) {
    sqlite3_bind_int64(u, 1, id);
    if (sqlite3_step(u) != SQLITE_DONE) {
      sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
      throw InputError(path_, std::string("SQLite: ") + sqlite3_errmsg(db_), "a writable session database");
    }
    sqlite3_reset(u);
  }
  exec("COMMIT");
  recovered_ = dead;
}

std::int64_t SessionDatabase::trainee(const std::string& name) {
  {
    Stmt s(db_, "SELECT id FROM trainees WHERE name = ?", path_);
    sqlite3_bind_text(s, 1, name.c_str(), -1, SQLITE_TRANSIENT);
    if (sqlite3_step(s) == SQLITE_ROW) return sqlite3_column_int64(s, 0);
  }
  Stmt s(db_, "INSERT INTO trainees (name, created_utc) VALUES (?, ?)", path_);
  const std::string now = utc_now();
  sqlite3_bind_text(s, 1, name.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s, 2, now.c_str(), -1, SQLITE_TRANSIENT);
  if (sqlite3_step(s) != SQLITE_DONE) throw InputError(path_, std::string("SQLite: ") + sqlite3_errmsg(db_), "a writable session database");
  return sqlite3_last_insert_rowid(db_);
}

std::vector<SessionInfo> SessionDatabase::sessions() {
  std::vector<SessionInfo> out;
  Stmt s(db_,
         "SELECT s.id, COALESCE(s.trainee_id, 0), s.scenario_id, s.scenario_digest, s.seed, s.input_source, "
         "s.sample_period_s, s.started_utc, COALESCE(s.ended_utc, ''), s.status, "
         "(SELECT COUNT(*) FROM sample_batches b WHERE b.session_id = s.id), "
         "(SELECT COALESCE(SUM(sample_count), 0) FROM sample_batches b WHERE b.session_id = s.id), "
         "COALESCE(s.scenario_path, ''), COALESCE(s.input_detail, ''), COALESCE(s.target_index, 0), "
         "COALESCE(s.final_digest, ''), COALESCE(s.message, '') "
         "FROM sessions s ORDER BY s.id",
         path_);
  while (sqlite3_step(s) == SQLITE_ROW) {
    SessionInfo i;
    i.id = sqlite3_column_int64(s, 0);
    i.trainee_id = sqlite3_column_int64(s, 1);
    i.scenario_id = column_text(s, 2);
    i.scenario_digest = parse_hex_digest(column_text(s, 3), path_, "scenario_digest of session " + std::to_string(i.id));
    i.seed = static_cast<std::uint64_t>(sqlite3_column_int64(s, 4));
    i.input_source = column_text(s, 5);
    i.sample_period = sqlite3_column_double(s, 6);
    i.started_utc = column_text(s, 7);
    i.ended_utc = column_text(s, 8);
    i.status = parse_status(column_text(s, 9));
    i.batches = sqlite3_column_int64(s, 10);
    i.samples = sqlite3_column_int64(s, 11);
    i.scenario_path = column_text(s, 12);
    i.input_detail = column_text(s, 13);
    i.target_index = sqlite3_column_int64(s, 14);
    const std::string digest = column_text(s, 15);
    if (!digest.empty()) {
      i.has_final_digest = true;
      i.final_digest = parse_hex_digest(digest, path_, "final_digest of session " + std::to_string(i.id));
    }
    i.message = column_text(s, 16);
    out.push_back(std::move(i));
  }
  return out;
}

SessionInfo SessionDatabase::session(std::int64_t id) {
  for (SessionInfo& i : sessions())
    if (i.id == id) return i;
  throw InputError(path_ + ": session " + std::to_string(id), "no such session", "the id of a recorded session");
}

std::vector<Sample> SessionDatabase::load_samples(std::int64_t session) {
  std::vector<Sample> out;
  Stmt s(db_, "SELECT batch, sample_count, format, data FROM sample_batches WHERE session_id = ? ORDER BY batch", path_);
  sqlite3_bind_int64(s, 1, session);
  std::int64_t expected_batch = 0;
  while (sqlite3_step(s) == SQLITE_ROW) {
    const std::int64_t batch = sqlite3_column_int64(s, 0);
    const std::int64_t count = sqlite3_column_int64(s, 1);
    const int format = sqlite3_column_int(s, 2);
    const auto* data = static_cast<const unsigned char*>(sqlite3_column_blob(s, 3));
    const std::int64_t bytes = sqlite3_column_bytes(s, 3);
    const std::string where = path_ + ": session " + std::to_string(session) + " batch " + std::to_string(batch);
    if (batch != expected_batch) throw InputError(where, "batch " + std::to_string(expected_batch) + " is missing", "consecutive batches");
    if (format != kSampleFormat) throw InputError(where, "sample format " + std::to_string(format), "format " + std::to_string(kSampleFormat));
    if (count < 0 || bytes != count * static_cast<std::int64_t>(kSampleRecordBytes))
      throw InputError(where, std::to_string(bytes) + " bytes for " + std::to_string(count) + " samples",
                       std::to_string(kSampleRecordBytes) + " bytes per sample");
    for (std::int64_t i = 0; i < count; ++i) out.push_back(decode_sample(data + i * static_cast<std::int64_t>(kSampleRecordBytes)));
    ++expected_batch;
  }
  return out;
}

std::vector<Event> SessionDatabase::load_events(std::int64_t session) {
  std::vector<Event> out;
  Stmt s(db_, "SELECT time_s, kind, value, magnitude FROM events WHERE session_id = ? ORDER BY seq", path_);
  sqlite3_bind_int64(s, 1, session);
  while (sqlite3_step(s) == SQLITE_ROW) {
    Event e;
    e.time = sqlite3_column_double(s, 0);
    const std::string kind = column_text(s, 1);
    bool known = false;
    for (int k = 0; k <= static_cast<int>(EventKind::ContrastEnd); ++k)
      if (kind == event_kind_name(static_cast<EventKind>(k))) {
        e.kind = static_cast<EventKind>(k);
        known = true;
      }
    if (!known) throw InputError(path_ + ": session " + std::to_string(session), "event kind '" + kind + "'", "a known event kind");
    e.value = sqlite3_column_int(s, 2);
    e.magnitude = column_real_or_nan(s, 3);
    out.push_back(e);
  }
  return out;
}

void SessionDatabase::store_metrics(std::int64_t session, const Metrics& metrics) {
  exec("BEGIN IMMEDIATE");
  try {
    {
      Stmt d(db_, "DELETE FROM metrics WHERE session_id = ?", path_);
      sqlite3_bind_int64(d, 1, session);
      sqlite3_step(d);
    }
    Stmt s(db_, "INSERT INTO metrics (session_id, name, value) VALUES (?, ?, ?)", path_);
    for (const MetricInfo& m : metric_catalogue()) {
      sqlite3_bind_int64(s, 1, session);
      sqlite3_bind_text(s, 2, m.name, -1, SQLITE_STATIC);
      bind_real_or_null(s, 3, metrics.*(m.member));
      if (sqlite3_step(s) != SQLITE_DONE) throw InputError(path_, std::string("SQLite: ") + sqlite3_errmsg(db_), "a writable session database");
      sqlite3_reset(s);
    }
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
  exec("COMMIT");
}

std::vector<std::pair<std::string, double>> SessionDatabase::load_metrics(std::int64_t session) {
  std::vector<std::pair<std::string, double>> out;
  Stmt s(db_, "SELECT name, value FROM metrics WHERE session_id = ? ORDER BY name", path_);
  sqlite3_bind_int64(s, 1, session);
  while (sqlite3_step(s) == SQLITE_ROW) out.emplace_back(column_text(s, 0), column_real_or_nan(s, 1));
  return out;
}

void SessionDatabase::store_score(std::int64_t session, const Score& score) {
  exec("BEGIN IMMEDIATE");
  try {
    for (const char* sql : {"DELETE FROM scores WHERE session_id = ?", "DELETE FROM session_scores WHERE session_id = ?"}) {
      Stmt d(db_, sql, path_);
      sqlite3_bind_int64(d, 1, session);
      sqlite3_step(d);
    }
    Stmt s(db_,
           "INSERT INTO scores (session_id, position, metric, metric_group, value, threshold, better, weight, required, "
           "passed, score) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
           path_);
    for (std::size_t i = 0; i < score.items.size(); ++i) {
      const ItemScore& it = score.items[i];
      sqlite3_bind_int64(s, 1, session);
      sqlite3_bind_int64(s, 2, static_cast<std::int64_t>(i));
      sqlite3_bind_text(s, 3, it.metric.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_text(s, 4, metric_group_name(it.group), -1, SQLITE_STATIC);
      bind_real_or_null(s, 5, it.value);
      sqlite3_bind_double(s, 6, it.threshold);
      sqlite3_bind_text(s, 7, direction_name(it.direction), -1, SQLITE_STATIC);
      sqlite3_bind_double(s, 8, it.weight);
      sqlite3_bind_int(s, 9, it.required ? 1 : 0);
      sqlite3_bind_int(s, 10, it.passed ? 1 : 0);
      sqlite3_bind_double(s, 11, it.score);
      if (sqlite3_step(s) != SQLITE_DONE) throw InputError(path_, std::string("SQLite: ") + sqlite3_errmsg(db_), "a writable session database");
      sqlite3_reset(s);
    }
    Stmt t(db_, "INSERT INTO session_scores (session_id, efficiency, safety, overall, passed) VALUES (?, ?, ?, ?, ?)", path_);
    sqlite3_bind_int64(t, 1, session);
    bind_real_or_null(t, 2, score.efficiency);
    bind_real_or_null(t, 3, score.safety);
    bind_real_or_null(t, 4, score.overall);
    sqlite3_bind_int(t, 5, score.passed ? 1 : 0);
    if (sqlite3_step(t) != SQLITE_DONE) throw InputError(path_, std::string("SQLite: ") + sqlite3_errmsg(db_), "a writable session database");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
  exec("COMMIT");
}

ScoreSummary SessionDatabase::load_score(std::int64_t session) {
  ScoreSummary out;
  out.efficiency = out.safety = out.overall = std::numeric_limits<double>::quiet_NaN();
  {
    Stmt s(db_, "SELECT efficiency, safety, overall, passed FROM session_scores WHERE session_id = ?", path_);
    sqlite3_bind_int64(s, 1, session);
    if (sqlite3_step(s) == SQLITE_ROW) {
      out.efficiency = column_real_or_nan(s, 0);
      out.safety = column_real_or_nan(s, 1);
      out.overall = column_real_or_nan(s, 2);
      out.passed = sqlite3_column_int(s, 3) != 0;
    }
  }
  Stmt s(db_,
         "SELECT metric, metric_group, value, threshold, better, weight, required, passed, score FROM scores "
         "WHERE session_id = ? ORDER BY position",
         path_);
  sqlite3_bind_int64(s, 1, session);
  while (sqlite3_step(s) == SQLITE_ROW) {
    ItemScore it;
    it.metric = column_text(s, 0);
    it.group = column_text(s, 1) == "safety" ? MetricGroup::Safety : MetricGroup::Efficiency;
    it.value = column_real_or_nan(s, 2);
    it.threshold = sqlite3_column_double(s, 3);
    it.direction = column_text(s, 4) == "higher" ? Direction::HigherIsBetter : Direction::LowerIsBetter;
    it.weight = sqlite3_column_double(s, 5);
    it.required = sqlite3_column_int(s, 6) != 0;
    it.passed = sqlite3_column_int(s, 7) != 0;
    it.score = sqlite3_column_double(s, 8);
    out.items.push_back(std::move(it));
  }
  return out;
}

// ---------------------------------------------------------------------------

SessionWriter::SessionWriter(SessionDatabase& db, const SessionStart& start) : SessionWriter(db, start, Options{}) {}

SessionWriter::SessionWriter(SessionDatabase& db, const SessionStart& start, const Options& options)
    : db_(db), options_(options) {
  if (options_.batch_samples == 0) throw InputError("SessionWriter: batch_samples", "0", "at least 1 sample per batch");
  sqlite3* h = db_.handle();
  const std::string where = db_.path();
  {
    Stmt s(h,
           "INSERT INTO sessions (trainee_id, scenario_id, scenario_digest, seed, input_source, sample_period_s, "
           "started_utc, status, writer_host, writer_pid, writer_start, scenario_path, input_detail, target_index) "
           "VALUES (?, ?, ?, ?, ?, ?, ?, 'running', ?, ?, ?, ?, ?, ?)",
           where);
    char digest[17];
    std::snprintf(digest, sizeof digest, "%016llx", static_cast<unsigned long long>(start.scenario_digest));
    const std::string now = utc_now(), host = host_name();
    const long long pid = static_cast<long long>(getpid());
    if (start.trainee_id > 0) sqlite3_bind_int64(s, 1, start.trainee_id);
    else sqlite3_bind_null(s, 1);
    sqlite3_bind_text(s, 2, start.scenario_id.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(s, 3, digest, -1, SQLITE_TRANSIENT);
    sqlite3_bind_int64(s, 4, static_cast<sqlite3_int64>(start.seed));
    sqlite3_bind_text(s, 5, start.input_source.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_double(s, 6, start.sample_period);
    sqlite3_bind_text(s, 7, now.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(s, 8, host.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_int64(s, 9, pid);
    sqlite3_bind_int64(s, 10, process_stamp(pid).start);
    sqlite3_bind_text(s, 11, start.scenario_path.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(s, 12, start.input_detail.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_int64(s, 13, start.target_index);
    if (sqlite3_step(s) != SQLITE_DONE) throw InputError(where, std::string("SQLite: ") + sqlite3_errmsg(h), "a writable session database");
    session_ = sqlite3_last_insert_rowid(h);
  }
  auto prepare = [&](const char* sql, sqlite3_stmt** out) {
    if (sqlite3_prepare_v3(h, sql, -1, SQLITE_PREPARE_PERSISTENT, out, nullptr) != SQLITE_OK)
      throw InputError(where, std::string("SQLite: ") + sqlite3_errmsg(h), "a usable session database");
  };
  try {
    prepare("INSERT INTO sample_batches (session_id, batch, first_time_s, sample_count, format, data) VALUES (?, ?, ?, ?, ?, ?)",
            &insert_batch_);
    prepare("INSERT INTO events (session_id, seq, time_s, kind, value, magnitude) VALUES (?, ?, ?, ?, ?, ?)", &insert_event_);
    prepare("BEGIN IMMEDIATE", &begin_);
    prepare("COMMIT", &commit_);
  } catch (...) {
    for (sqlite3_stmt* st : {insert_batch_, insert_event_, begin_, commit_}) sqlite3_finalize(st);
    throw;
  }
  buffer_.resize(options_.batch_samples * kSampleRecordBytes);
  // Room for every event one batch's samples can raise: append_event between
  // commits never allocates.
  events_.reserve(std::max<std::size_t>(256, (options_.batch_samples + 1) * kMaxEventsPerSample));
}

SessionWriter::~SessionWriter() {
  if (!finished_) {
    try {
      SessionEnd end;
      end.status = SessionStatus::Incomplete;
      end.message = "the recording stopped without finishing the session";
      finish(end);
    } catch (...) {
      // A destructor must not throw; the next open marks the session incomplete.
    }
  }
  for (sqlite3_stmt* st : {insert_batch_, insert_event_, begin_, commit_}) sqlite3_finalize(st);
}

void SessionWriter::step(sqlite3_stmt* stmt, const char* what) {
  const int rc = sqlite3_step(stmt);
  sqlite3_reset(stmt);
  if (rc != SQLITE_DONE && rc != SQLITE_ROW) {
    sqlite3_exec(db_.handle(), "ROLLBACK", nullptr, nullptr, nullptr);
    throw InputError(db_.path() + ": session " + std::to_string(session_), std::string(what) + " failed (SQLite: " + sqlite3_errmsg(db_.handle()) + ")",
                     "a writable session database");
  }
}

void SessionWriter::append(const Sample& sample) {
  if (buffered_ == 0) first_time_ = sample.time;
  encode_sample(sample, buffer_.data() + buffered_ * kSampleRecordBytes);
  if (++buffered_ == options_.batch_samples) commit();
}

void SessionWriter::append_event(const Event& event) { events_.push_back(event); }

void SessionWriter::flush() {
  if (buffered_ > 0 || !events_.empty()) commit();
}

void SessionWriter::commit() {
  step(begin_, "BEGIN");
  if (buffered_ > 0) {
    sqlite3_bind_int64(insert_batch_, 1, session_);
    sqlite3_bind_int64(insert_batch_, 2, next_batch_);
    sqlite3_bind_double(insert_batch_, 3, first_time_);
    sqlite3_bind_int64(insert_batch_, 4, static_cast<sqlite3_int64>(buffered_));
    sqlite3_bind_int(insert_batch_, 5, kSampleFormat);
    sqlite3_bind_blob(insert_batch_, 6, buffer_.data(), static_cast<int>(buffered_ * kSampleRecordBytes), SQLITE_STATIC);
    step(insert_batch_, "writing a sample batch");
  }
  for (const Event& e : events_) {
    sqlite3_bind_int64(insert_event_, 1, session_);
    sqlite3_bind_int64(insert_event_, 2, next_event_ + (&e - events_.data()));
    sqlite3_bind_double(insert_event_, 3, e.time);
    sqlite3_bind_text(insert_event_, 4, event_kind_name(e.kind), -1, SQLITE_STATIC);
    sqlite3_bind_int(insert_event_, 5, e.value);
    bind_real_or_null(insert_event_, 6, e.magnitude);
    step(insert_event_, "writing an event");
  }
  step(commit_, "COMMIT");
  if (buffered_ > 0) ++next_batch_;
  next_event_ += static_cast<std::int64_t>(events_.size());
  buffered_ = 0;
  events_.clear();
}

void SessionWriter::finish(SessionStatus status) {
  SessionEnd end;
  end.status = status;
  finish(end);
}

void SessionWriter::finish(const SessionEnd& end) {
  if (finished_) return;
  flush();
  Stmt s(db_.handle(), "UPDATE sessions SET status = ?, ended_utc = ?, final_digest = ?, message = ? WHERE id = ?",
         db_.path());
  const std::string now = utc_now();
  char digest[17];
  std::snprintf(digest, sizeof digest, "%016llx", static_cast<unsigned long long>(end.final_digest));
  sqlite3_bind_text(s, 1, session_status_name(end.status), -1, SQLITE_STATIC);
  sqlite3_bind_text(s, 2, now.c_str(), -1, SQLITE_TRANSIENT);
  if (end.has_final_digest) sqlite3_bind_text(s, 3, digest, -1, SQLITE_TRANSIENT);
  else sqlite3_bind_null(s, 3);
  if (end.message.empty()) sqlite3_bind_null(s, 4);
  else sqlite3_bind_text(s, 4, end.message.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_int64(s, 5, session_);
  if (sqlite3_step(s) != SQLITE_DONE)
    throw InputError(db_.path(), std::string("SQLite: ") + sqlite3_errmsg(db_.handle()), "a writable session database");
  finished_ = true;
}

}  // namespace endo::trainer
