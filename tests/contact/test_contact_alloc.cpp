// The 1 ms step's contact calls allocate nothing (DESIGN.md "One haptic step"):
// global operator new is counted in this executable only.
#include <atomic>
#include <cstdlib>
#include <new>
#include <random>

#include <gtest/gtest.h>

#include "engine/anatomy/wall.h"
#include "engine/contact/proxy.h"
#include "engine/contact/wall_response.h"
#include "tests/contact/contact_fixtures.h"

#include "tests/allocation_counter.h"

using endo::test_support::heap_allocations;

namespace endo::contact {
namespace {

TEST(ContactAllocation, NoAllocationInProxyUpdatesAndBisections) {
  const anatomy::TriangleMesh lumen = anatomy::fixtures::icosphere(2, 5e-3);
  const testing::Lumen l = testing::make_lumen(lumen);
  const anatomy::WallMesh wall = anatomy::build_wall(lumen, std::vector<double>(lumen.vertices.size(), 1e-3));
  const CondensedWall cw = condense_wall(wall, l.topology);
  constexpr int kNodes = 8;
  std::array<Proxy, kNodes> proxies;
  std::array<WallContact, kNodes> contacts;
  std::array<Vec3, kNodes> hips;
  for (int i = 0; i < kNodes; ++i) {
    hips[i] = Vec3::Zero();
    proxies[i] = make_free_proxy(hips[i]);
  }
  std::mt19937_64 rng(8);
  std::normal_distribution<double> g(0.0, 2e-4);
  std::uniform_real_distribution<double> u(-8e-3, 8e-3);
  const WallLaw law{6.0};
  long statuses[6] = {0, 0, 0, 0, 0, 0};
  double checksum = 0.0;
  auto step = [&](int i, bool count) {
    for (int n = 0; n < kNodes; ++n) {
      hips[n] = (i % 97 == 0) ? Vec3(u(rng), u(rng), u(rng)) : Vec3(hips[n] + Vec3(g(rng), g(rng), g(rng)));
      hips[n] = hips[n].cwiseMax(Vec3::Constant(-8e-3)).cwiseMin(Vec3::Constant(8e-3));
      const ProxyStatus s = update_proxy(l.topology, l.mesh.vertices, l.boxes, proxies[n], hips[n]);
      const Vec3 f = contact_response(cw, l.topology, proxies[n], 1000.0, law, BisectionParams{}, contacts[n]);
      checksum += f.x();
      if (count) ++statuses[static_cast<int>(s)];
    }
  };
  for (int i = 0; i < 2000; ++i) step(i, false);  // warm-up
  const long before = heap_allocations();
  for (int i = 0; i < 10000 / kNodes; ++i) step(2000 + i, true);  // 10,000 updates + responses
  const long after = heap_allocations();
  EXPECT_EQ(after - before, 0);
  // The run covered free motion, contact and releases.
  EXPECT_GT(statuses[static_cast<int>(ProxyStatus::Free)], 1000);
  EXPECT_GT(statuses[static_cast<int>(ProxyStatus::Contact)], 1000);
  EXPECT_TRUE(std::isfinite(checksum));
}

}  // namespace
}  // namespace endo::contact
