#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <iostream>
#include <limits>
#include <numbers>
#include <random>
#include <string>

#include "engine/anatomy/mesh_check.h"
#include "engine/anatomy/mesh_import.h"
#include "engine/anatomy/mesh_repair.h"
#include "engine/anatomy/topology.h"
#include "engine/error.h"
#include "mesh_fixtures.h"

namespace endo::anatomy {
namespace {

bool same_cyclic(const Facet& a, const Facet& b) {
  return a == b || (a[0] == b[1] && a[1] == b[2] && a[2] == b[0]) || (a[0] == b[2] && a[1] == b[0] && a[2] == b[1]);
}

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

// Every facet normal of a tube about the z axis points away from the axis.
void expect_tube_outward(const TriangleMesh& m) {
  for (size_t f = 0; f < m.facets.size(); ++f) {
    const Facet& t = m.facets[f];
    const Vec3 c = (m.vertices[static_cast<size_t>(t[0])] + m.vertices[static_cast<size_t>(t[1])] +
                    m.vertices[static_cast<size_t>(t[2])]) / 3.0;
    const Vec3 radial(c.x(), c.y(), 0.0);
    EXPECT_GT(facet_normal(m, static_cast<int>(f)).dot(radial.normalized()), 0.9) << "facet " << f;
  }
}

TEST(MeshRepair, WeldTriangleSoupCube) {
  const TriangleMesh soup = fixtures::triangle_soup(fixtures::unit_cube());
  ASSERT_EQ(soup.vertices.size(), 36u);
  int merged = 0;
  const TriangleMesh welded = weld_vertices(soup, 1e-6 * std::sqrt(3.0), &merged);
  EXPECT_EQ(merged, 28);
  EXPECT_EQ(welded.vertices.size(), 8u);
  EXPECT_EQ(welded.facets.size(), 12u);
  const MeshCheck c = check_mesh(welded);
  EXPECT_EQ(c.euler_characteristic, 2);
  EXPECT_TRUE(c.watertight());
  EXPECT_NEAR(enclosed_volume(welded), 1.0, 1e-12);

  const RepairedSurface r = repair_surface(soup, RepairOptions{}, "soup cube");
  EXPECT_EQ(r.report.welded_vertices, 28);
  EXPECT_EQ(r.report.flipped_facets, 0);
  EXPECT_EQ(r.report.components, 1);
  EXPECT_EQ(r.report.euler_characteristic, 2);
  EXPECT_TRUE(r.report.outlets.empty());
  EXPECT_TRUE(r.report.holes.empty());
  EXPECT_TRUE(check_mesh(r.mesh).watertight());
}

TEST(MeshRepair, WeldIsDeterministicLowestIndexWins) {
  TriangleMesh m;
  const double tol = 1e-3;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0.0004, 0, 0}, {0, 1, 0}, {1.0009, 0, 0}, {0.0, 0.0015, 0.0}};
  m.facets = {{0, 1, 3}, {2, 4, 3}, {5, 1, 3}};
  int merged = 0;
  const TriangleMesh w = weld_vertices(m, tol, &merged);
  EXPECT_EQ(merged, 2);                       // 2 → 0 and 4 → 1; 5 is 1.5 tol away from 0
  ASSERT_EQ(w.vertices.size(), 4u);
  EXPECT_EQ(w.vertices[0], Vec3(0, 0, 0));    // the lowest index keeps its position
  EXPECT_EQ(w.vertices[1], Vec3(1, 0, 0));
  EXPECT_EQ(w.facets[1], (Facet{0, 1, 2}));   // old 3 is new 2
  EXPECT_EQ(w.facets[2], (Facet{3, 1, 2}));
  EXPECT_THROW(weld_vertices(m, 0.0), InputError);
}

TEST(MeshRepair, WeldJitteredSoupRecoversIcosphere) {
  const TriangleMesh sphere = fixtures::icosphere(2, 0.01);
  TriangleMesh soup = fixtures::triangle_soup(sphere);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> jitter(-1e-10, 1e-10);  // far below 1e-6 × diagonal
  for (Vec3& p : soup.vertices) p += Vec3(jitter(rng), jitter(rng), jitter(rng));
  const RepairedSurface r = repair_surface(soup, RepairOptions{}, "jittered sphere");
  EXPECT_EQ(r.mesh.vertices.size(), sphere.vertices.size());
  EXPECT_EQ(r.mesh.facets.size(), sphere.facets.size());
  EXPECT_EQ(r.report.euler_characteristic, 2);
}

TEST(MeshRepair, RandomFlipsAreUndoneAndResultIsOutward) {
  const TriangleMesh sphere = fixtures::icosphere(2, 0.02, Vec3(0.1, -0.05, 0.3));
  std::mt19937 rng(11);
  for (int trial = 0; trial < 20; ++trial) {
    TriangleMesh m = sphere;
    int flipped = 0;
    for (Facet& f : m.facets) {
      if (rng() % 3 == 0) {
        std::swap(f[0], f[1]);
        ++flipped;
      }
    }
    const RepairedSurface r = repair_surface(m, RepairOptions{}, "flipped sphere");
    EXPECT_EQ(r.report.flipped_facets, flipped);
    ASSERT_EQ(r.mesh.facets.size(), sphere.facets.size());
    for (size_t f = 0; f < sphere.facets.size(); ++f) EXPECT_TRUE(same_cyclic(r.mesh.facets[f], sphere.facets[f]));
    EXPECT_GT(enclosed_volume(r.mesh), 0.0);
    EXPECT_EQ(check_mesh(r.mesh).inconsistent_edge_count, 0);
  }
}

TEST(MeshRepair, InsideOutSphereIsFlipped) {
  TriangleMesh m = fixtures::icosphere(2);
  for (Facet& f : m.facets) std::swap(f[1], f[2]);
  ASSERT_LT(enclosed_volume(m), 0.0);
  const RepairedSurface r = repair_surface(m, RepairOptions{}, "inside-out sphere");
  EXPECT_EQ(r.report.flipped_facets, static_cast<int>(m.facets.size()));
  EXPECT_NEAR(enclosed_volume(r.mesh), enclosed_volume(fixtures::icosphere(2)), 1e-12);
}

TEST(MeshRepair, OpenTubeHasTwoOutlets) {
  const double radius = 0.003;
  const double length = 0.02;
  const double z0 = 0.01;
  for (bool inside_out : {false, true}) {
    TriangleMesh m = fixtures::open_tube(9, 24, radius, length, z0);
    if (inside_out) {
      for (Facet& f : m.facets) std::swap(f[0], f[2]);
    }
    const RepairedSurface r = repair_surface(m, RepairOptions{}, "tube");
    EXPECT_TRUE(r.report.holes.empty());
    ASSERT_EQ(r.report.outlets.size(), 2u);
    EXPECT_EQ(r.report.flipped_facets, inside_out ? static_cast<int>(m.facets.size()) : 0);
    expect_tube_outward(r.mesh);
    EXPECT_EQ(r.report.euler_characteristic, 0);
    int found_top = 0;
    int found_bottom = 0;
    for (const Outlet& o : r.report.outlets) {
      EXPECT_EQ(o.vertex_count, 24);
      EXPECT_NEAR(o.radius, radius, 1e-12);  // the loop's vertices are on the circle
      EXPECT_NEAR(o.centroid.x(), 0.0, 1e-12);
      EXPECT_NEAR(o.centroid.y(), 0.0, 1e-12);
      EXPECT_LT(o.planarity, 1e-9);
      EXPECT_NEAR(o.vessel_radius, radius, 1e-12);
      EXPECT_NEAR(o.axial_departure, 1.0, 1e-9);
      // The normal points out of the lumen: away from the tube.
      if (std::abs(o.centroid.z() - (z0 + length)) < 1e-12) {
        ++found_top;
        EXPECT_NEAR(o.normal.z(), 1.0, 1e-12);
      } else if (std::abs(o.centroid.z() - z0) < 1e-12) {
        ++found_bottom;
        EXPECT_NEAR(o.normal.z(), -1.0, 1e-12);
      }
    }
    EXPECT_EQ(found_top, 1);
    EXPECT_EQ(found_bottom, 1);
  }
}

TEST(MeshRepair, ObliqueTaperedTubeEndsAreOutlets) {
  // A tube tapering from 4 mm to 2.5 mm radius, its ends cut at 25°: still outlets.
  TriangleMesh m = fixtures::open_tube(13, 20, 1.0, 0.03);
  const double tilt = std::tan(25.0 * std::numbers::pi / 180.0);
  for (Vec3& p : m.vertices) {
    const double s = p.z() / 0.03;
    const double r = 0.004 + s * (0.0025 - 0.004);
    p = Vec3(r * p.x(), r * p.y(), p.z() + tilt * r * p.x());  // shear: both end planes tilt by 25°
  }
  const RepairedSurface r = repair_surface(m, RepairOptions{}, "tapered tube");
  EXPECT_EQ(r.report.outlets.size(), 2u);
  EXPECT_TRUE(r.report.holes.empty());
}

TEST(MeshRepair, SphereWithThreeFacetsRemovedHasOneHoleAndIsRefused) {
  TriangleMesh m = fixtures::icosphere(3, 0.01);
  const Topology topo = build_topology(m);
  // Facet 0 and its neighbours across edges 0 and 1: a strip of three facets, five boundary vertices.
  std::vector<int> removed{0, topo.facet_neighbors[0][0], topo.facet_neighbors[0][1]};
  std::sort(removed.rbegin(), removed.rend());
  for (int f : removed) m.facets.erase(m.facets.begin() + f);
  const std::string msg = message_of([&] { repair_surface(m, RepairOptions{}, "holed_sphere.stl"); });
  EXPECT_TRUE(contains(msg, "holed_sphere.stl")) << msg;
  EXPECT_TRUE(contains(msg, "1 holes")) << msg;
  RepairOptions allow;
  allow.allow_holes = true;
  const RepairedSurface r = repair_surface(m, allow, "holed_sphere.stl");
  ASSERT_EQ(r.report.holes.size(), 1u);
  EXPECT_TRUE(r.report.outlets.empty());
  EXPECT_EQ(r.report.holes[0].vertex_count, 5);
  EXPECT_LT(r.report.holes[0].axial_departure, 0.5);
  // The hole's normal points out of the sphere, and its centroid sits just under the surface.
  EXPECT_GT(r.report.holes[0].normal.dot(r.report.holes[0].centroid.normalized()), 0.95);
  EXPECT_NEAR(r.report.holes[0].centroid.norm(), 0.01, 0.001);
  EXPECT_GT(enclosed_volume(r.mesh), 0.0);
}

TEST(MeshRepair, HoleInATubeWallIsAHoleNotAnOutlet) {
  // A 3 mm tube with a 1.5 mm disc of wall cut out halfway: two outlets and one hole.
  TriangleMesh m = fixtures::open_tube(21, 32, 0.003, 0.03);
  std::vector<Facet> kept;
  for (const Facet& f : m.facets) {
    const Vec3 c = (m.vertices[static_cast<size_t>(f[0])] + m.vertices[static_cast<size_t>(f[1])] +
                    m.vertices[static_cast<size_t>(f[2])]) / 3.0;
    if ((c - Vec3(0.003, 0.0, 0.015)).norm() > 0.0015) kept.push_back(f);
  }
  m.facets = kept;
  RepairOptions allow;
  allow.allow_holes = true;
  const RepairedSurface r = repair_surface(m, allow, "tube with hole");
  EXPECT_EQ(r.report.outlets.size(), 2u);
  ASSERT_EQ(r.report.holes.size(), 1u);
  EXPECT_GT(r.report.holes[0].normal.x(), 0.99);  // out of the lumen, through the wall
  EXPECT_NEAR(r.report.holes[0].centroid.z(), 0.015, 1e-9);
  EXPECT_THROW(repair_surface(m, RepairOptions{}, "tube with hole"), InputError);
}

TEST(MeshRepair, FinIsRefusedAsNonManifoldWithItsLocation) {
  TriangleMesh m = fixtures::unit_cube();
  for (Vec3& p : m.vertices) p *= 0.01;  // a 10 mm cube
  m.vertices.emplace_back(0.005, -0.01, -0.01);
  m.facets.push_back({0, 1, 8});  // a fin on edge 0–1, midpoint (5, 0, 0) mm
  const RepairedSurface d = diagnose_surface(m, RepairOptions{}, "fin.stl");
  EXPECT_EQ(d.report.non_manifold_edges, 1);
  ASSERT_EQ(d.report.non_manifold_locations.size(), 1u);
  EXPECT_NEAR((d.report.non_manifold_locations[0] - Vec3(0.005, 0.0, 0.0)).norm(), 0.0, 1e-15);
  const std::string msg = message_of([&] { repair_surface(m, RepairOptions{}, "fin.stl"); });
  EXPECT_TRUE(contains(msg, "fin.stl")) << msg;
  EXPECT_TRUE(contains(msg, "1 non-manifold edges")) << msg;
  EXPECT_TRUE(contains(msg, "(5.00, 0.00, 0.00) mm")) << msg;
}

TEST(MeshRepair, PinchVertexIsRefused) {
  // Two tetrahedra touching at one vertex.
  TriangleMesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {-1, 0, 0}, {0, -1, 0}, {0, 0, -1}};
  m.facets = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}, {0, 5, 4}, {0, 4, 6}, {0, 6, 5}, {4, 5, 6}};
  const RepairedSurface d = diagnose_surface(m, RepairOptions{}, "pinch");
  EXPECT_EQ(d.report.non_manifold_edges, 0);
  EXPECT_EQ(d.report.pinch_vertices, 1);
  ASSERT_EQ(d.report.non_manifold_locations.size(), 1u);
  EXPECT_EQ(d.report.non_manifold_locations[0], Vec3(0, 0, 0));
  EXPECT_TRUE(contains(message_of([&] { repair_surface(m, RepairOptions{}, "pinch"); }), "pinch"));
}

TEST(MeshRepair, InterpenetratingSpheresSelfIntersect) {
  const double radius = 0.01;
  const TriangleMesh a = fixtures::icosphere(2, radius);
  const Vec3 c2 = Vec3(0.9, 0.13, 0.07) * radius;  // off-axis: no vertex of one sphere lands on the other's
  const TriangleMesh b = fixtures::icosphere(2, radius, c2);
  EXPECT_TRUE(self_intersections(a).empty());
  EXPECT_TRUE(self_intersections(fixtures::merged(a, fixtures::icosphere(2, radius, Vec3(3 * radius, 0, 0)))).empty());
  const TriangleMesh both = fixtures::merged(a, b);
  const RepairedSurface d = diagnose_surface(both, RepairOptions{}, "two spheres");
  EXPECT_EQ(d.report.components, 2);
  // The spheres meet on a circle on their bisector plane; every location lies near both
  // (within the chord error of the icosphere, < 2 % of r for 320 facets).
  ASSERT_GE(d.report.self_intersection_locations.size(), 20u);
  for (const Vec3& p : d.report.self_intersection_locations) {
    EXPECT_NEAR(p.norm(), radius, 0.03 * radius);
    EXPECT_NEAR((p - c2).norm(), radius, 0.03 * radius);
  }
  const std::string msg = message_of([&] { repair_surface(both, RepairOptions{}, "two_spheres.obj"); });
  EXPECT_TRUE(contains(msg, "two_spheres.obj")) << msg;
  EXPECT_TRUE(contains(msg, "self-intersecting")) << msg;
  RepairOptions allow;
  allow.allow_self_intersections = true;
  EXPECT_NO_THROW(repair_surface(both, allow, "two_spheres.obj"));
}

TEST(MeshRepair, TriangleTriangleCases) {
  auto pair = [](std::array<Vec3, 3> p, std::array<Vec3, 3> q) {
    TriangleMesh m;
    m.vertices = {p[0], p[1], p[2], q[0], q[1], q[2]};
    m.facets = {{0, 1, 2}, {3, 4, 5}};
    return self_intersections(m).size();
  };
  const std::array<Vec3, 3> base{Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0)};
  // Piercing: a vertical triangle through the interior.
  EXPECT_EQ(pair(base, {Vec3(0.2, 0.2, -1), Vec3(0.3, 0.2, 1), Vec3(0.25, 0.3, 1)}), 1u);
  // Above the plane: none.
  EXPECT_EQ(pair(base, {Vec3(0.2, 0.2, 0.1), Vec3(0.3, 0.2, 1), Vec3(0.25, 0.3, 1)}), 0u);
  // Crossing the plane outside the triangle: none.
  EXPECT_EQ(pair(base, {Vec3(0.8, 0.8, -1), Vec3(0.9, 0.8, 1), Vec3(0.85, 0.9, 1)}), 0u);
  // Coplanar overlapping and coplanar apart.
  EXPECT_EQ(pair(base, {Vec3(0.1, 0.1, 0), Vec3(1.1, 0.1, 0), Vec3(0.1, 1.1, 0)}), 1u);
  EXPECT_EQ(pair(base, {Vec3(0.6, 0.6, 0), Vec3(1.6, 0.6, 0), Vec3(0.6, 1.6, 0)}), 0u);
  // Touching: a vertex on the other's edge (a T-junction between two sheets).
  EXPECT_EQ(pair(base, {Vec3(0.5, 0, 0), Vec3(0.5, -1, 1), Vec3(0.5, -1, -1)}), 1u);
}

TEST(MeshRepair, DuplicateAndDegenerateFacetsRemoved) {
  TriangleMesh m = fixtures::unit_cube();
  m.facets.push_back(m.facets[3]);                              // exact duplicate
  m.facets.push_back({m.facets[5][0], m.facets[5][2], m.facets[5][1]});  // reversed duplicate
  m.facets.push_back({2, 2, 7});                                // repeated vertex
  m.vertices.emplace_back(0.5, 0.0, 0.0);                       // on edge 0–1
  m.facets.push_back({0, 1, 8});                                // zero area
  m.vertices.emplace_back(7.0, 7.0, 7.0);                       // unreferenced
  const RepairedSurface r = repair_surface(m, RepairOptions{}, "dirty cube");
  EXPECT_EQ(r.report.duplicate_removed, 2);
  EXPECT_EQ(r.report.degenerate_removed, 2);
  EXPECT_EQ(r.report.unreferenced_removed, 2);
  EXPECT_EQ(r.mesh.facets.size(), 12u);
  EXPECT_EQ(r.mesh.vertices.size(), 8u);
  EXPECT_TRUE(check_mesh(r.mesh).watertight());
  EXPECT_NEAR(enclosed_volume(r.mesh), 1.0, 1e-12);
}

TEST(MeshRepair, NonOrientableMobiusStripIsRefused) {
  // A Möbius strip: 12 quads around a loop with a half twist.
  TriangleMesh m;
  const int n = 12;
  for (int i = 0; i < n; ++i) {
    const double u = 2.0 * std::numbers::pi * i / n;
    for (double w : {-0.3, 0.3}) {
      m.vertices.emplace_back((1 + w * std::cos(u / 2)) * std::cos(u), (1 + w * std::cos(u / 2)) * std::sin(u),
                              w * std::sin(u / 2));
    }
  }
  for (int i = 0; i < n; ++i) {
    const int a = 2 * i, b = 2 * i + 1;
    const int c = i + 1 < n ? 2 * (i + 1) : 1;  // the twist swaps the sides at the seam
    const int d = i + 1 < n ? 2 * (i + 1) + 1 : 0;
    m.facets.push_back({a, c, d});
    m.facets.push_back({a, d, b});
  }
  const RepairedSurface d = diagnose_surface(m, RepairOptions{}, "mobius");
  EXPECT_EQ(d.report.non_orientable_components, 1);
  EXPECT_TRUE(contains(message_of([&] { repair_surface(m, RepairOptions{}, "mobius"); }), "non-orientable"));
}

TEST(MeshRepair, EmptyAndNonFiniteMeshesRefusedNamingTheSource) {
  std::string msg = message_of([] { repair_surface(TriangleMesh{}, RepairOptions{}, "empty.stl"); });
  EXPECT_TRUE(contains(msg, "empty.stl")) << msg;
  EXPECT_TRUE(contains(msg, "empty mesh")) << msg;

  TriangleMesh nan_mesh = fixtures::unit_cube();
  for (Vec3& p : nan_mesh.vertices) p.setConstant(std::numeric_limits<double>::quiet_NaN());
  msg = message_of([&] { repair_surface(nan_mesh, RepairOptions{}, "nan.stl"); });
  EXPECT_TRUE(contains(msg, "nan.stl")) << msg;
  EXPECT_TRUE(contains(msg, "8 of 8 vertices with NaN or infinite")) << msg;

  TriangleMesh inf_mesh = fixtures::unit_cube();
  inf_mesh.vertices[3].x() = std::numeric_limits<double>::infinity();
  msg = message_of([&] { repair_surface(inf_mesh, RepairOptions{}, "inf.stl"); });
  EXPECT_TRUE(contains(msg, "1 of 8 vertices")) << msg;

  TriangleMesh point = fixtures::unit_cube();
  for (Vec3& p : point.vertices) p = Vec3(1, 2, 3);
  EXPECT_TRUE(contains(message_of([&] { repair_surface(point, RepairOptions{}, "point.stl"); }), "zero extent"));
}

TEST(MeshRepair, Carotids) {
  const std::string path = std::string(ENDO_SHARED_DIR) + "/anatomy/carotids.stl";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "carotids.stl not found at " << path;
  const TriangleMesh raw = import_surface(path, 1e-3);
  ASSERT_EQ(raw.facets.size(), 2289u);

  // The surface touches and crosses itself in one spot (a vertex of one sheet on an
  // edge of another, near the bifurcation): refused by default, with the place.
  const std::string msg = message_of([&] { repair_surface(raw, RepairOptions{}, "carotids.stl"); });
  EXPECT_TRUE(contains(msg, "carotids.stl: 3 self-intersecting facet pairs")) << msg;

  RepairOptions options;
  options.allow_self_intersections = true;
  const RepairedSurface r = repair_surface(raw, options, "carotids.stl");
  std::cout << r.report.summary();
  const RepairReport& rep = r.report;
  EXPECT_EQ(rep.output_vertices, 1164);
  EXPECT_EQ(rep.welded_vertices, 6867 - 1164);
  EXPECT_EQ(rep.output_facets, 2289);
  EXPECT_EQ(rep.degenerate_removed, 0);
  EXPECT_EQ(rep.duplicate_removed, 0);
  EXPECT_EQ(rep.components, 1);
  EXPECT_EQ(rep.euler_characteristic, -1);  // a sphere with three open ends
  EXPECT_EQ(rep.flipped_facets, 2289);      // the file's winding is inward throughout
  EXPECT_TRUE(rep.holes.empty());
  ASSERT_EQ(rep.outlets.size(), 3u);
  ASSERT_EQ(rep.self_intersection_locations.size(), 3u);
  for (const Vec3& p : rep.self_intersection_locations) EXPECT_LT((p - Vec3(-1.14e-3, -45.89e-3, 7.07e-3)).norm(), 0.3e-3);

  // Outlets by radius: the common carotid (4.7 mm, top) and the two branches (3.5 mm and 3.1 mm).
  std::vector<Outlet> outlets = rep.outlets;
  std::sort(outlets.begin(), outlets.end(), [](const Outlet& a, const Outlet& b) { return a.radius > b.radius; });
  const std::array<Vec3, 3> centroid_mm{Vec3(0.70, 0.77, -0.01), Vec3(17.74, -65.38, 40.72), Vec3(1.92, -83.19, 22.28)};
  const std::array<double, 3> radius_mm{4.70, 3.47, 3.13};
  const std::array<int, 3> count{16, 14, 11};
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_LT((outlets[i].centroid * 1e3 - centroid_mm[i]).norm(), 0.01) << i;
    EXPECT_NEAR(outlets[i].radius * 1e3, radius_mm[i], 0.005) << i;
    EXPECT_EQ(outlets[i].vertex_count, count[i]) << i;
    EXPECT_GT(outlets[i].axial_departure, 0.7) << i;
  }

  // Consistent, outward orientation; the topology builds; each outlet's normal points
  // away from the rest of the vessel.
  const MeshCheck check = check_mesh(r.mesh);
  EXPECT_EQ(check.inconsistent_edge_count, 0);
  EXPECT_EQ(check.non_manifold_edge_count, 0);
  EXPECT_EQ(check.boundary_loops.size(), 3u);
  const Topology topo = build_topology(r.mesh, "carotids.stl");
  EXPECT_EQ(topo.vertex_count - topo.edge_count() + topo.facet_count(), -1);
  Vec3 mean = Vec3::Zero();
  for (const Vec3& p : r.mesh.vertices) mean += p;
  mean /= static_cast<double>(r.mesh.vertices.size());
  for (const Outlet& o : outlets) EXPECT_GT(o.normal.dot(o.centroid - mean), 0.0);
  // Capped volume positive (the repair's outward test), here recomputed with the caps.
  TriangleMesh capped = r.mesh;
  for (const Outlet& o : outlets) {
    const int c = static_cast<int>(capped.vertices.size());
    capped.vertices.push_back(o.centroid);
    for (size_t i = 0; i < o.vertices.size(); ++i) {
      capped.facets.push_back({o.vertices[(i + 1) % o.vertices.size()], o.vertices[i], c});
    }
  }
  EXPECT_TRUE(check_mesh(capped).watertight());
  EXPECT_GT(enclosed_volume(capped), 3e-6);  // several cm³ of lumen
}

}  // namespace
}  // namespace endo::anatomy
