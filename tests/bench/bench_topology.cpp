// Speed of the surface pipeline on the shared carotid mesh (2,289 facets):
// import, repair, topology build, and the O(1) queries the proxy walk uses.
#include <benchmark/benchmark.h>

#include <filesystem>
#include <string>

#include "engine/anatomy/mesh_import.h"
#include "engine/anatomy/mesh_repair.h"
#include "engine/anatomy/topology.h"

namespace {

using namespace endo::anatomy;

const std::string kPath = std::string(ENDO_SHARED_DIR) + "/anatomy/carotids.stl";

RepairOptions carotid_options() {
  RepairOptions o;
  o.allow_self_intersections = true;  // carotids.stl touches itself in one spot (see test_mesh_repair)
  return o;
}

void BM_ImportAndRepairCarotids(benchmark::State& state) {
  if (!std::filesystem::exists(kPath)) {
    state.SkipWithError("carotids.stl not found");
    return;
  }
  for (auto _ : state) {
    RepairedSurface r = repair_surface(import_surface(kPath, 1e-3), carotid_options(), "carotids.stl");
    benchmark::DoNotOptimize(r.mesh.facets.data());
  }
}
BENCHMARK(BM_ImportAndRepairCarotids)->Unit(benchmark::kMillisecond);

void BM_BuildTopologyCarotids(benchmark::State& state) {
  if (!std::filesystem::exists(kPath)) {
    state.SkipWithError("carotids.stl not found");
    return;
  }
  const TriangleMesh mesh = repair_surface(import_surface(kPath, 1e-3), carotid_options(), "carotids.stl").mesh;
  for (auto _ : state) {
    Topology t = build_topology(mesh);
    benchmark::DoNotOptimize(t.edge_vertices.data());
  }
}
BENCHMARK(BM_BuildTopologyCarotids)->Unit(benchmark::kMicrosecond);

// One proxy-walk step: from a facet across one of its edges to the next facet,
// then the edge between two of its vertices (what facet ABC → edge AC → facet ACD needs).
void BM_WalkStep(benchmark::State& state) {
  if (!std::filesystem::exists(kPath)) {
    state.SkipWithError("carotids.stl not found");
    return;
  }
  const TriangleMesh mesh = repair_surface(import_surface(kPath, 1e-3), carotid_options(), "carotids.stl").mesh;
  const Topology t = build_topology(mesh);
  int f = 0;
  int k = 0;
  for (auto _ : state) {
    const int e = t.facet_edges[static_cast<size_t>(f)][static_cast<size_t>(k)];
    int g = t.facet_across(f, e);
    if (g < 0) g = (f + 1) % t.facet_count();
    const Facet& v = t.facet_vertices[static_cast<size_t>(g)];
    benchmark::DoNotOptimize(t.edge_between(v[0], v[2]));
    f = g;
    k = (k + 1) % 3;
  }
}
BENCHMARK(BM_WalkStep);

}  // namespace

BENCHMARK_MAIN();
