// Full-size renal phantom (512×512×400 at 0.683×0.683×0.7 mm, seed 0 II.A's CT
// grid) generation, and seeded region growing on it.
#include <benchmark/benchmark.h>

#include "engine/anatomy/phantom.h"
#include "engine/anatomy/segmentation.h"

namespace {

using namespace endo::anatomy;

void BM_RenalPhantomFullSize(benchmark::State& state) {
  PhantomParams p;  // defaults: renal, 512×512×400, supersampling 3, noise 15 HU
  p.threads = static_cast<int>(state.range(0));
  for (auto _ : state) {
    Phantom ph = make_phantom(p);
    benchmark::DoNotOptimize(ph.volume.voxels.data());
  }
  state.counters["voxels"] = double(p.size[0]) * p.size[1] * p.size[2];
}
BENCHMARK(BM_RenalPhantomFullSize)->Arg(1)->Arg(2)->Unit(benchmark::kSecond)->Iterations(1)->UseRealTime();

void BM_SegmentRenalFullSize(benchmark::State& state) {
  PhantomParams p;
  const Phantom ph = make_phantom(p);
  SegmentationParams s;
  for (const auto& [name, x] : ph.seeds) s.seeds.push_back(x);
  s.lower_hu = float(0.5 * (p.levels.lumen_hu + p.levels.soft_tissue_hu));
  s.upper_hu = float(0.5 * (p.levels.lumen_hu + p.levels.cancellous_hu));
  s.connectivity = static_cast<int>(state.range(0));
  double d = 0;
  SegmentationReport rep;
  for (auto _ : state) {
    Mask m = segment_region_growing(ph.volume, s, &rep);
    state.PauseTiming();
    d = dice(m, ph.truth_mask);
    state.ResumeTiming();
  }
  state.counters["dice"] = d;
  state.counters["lumen_voxels"] = double(rep.voxel_count);
  state.counters["holes_filled"] = double(rep.holes_filled);
}
BENCHMARK(BM_SegmentRenalFullSize)->Arg(6)->Arg(26)->Unit(benchmark::kMillisecond)->Iterations(3)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
