#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "engine/anatomy/mesh_import.h"
#include "engine/error.h"

namespace endo::anatomy {
namespace {

namespace fs = std::filesystem;

// A tetrahedron in millimetres (coordinates exact in float32), outward-wound.
const std::vector<Vec3> kCorners{{1.5, 2.25, -3.0}, {11.5, 2.25, -3.0}, {1.5, 14.75, -3.0}, {1.5, 2.25, 6.125}};
const std::vector<Facet> kFacets{{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};

class MeshImport : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("endo_mesh_import_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string write(const std::string& name, const std::string& bytes) const {
    const fs::path p = dir_ / name;
    std::ofstream out(p, std::ios::binary);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    return p.string();
  }

  fs::path dir_;
};

void put_u32(std::string& s, std::uint32_t v) {
  char b[4];
  std::memcpy(b, &v, 4);  // little-endian host (x86-64), as STL is
  s.append(b, 4);
}
void put_f32(std::string& s, float v) {
  char b[4];
  std::memcpy(b, &v, 4);
  s.append(b, 4);
}

std::string binary_stl() {
  std::string s(80, ' ');
  s.replace(0, 16, "binary test file");
  put_u32(s, static_cast<std::uint32_t>(kFacets.size()));
  for (const Facet& f : kFacets) {
    for (int k = 0; k < 3; ++k) put_f32(s, 0.0f);  // normal: not used
    for (int v : f) {
      for (int k = 0; k < 3; ++k) put_f32(s, static_cast<float>(kCorners[static_cast<size_t>(v)][k]));
    }
    s.append(2, '\0');  // attribute byte count
  }
  return s;
}

std::string ascii_stl() {
  std::ostringstream s;
  s << "solid tetra\n";
  for (const Facet& f : kFacets) {
    s << "  facet normal 0 0 0\n    outer loop\n";
    for (int v : f) {
      const Vec3& p = kCorners[static_cast<size_t>(v)];
      s << "      vertex " << p.x() << " " << p.y() << " " << p.z() << "\n";
    }
    s << "    endloop\n  endfacet\n";
  }
  s << "endsolid tetra\n";
  return s.str();
}

std::string obj() {
  std::ostringstream s;
  s << "# tetrahedron\n";
  for (const Vec3& p : kCorners) s << "v " << p.x() << " " << p.y() << " " << p.z() << "\n";
  for (const Facet& f : kFacets) s << "f " << f[0] + 1 << " " << f[1] + 1 << " " << f[2] + 1 << "\n";
  return s.str();
}

std::string ply() {
  std::ostringstream s;
  s << "ply\nformat ascii 1.0\nelement vertex " << kCorners.size()
    << "\nproperty float x\nproperty float y\nproperty float z\nelement face " << kFacets.size()
    << "\nproperty list uchar int vertex_indices\nend_header\n";
  for (const Vec3& p : kCorners) s << p.x() << " " << p.y() << " " << p.z() << "\n";
  for (const Facet& f : kFacets) s << "3 " << f[0] << " " << f[1] << " " << f[2] << "\n";
  return s.str();
}

// Each imported facet has the expected corners, in metres, in the file's order
// (up to a cyclic rotation, which keeps the winding).
void expect_tetrahedron(const TriangleMesh& m, const std::string& what) {
  ASSERT_EQ(m.facets.size(), kFacets.size()) << what;
  for (size_t f = 0; f < kFacets.size(); ++f) {
    std::array<Vec3, 3> got;
    std::array<Vec3, 3> want;
    for (int k = 0; k < 3; ++k) {
      got[static_cast<size_t>(k)] = m.vertices[static_cast<size_t>(m.facets[f][static_cast<size_t>(k)])];
      want[static_cast<size_t>(k)] = 1e-3 * kCorners[static_cast<size_t>(kFacets[f][static_cast<size_t>(k)])];
    }
    bool match = false;
    for (int r = 0; r < 3 && !match; ++r) {
      bool all = true;
      for (int k = 0; k < 3; ++k) {
        all = all && (got[static_cast<size_t>((k + r) % 3)] - want[static_cast<size_t>(k)]).norm() < 1e-12;
      }
      match = all;
    }
    EXPECT_TRUE(match) << what << " facet " << f << ": got " << got[0].transpose() << " / " << got[1].transpose()
                       << " / " << got[2].transpose();
  }
}

TEST_F(MeshImport, BinaryStlRoundTrip) {
  const std::string bytes = binary_stl();
  ASSERT_EQ(bytes.size(), 84u + 50u * kFacets.size());
  const TriangleMesh m = import_surface(write("tetra.stl", bytes), 1e-3);
  expect_tetrahedron(m, "binary STL");
  EXPECT_EQ(m.vertices.size(), 12u);  // identical vertices are not joined
}

TEST_F(MeshImport, AsciiStlRoundTrip) { expect_tetrahedron(import_surface(write("tetra_ascii.stl", ascii_stl()), 1e-3), "ASCII STL"); }

TEST_F(MeshImport, ObjRoundTrip) { expect_tetrahedron(import_surface(write("tetra.obj", obj()), 1e-3), "OBJ"); }

TEST_F(MeshImport, PlyRoundTrip) { expect_tetrahedron(import_surface(write("tetra.ply", ply()), 1e-3), "PLY"); }

TEST_F(MeshImport, UnitScaleIsTheCallers) {
  const TriangleMesh m = import_surface(write("tetra.obj", obj()), 1.0);
  const auto b = bounds(m);
  EXPECT_EQ(b[0], Vec3(1.5, 2.25, -3.0));
  EXPECT_EQ(b[1], Vec3(11.5, 14.75, 6.125));
}

TEST_F(MeshImport, QuadsAreTriangulated) {
  const std::string quad = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
  const TriangleMesh m = import_surface(write("quad.obj", quad), 1e-3);
  ASSERT_EQ(m.facets.size(), 2u);
  double area = 0.0;
  for (int f = 0; f < 2; ++f) area += facet_area(m, f);
  EXPECT_NEAR(area, 1e-6, 1e-18);
  for (int f = 0; f < 2; ++f) EXPECT_NEAR(facet_normal(m, f).z(), 1.0, 1e-12);  // winding kept
}

TEST_F(MeshImport, Errors) {
  auto message = [](const std::string& path, double unit = 1e-3) {
    try {
      import_surface(path, unit);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string missing = (dir_ / "missing.stl").string();
  std::string msg = message(missing);
  EXPECT_NE(msg.find(missing), std::string::npos) << msg;
  EXPECT_NE(msg.find("no such file"), std::string::npos) << msg;

  const std::string garbage = write("garbage.xyzq", std::string("\x01\x02\x03 not a mesh at all \xff\xfe", 25));
  msg = message(garbage);
  EXPECT_NE(msg.find(garbage), std::string::npos) << msg;
  EXPECT_NE(msg.find("assimp cannot read"), std::string::npos) << msg;

  const std::string no_faces = write("points.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n");
  msg = message(no_faces);
  EXPECT_NE(msg.find(no_faces), std::string::npos) << msg;
  EXPECT_NE(msg.find("no triangles"), std::string::npos) << msg;

  const std::string lines_only = write("lines.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nl 2 3\n");
  msg = message(lines_only);
  EXPECT_NE(msg.find(lines_only), std::string::npos) << msg;
  EXPECT_NE(msg.find("no triangles"), std::string::npos) << msg;

  const std::string good = write("tetra.obj", obj());
  EXPECT_NE(message(good, 0.0).find("metres per unit"), std::string::npos);
  EXPECT_NE(message(good, -1e-3).find("metres per unit"), std::string::npos);
}

TEST(MeshImportShared, Carotids) {
  const std::string path = std::string(ENDO_SHARED_DIR) + "/anatomy/carotids.stl";
  if (!fs::exists(path)) GTEST_SKIP() << "carotids.stl not found at " << path;
  const TriangleMesh m = import_surface(path, 1e-3);
  EXPECT_EQ(m.facets.size(), 2289u);
  EXPECT_EQ(m.vertices.size(), 3u * 2289u);  // binary STL: three corners per facet, not joined
  const auto b = bounds(m);
  // Extent read independently from the file's float32 corners, in mm.
  EXPECT_NEAR(b[0].x() * 1e3, -9.827485, 1e-5);
  EXPECT_NEAR(b[1].x() * 1e3, 20.502674, 1e-5);
  EXPECT_NEAR(b[0].y() * 1e3, -83.253380, 1e-5);
  EXPECT_NEAR(b[1].y() * 1e3, 0.794063, 1e-5);
  EXPECT_NEAR(b[0].z() * 1e3, -5.248536, 1e-5);
  EXPECT_NEAR(b[1].z() * 1e3, 42.014103, 1e-5);
}

}  // namespace
}  // namespace endo::anatomy
