// Instruction-count profile of the whole haptic step (issue 4 benchmark) for a
// shared machine, where CPU times move by ±10 %: the PressedIntoBranch state and
// inputs of bench_step (step_bench_setup.h), a fixed number of steps in
// profiled_steps(), which callgrind counts alone:
//   valgrind --tool=callgrind --instr-atstart=no '--toggle-collect=*profiled_steps*'
//     build/h/bench/bench_step_profile 200
// then callgrind_annotate --inclusive=yes callgrind.out.<pid> (rod_step inclusive
// is the rod's share, the rest is the contact side). Argument: steps (default 200).
// --instr-atstart=no: the 15,000 steps of the preparation run uninstrumented
// (about 1 min instead of 4.5 under valgrind) until the client request below
// starts the instrumentation; without it the counts are the same but the call
// counts also count the preparation's calls.
// It prints the state digest (engine/state.h), a hash of the wall contacts and of
// every step's Output, the contact count and the corrected steps, so two builds
// can be compared bit for bit.
#include <cstdint>
#include <cstdio>
#include <cstdlib>

#include "tests/bench/step_bench_setup.h"

#if __has_include(<valgrind/callgrind.h>)
#include <valgrind/callgrind.h>
#define ENDO_CALLGRIND_START() CALLGRIND_START_INSTRUMENTATION
#else
#define ENDO_CALLGRIND_START() ((void)0)
#endif

using namespace endo;

namespace {

std::uint64_t fnv(std::uint64_t h, const void* p, size_t n) {
  const auto* b = static_cast<const unsigned char*>(p);
  for (size_t k = 0; k < n; ++k) h = (h ^ b[k]) * 1099511628211ull;
  return h;
}

std::uint64_t hash_output(std::uint64_t h, const Output& o) {
  const double v[6] = {o.axial_force_N, o.torque_Nm, o.tip_position.x(), o.tip_position.y(), o.tip_position.z(),
                       o.tip_radial_distance};
  h = fnv(h, v, sizeof v);
  const int iv[4] = {static_cast<int>(o.tip_grade), o.tip_branch, o.contact_count, o.fault ? 1 : 0};
  return fnv(h, iv, sizeof iv);
}

[[gnu::noinline]] std::uint64_t profiled_steps(const Model& m, State& s, int steps, long& contacts) {
  std::uint64_t h = 1469598103934665603ull;
  for (int i = 0; i < steps; ++i) {
    const Output o = step(m, s, Input{step_bench::pressed_insertion(i), 0.0});
    contacts += o.contact_count;
    h = hash_output(h, o);
  }
  return h;
}

}  // namespace

int main(int argc, char** argv) {
  const int steps = argc > 1 ? std::atoi(argv[1]) : 200;
  if (steps < 0) {
    std::fprintf(stderr, "usage: bench_step_profile <steps ≥ 0>\n");
    return 2;
  }
  const Model& m = step_bench::model200();
  State s = step_bench::make_pressed_state(m);
  const std::int64_t corrections0 = s.corrections, faults0 = s.faults.total();
  long contacts = 0;
  ENDO_CALLGRIND_START();  // a no-op outside valgrind
  const std::uint64_t out_hash = profiled_steps(m, s, steps, contacts);
  std::uint64_t wall = 1469598103934665603ull;
  for (const contact::WallContact& w : s.wall_contacts) {
    wall = fnv(wall, &w.facet, sizeof w.facet);
    wall = fnv(wall, w.weights.data(), sizeof w.weights);
    for (const auto& u : w.displacement) wall = fnv(wall, u.data(), 3 * sizeof(double));
    wall = fnv(wall, w.point.data(), 3 * sizeof(double));
    wall = fnv(wall, w.force.data(), 3 * sizeof(double));
    wall = fnv(wall, &w.delta, sizeof w.delta);
    wall = fnv(wall, &w.wall_stiffness, sizeof w.wall_stiffness);
  }
  std::printf("pressed, %d steps: contacts mean %.3f, corrected %lld, faults %lld, state digest %016llx, "
              "wall hash %016llx, output hash %016llx\n",
              steps, steps > 0 ? static_cast<double>(contacts) / steps : 0.0,
              static_cast<long long>(s.corrections - corrections0), static_cast<long long>(s.faults.total() - faults0),
              static_cast<unsigned long long>(state_digest(s)), static_cast<unsigned long long>(wall),
              static_cast<unsigned long long>(out_hash));
  return 0;
}
