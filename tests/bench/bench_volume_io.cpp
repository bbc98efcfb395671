// Volume I/O throughput: write and read a CT-like 128³ int16 volume as NRRD
// (raw, gzip) and MetaImage (zlib). Files live in a temporary directory.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <string>

#include "engine/anatomy/volume_io.h"

namespace fs = std::filesystem;
using namespace endo::anatomy;

namespace {

Volume ct_like(int n) {
  Volume v;
  v.geometry.size = {n, n, n};
  v.geometry.spacing = Eigen::Vector3d(0.0007, 0.0007, 0.001);
  v.voxels.resize(v.geometry.voxel_count());
  // Air outside a body cylinder, soft tissue inside, a contrast-filled vessel.
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const double x = (i - n / 2.0) / n, y = (j - n / 2.0) / n;
        const double r = std::hypot(x, y);
        float hu = r < 0.45 ? 40.0f + static_cast<float>((i * 7 + j * 13 + k * 3) % 21) : -1000.0f;
        if (std::hypot(x - 0.1, y) < 0.05) hu = 350.0f;
        v.at(i, j, k) = hu;
      }
  return v;
}

std::string temp_file(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("endo_bench_volume_io_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return (dir / name).string();
}

void run_write(benchmark::State& state, const std::string& name, bool compress) {
  const Volume v = ct_like(static_cast<int>(state.range(0)));
  const std::string path = temp_file(name);
  for (auto _ : state) write_volume(v, path, VolumeWriteOptions{compress, VoxelType::int16});
  state.SetBytesProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(v.voxels.size() * 2));
  state.counters["file_MB"] = static_cast<double>(fs::file_size(path)) / 1e6;
  fs::remove_all(fs::path(path).parent_path());
}

void run_read(benchmark::State& state, const std::string& name, bool compress) {
  const Volume v = ct_like(static_cast<int>(state.range(0)));
  const std::string path = temp_file(name);
  write_volume(v, path, VolumeWriteOptions{compress, VoxelType::int16});
  for (auto _ : state) benchmark::DoNotOptimize(read_volume(path));
  state.SetBytesProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(v.voxels.size() * 2));
  fs::remove_all(fs::path(path).parent_path());
}

void BM_WriteNrrdRaw(benchmark::State& s) { run_write(s, "w.nrrd", false); }
void BM_WriteNrrdGzip(benchmark::State& s) { run_write(s, "w.nrrd", true); }
void BM_WriteMhaZlib(benchmark::State& s) { run_write(s, "w.mha", true); }
void BM_ReadNrrdRaw(benchmark::State& s) { run_read(s, "r.nrrd", false); }
void BM_ReadNrrdGzip(benchmark::State& s) { run_read(s, "r.nrrd", true); }
void BM_ReadMhaZlib(benchmark::State& s) { run_read(s, "r.mha", true); }

}  // namespace

BENCHMARK(BM_WriteNrrdRaw)->Arg(128)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_WriteNrrdGzip)->Arg(128)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_WriteMhaZlib)->Arg(128)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ReadNrrdRaw)->Arg(128)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ReadNrrdGzip)->Arg(128)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ReadMhaZlib)->Arg(128)->Unit(benchmark::kMillisecond);

BENCHMARK_MAIN();
