// The whole bake of the renal phantom at its full 512 × 512 × 400 size, stage
// by stage (issue 2: target under 30 s on the 2-core machine). One iteration:
// a bake takes seconds; each stage's wall time is reported as a counter.
#include <benchmark/benchmark.h>

#include "engine/anatomy/bake.h"

namespace {

using namespace endo::anatomy;

void BM_BakeRenalPhantom(benchmark::State& state) {
  AnatomySource source;
  source.kind = AnatomySourceKind::Phantom;
  source.phantom.kind = PhantomKind::Renal;
  BakeParams params;
  params.grading = {1e-3, 1e-3};
  for (auto _ : state) {
    const BakeResult result = bake_anatomy(source, params);
    for (const BakeStage& stage : result.stages) state.counters[stage.name + " [s]"] = stage.seconds;
    state.counters["lumen facets"] = static_cast<double>(result.model->lumen.facets.size());
    state.counters["wall tets"] = static_cast<double>(result.model->wall.tets.size());
  }
}
BENCHMARK(BM_BakeRenalPhantom)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
