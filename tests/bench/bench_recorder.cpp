// Session recorder throughput: one second of a 1 kHz session (1000 samples)
// stored as 10 committed batches of 100 samples (the recorder's layout: one
// BLOB row per batch) versus one row per sample (same 10 transactions).
#include <benchmark/benchmark.h>

#include <sqlite3.h>
#include <unistd.h>

#include <filesystem>

#include "trainer/recorder.h"

namespace {

namespace fs = std::filesystem;
using namespace endo::trainer;

Sample make_sample(std::uint64_t i) {
  Sample s;
  s.time = static_cast<double>(i) * 1e-3;
  s.insertion = 1e-4 * static_cast<double>(i);
  s.rotation = 1e-3 * static_cast<double>(i % 628);
  s.tip_position = {0.01, 0.02, 1e-5 * static_cast<double>(i)};
  s.tip_speed = 0.01;
  s.contact_force = 0.1 * static_cast<double>(i % 10);
  s.contact_count = static_cast<std::int32_t>(i % 3);
  return s;
}

fs::path bench_db(const char* tag) {
  const fs::path p = fs::temp_directory_path() / (std::string("endo_bench_recorder_") + tag + "_" + std::to_string(getpid()) + ".db");
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(p.string() + suffix);
  return p;
}

void BM_BatchedBlobRows(benchmark::State& state) {
  const fs::path path = bench_db("batched");
  {
    SessionDatabase db(path.string());
    SessionStart start;
    start.scenario_id = "bench";
    start.input_source = "script";
    SessionWriter w(db, start);
    std::uint64_t i = 0;
    for (auto _ : state)
      for (int k = 0; k < 1000; ++k) w.append(make_sample(i++));
    w.finish();
  }
  state.counters["samples/s"] = benchmark::Counter(1000.0 * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["bytes/sample"] = static_cast<double>(fs::file_size(path) + (fs::exists(path.string() + "-wal") ? fs::file_size(path.string() + "-wal") : 0)) /
                                   (1000.0 * static_cast<double>(state.iterations()));
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(path.string() + suffix);
}
BENCHMARK(BM_BatchedBlobRows)->Unit(benchmark::kMillisecond);

void BM_RowPerSample(benchmark::State& state) {
  const fs::path path = bench_db("rows");
  {
    SessionDatabase db(path.string());
    sqlite3* h = db.handle();
    sqlite3_exec(h,
                 "CREATE TABLE rows (session_id INTEGER, i INTEGER, t REAL, insertion REAL, rotation REAL, x REAL, y REAL, "
                 "z REAL, speed REAL, feedback REAL, force REAL, contacts INTEGER, grade INTEGER, fluoro INTEGER, "
                 "contrast REAL, target REAL, PRIMARY KEY (session_id, i)) WITHOUT ROWID",
                 nullptr, nullptr, nullptr);
    sqlite3_stmt* ins = nullptr;
    sqlite3_prepare_v2(h, "INSERT INTO rows VALUES (1, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", -1, &ins, nullptr);
    std::uint64_t i = 0;
    for (auto _ : state) {
      for (int b = 0; b < 10; ++b) {
        sqlite3_exec(h, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr);
        for (int k = 0; k < 100; ++k, ++i) {
          const Sample s = make_sample(i);
          sqlite3_bind_int64(ins, 1, static_cast<sqlite3_int64>(i));
          const double v[] = {s.time, s.insertion, s.rotation, s.tip_position[0], s.tip_position[1], s.tip_position[2], s.tip_speed, s.feedback_force, s.contact_force};
          for (int c = 0; c < 9; ++c) sqlite3_bind_double(ins, 2 + c, v[c]);
          sqlite3_bind_int(ins, 11, s.contact_count);
          sqlite3_bind_int(ins, 12, static_cast<int>(s.grade));
          sqlite3_bind_int(ins, 13, s.fluoroscopy_on);
          sqlite3_bind_double(ins, 14, s.contrast_flow);
          sqlite3_bind_double(ins, 15, 1.0);
          sqlite3_step(ins);
          sqlite3_reset(ins);
        }
        sqlite3_exec(h, "COMMIT", nullptr, nullptr, nullptr);
      }
    }
    sqlite3_finalize(ins);
  }
  state.counters["samples/s"] = benchmark::Counter(1000.0 * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["bytes/sample"] = static_cast<double>(fs::file_size(path) + (fs::exists(path.string() + "-wal") ? fs::file_size(path.string() + "-wal") : 0)) /
                                   (1000.0 * static_cast<double>(state.iterations()));
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(path.string() + suffix);
}
BENCHMARK(BM_RowPerSample)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
