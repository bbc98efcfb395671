// Inspection exports: STL, OBJ, VTK legacy (unstructured grid, polylines),
// Slicer markups curve. Each test writes a file and parses it back with an
// independent reader written here, checking the counts and values it wrote.

#include <gtest/gtest.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "engine/anatomy/export.h"
#include "engine/error.h"
#include "engine/file_util.h"

namespace fs = std::filesystem;
using endo::InputError;
using namespace endo::anatomy;

namespace {

class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = std::string("endo_export_") + info->test_suite_name() + "_" + info->name() + "_" +
                       std::to_string(::getpid());
    path_ = fs::temp_directory_path() / name;
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  bool empty() const { return fs::directory_iterator(path_) == fs::directory_iterator(); }

 private:
  fs::path path_;
};

template <class F>
void expect_input_error(F f, const std::vector<std::string>& needles) {
  try {
    f();
    ADD_FAILURE() << "no InputError thrown";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    for (const auto& n : needles) EXPECT_NE(msg.find(n), std::string::npos) << "message: " << msg << "\nmissing: " << n;
  }
}

// A closed tetrahedron surface (metres), outward CCW facets.
TriangleMesh tetra_surface() {
  TriangleMesh m;
  m.vertices = {Vec3(0, 0, 0), Vec3(0.01, 0, 0), Vec3(0, 0.02, 0), Vec3(0, 0, 0.03)};
  m.facets = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  return m;
}

template <class T>
T load_le(const std::string& s, std::size_t off) {
  T v;
  std::memcpy(&v, s.data() + off, sizeof(T));
  return v;  // this machine is little-endian (checked in the STL test)
}

// Minimal VTK legacy reader for the sections our writer emits (ASCII or binary big-endian).
class VtkReader {
 public:
  explicit VtkReader(std::string bytes) : s_(std::move(bytes)) {}
  std::string line() {
    const std::size_t nl = s_.find('\n', pos_);
    std::string l = s_.substr(pos_, nl - pos_);
    pos_ = (nl == std::string::npos) ? s_.size() : nl + 1;
    return l;
  }
  void set_binary(bool b) { binary_ = b; }
  std::vector<double> doubles(std::size_t n) {
    std::vector<double> v(n);
    if (binary_) {
      for (std::size_t i = 0; i < n; ++i) v[i] = be<double>();
      expect_newline();
    } else {
      for (std::size_t i = 0; i < n; ++i) v[i] = std::stod(token());
      skip_ws();
    }
    return v;
  }
  std::vector<std::int32_t> ints(std::size_t n) {
    std::vector<std::int32_t> v(n);
    if (binary_) {
      for (std::size_t i = 0; i < n; ++i) v[i] = be<std::int32_t>();
      expect_newline();
    } else {
      for (std::size_t i = 0; i < n; ++i) v[i] = std::stoi(token());
      skip_ws();
    }
    return v;
  }
  bool at_end() const { return pos_ >= s_.size(); }

 private:
  template <class T>
  T be() {
    EXPECT_LE(pos_ + sizeof(T), s_.size());
    unsigned char b[sizeof(T)];
    std::memcpy(b, s_.data() + pos_, sizeof(T));
    std::reverse(b, b + sizeof(T));
    pos_ += sizeof(T);
    T v;
    std::memcpy(&v, b, sizeof(T));
    return v;
  }
  void expect_newline() {
    EXPECT_EQ(s_[pos_], '\n');
    ++pos_;
  }
  void skip_ws() {
    while (pos_ < s_.size() && (s_[pos_] == ' ' || s_[pos_] == '\n')) ++pos_;
  }
  std::string token() {
    skip_ws();
    const std::size_t b = pos_;
    while (pos_ < s_.size() && s_[pos_] != ' ' && s_[pos_] != '\n') ++pos_;
    return s_.substr(b, pos_ - b);
  }
  std::string s_;
  std::size_t pos_ = 0;
  bool binary_ = false;
};

// Reads "SCALARS name double 1 / LOOKUP_TABLE default / values" blocks until the next section.
std::vector<std::pair<std::string, std::vector<double>>> read_scalars(VtkReader& r, std::size_t n, std::string& next) {
  std::vector<std::pair<std::string, std::vector<double>>> out;
  for (;;) {
    if (r.at_end()) {
      next.clear();
      return out;
    }
    const std::string l = r.line();
    std::istringstream ss(l);
    std::string kw, name, type;
    int comps = 0;
    ss >> kw;
    if (kw != "SCALARS") {
      next = l;
      return out;
    }
    ss >> name >> type >> comps;
    EXPECT_EQ(type, "double");
    EXPECT_EQ(comps, 1);
    EXPECT_EQ(r.line(), "LOOKUP_TABLE default");
    out.emplace_back(name, r.doubles(n));
  }
}

}  // namespace

TEST(Export, BinaryStlHasExpectedSizeHeaderAndMillimetreValues) {
  ASSERT_EQ(std::endian::native, std::endian::little);
  TempDir dir;
  const TriangleMesh m = tetra_surface();
  const std::string p = dir.file("tetra.stl");
  write_stl(m, p);
  const std::string s = endo::read_file(p);
  ASSERT_EQ(s.size(), 84u + 50u * 4u);
  EXPECT_NE(s.substr(0, 5), "solid");  // would be mistaken for ASCII STL
  EXPECT_NE(s.substr(0, 80).find("SPACE=LPS"), std::string::npos);
  EXPECT_EQ(load_le<std::uint32_t>(s, 80), 4u);
  // Facet 3 = (1, 2, 3): normal (1/0.01, 1/0.02, 1/0.03) normalised, vertices in mm.
  const std::size_t f3 = 84 + 3 * 50;
  const Eigen::Vector3d n = Eigen::Vector3d(1.0 / 0.01, 1.0 / 0.02, 1.0 / 0.03).normalized();
  for (int d = 0; d < 3; ++d) {
    EXPECT_NEAR(load_le<float>(s, f3 + 4 * static_cast<std::size_t>(d)), n[d], 1e-6);
  }
  const float expected_vertices[9] = {10.f, 0.f, 0.f, 0.f, 20.f, 0.f, 0.f, 0.f, 30.f};
  for (int i = 0; i < 9; ++i) EXPECT_EQ(load_le<float>(s, f3 + 12 + 4 * static_cast<std::size_t>(i)), expected_vertices[i]);
  EXPECT_EQ(load_le<std::uint16_t>(s, f3 + 48), 0u);

  // Size law over random meshes, including an empty one.
  std::mt19937 rng(3);
  for (int trial = 0; trial < 5; ++trial) {
    TriangleMesh r;
    const int nv = 3 + static_cast<int>(rng() % 50);
    for (int i = 0; i < nv; ++i) r.vertices.emplace_back(Vec3::Random());
    const int nf = trial == 0 ? 0 : static_cast<int>(rng() % 200);
    for (int f = 0; f < nf; ++f) {
      r.facets.push_back({static_cast<int>(rng() % static_cast<unsigned>(nv)), static_cast<int>(rng() % static_cast<unsigned>(nv)),
                          static_cast<int>(rng() % static_cast<unsigned>(nv))});
    }
    write_stl(r, p, 1.0);
    const std::string t = endo::read_file(p);
    EXPECT_EQ(t.size(), 84u + 50u * static_cast<std::size_t>(nf));
    EXPECT_EQ(load_le<std::uint32_t>(t, 80), static_cast<std::uint32_t>(nf));
  }
}

TEST(Export, ObjParsesBackToTheSameMesh) {
  TempDir dir;
  const TriangleMesh m = tetra_surface();
  write_obj(m, dir.file("t.obj"));
  std::istringstream in(endo::read_file(dir.file("t.obj")));
  std::vector<Vec3> v;
  std::vector<Facet> f;
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    std::string kw;
    ls >> kw;
    if (kw == "v") {
      Vec3 p;
      ls >> p[0] >> p[1] >> p[2];
      v.push_back(p);
    } else if (kw == "f") {
      Facet t;
      ls >> t[0] >> t[1] >> t[2];
      f.push_back({t[0] - 1, t[1] - 1, t[2] - 1});
    }
  }
  ASSERT_EQ(v.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_EQ(v[i], m.vertices[i] * 1000.0);
  EXPECT_EQ(f, m.facets);
}

TEST(Export, VtkUnstructuredGridAsciiAndBinary) {
  TempDir dir;
  const std::vector<Vec3> pts = {Vec3(0, 0, 0), Vec3(0.001, 0, 0), Vec3(0, 0.001, 0), Vec3(0, 0, 0.001), Vec3(0.001, 0.001, 0.001)};
  const std::vector<std::array<int, 4>> tets = {{0, 1, 2, 3}, {1, 2, 3, 4}};
  const NamedArrays point_arrays = {{"displacement_mm", {0.0, 0.25, -1.5, 3.0, 1e-9}}, {"node_id", {0, 1, 2, 3, 4}}};
  const NamedArrays cell_arrays = {{"volume_mm3", {1.0 / 6.0, 1.0 / 3.0}}};
  for (VtkEncoding enc : {VtkEncoding::ascii, VtkEncoding::binary}) {
    const bool binary = enc == VtkEncoding::binary;
    const std::string p = dir.file(binary ? "wall_bin.vtk" : "wall_ascii.vtk");
    write_vtk_unstructured(p, pts, tets, point_arrays, cell_arrays, enc);
    VtkReader r(endo::read_file(p));
    EXPECT_EQ(r.line(), "# vtk DataFile Version 3.0");
    EXPECT_NE(r.line().find("SPACE=LPS"), std::string::npos);
    EXPECT_EQ(r.line(), binary ? "BINARY" : "ASCII");
    r.set_binary(binary);
    EXPECT_EQ(r.line(), "DATASET UNSTRUCTURED_GRID");
    EXPECT_EQ(r.line(), "POINTS 5 double");
    const auto xyz = r.doubles(15);
    for (std::size_t i = 0; i < 5; ++i) {
      for (int d = 0; d < 3; ++d) EXPECT_EQ(xyz[3 * i + static_cast<std::size_t>(d)], pts[i][d] * 1000.0);
    }
    EXPECT_EQ(r.line(), "CELLS 2 10");
    EXPECT_EQ(r.ints(10), (std::vector<std::int32_t>{4, 0, 1, 2, 3, 4, 1, 2, 3, 4}));
    EXPECT_EQ(r.line(), "CELL_TYPES 2");
    EXPECT_EQ(r.ints(2), (std::vector<std::int32_t>{10, 10}));
    EXPECT_EQ(r.line(), "POINT_DATA 5");
    std::string next;
    const auto pa = read_scalars(r, 5, next);
    ASSERT_EQ(pa.size(), 2u);
    EXPECT_EQ(pa[0].first, "displacement_mm");
    EXPECT_EQ(pa[0].second, point_arrays[0].second);
    EXPECT_EQ(pa[1].first, "node_id");
    EXPECT_EQ(next, "CELL_DATA 2");
    const auto ca = read_scalars(r, 2, next);
    ASSERT_EQ(ca.size(), 1u);
    EXPECT_EQ(ca[0].first, "volume_mm3");
    EXPECT_EQ(ca[0].second, cell_arrays[0].second);
    EXPECT_TRUE(r.at_end());
  }
}

TEST(Export, VtkPolylinesAndCenterlineArraysInMillimetres) {
  TempDir dir;
  CenterlineGraph g;
  CenterlineBranch a;
  a.name = "aorta";
  for (int i = 0; i < 3; ++i) {
    CenterlinePoint p;
    p.position = Vec3(0.0, 0.0, 0.01 * i);
    p.radius = 0.0125;
    p.curvature = 4.0 * i;  // 1/m
    p.torsion = -2.0;
    p.arclength = 0.01 * i;
    a.points.push_back(p);
  }
  CenterlineBranch b;
  b.parent = 0;
  b.parent_point = 2;
  for (int i = 0; i < 4; ++i) {
    CenterlinePoint p;
    p.position = Vec3(0.002 * i, 0.0, 0.02);
    p.radius = 0.003;
    p.curvature = 50.0;
    p.arclength = 0.002 * i;
    b.points.push_back(p);
  }
  g.branches = {a, b};
  const NamedArrays grade = {{"grade", {0, 0, 1, 0, 1, 2, 2}}};
  for (VtkEncoding enc : {VtkEncoding::ascii, VtkEncoding::binary}) {
    const std::string p = dir.file(enc == VtkEncoding::binary ? "cl_bin.vtk" : "cl_ascii.vtk");
    write_vtk_centerline(p, g, grade, enc);
    VtkReader r(endo::read_file(p));
    r.line();
    r.line();
    EXPECT_EQ(r.line(), enc == VtkEncoding::binary ? "BINARY" : "ASCII");
    r.set_binary(enc == VtkEncoding::binary);
    EXPECT_EQ(r.line(), "DATASET POLYDATA");
    EXPECT_EQ(r.line(), "POINTS 7 double");
    const auto xyz = r.doubles(21);
    EXPECT_EQ(xyz[3 * 2 + 2], 20.0);  // aorta point 2 at z = 20 mm
    EXPECT_EQ(xyz[3 * 6 + 0], 6.0);   // branch point 3 at x = 6 mm
    EXPECT_EQ(r.line(), "LINES 2 9");
    EXPECT_EQ(r.ints(9), (std::vector<std::int32_t>{3, 0, 1, 2, 4, 3, 4, 5, 6}));
    EXPECT_EQ(r.line(), "POINT_DATA 7");
    std::string next;
    const auto arrays = read_scalars(r, 7, next);
    ASSERT_EQ(arrays.size(), 5u);
    EXPECT_EQ(arrays[0].first, "radius_mm");
    EXPECT_EQ(arrays[0].second, (std::vector<double>{12.5, 12.5, 12.5, 3, 3, 3, 3}));
    EXPECT_EQ(arrays[1].first, "curvature_per_mm");
    EXPECT_EQ(arrays[1].second, (std::vector<double>{0, 0.004, 0.008, 0.05, 0.05, 0.05, 0.05}));
    EXPECT_EQ(arrays[2].first, "torsion_per_mm");
    EXPECT_EQ(arrays[2].second[0], -0.002);
    EXPECT_EQ(arrays[3].first, "arclength_mm");
    EXPECT_EQ(arrays[3].second[2], 20.0);
    EXPECT_EQ(arrays[4].first, "grade");
    EXPECT_EQ(arrays[4].second, grade[0].second);
    EXPECT_EQ(next, "CELL_DATA 2");
    const auto cells = read_scalars(r, 2, next);
    ASSERT_EQ(cells.size(), 1u);
    EXPECT_EQ(cells[0].first, "branch_index");
    EXPECT_EQ(cells[0].second, (std::vector<double>{0, 1}));
  }
  // Plain polylines with a custom scale (metres in the file).
  write_vtk_polylines(dir.file("m.vtk"), {{Vec3(1, 2, 3), Vec3(4, 5, 6)}}, {}, {}, VtkEncoding::ascii, 1.0);
  VtkReader r(endo::read_file(dir.file("m.vtk")));
  for (int i = 0; i < 4; ++i) r.line();
  EXPECT_EQ(r.line(), "POINTS 2 double");
  EXPECT_EQ(r.doubles(6), (std::vector<double>{1, 2, 3, 4, 5, 6}));
  EXPECT_EQ(r.line(), "LINES 1 3");
}

TEST(Export, MarkupsCurveIsValidJsonInLpsMillimetres) {
  TempDir dir;
  const std::vector<Vec3> pts = {Vec3(0.001, -0.002, 0.003), Vec3(0.0105, 0.0, -0.25)};
  write_markups_curve(dir.file("cl.mrk.json"), pts, "left \"ICA\"");
  const YAML::Node root = YAML::LoadFile(dir.file("cl.mrk.json"));  // JSON is YAML
  EXPECT_NE(root["@schema"].as<std::string>().find("markups-schema-v1.0.3.json"), std::string::npos);
  const YAML::Node mk = root["markups"][0];
  EXPECT_EQ(mk["type"].as<std::string>(), "Curve");
  EXPECT_EQ(mk["coordinateSystem"].as<std::string>(), "LPS");
  EXPECT_EQ(mk["coordinateUnits"].as<std::string>(), "mm");
  ASSERT_EQ(mk["controlPoints"].size(), 2u);
  const YAML::Node p1 = mk["controlPoints"][1];
  EXPECT_EQ(p1["label"].as<std::string>(), "left \"ICA\"-2");
  EXPECT_EQ(p1["positionStatus"].as<std::string>(), "defined");
  EXPECT_EQ(p1["position"][0].as<double>(), 10.5);
  EXPECT_EQ(p1["position"][1].as<double>(), 0.0);
  EXPECT_EQ(p1["position"][2].as<double>(), -250.0);
  EXPECT_EQ(mk["controlPoints"][0]["position"][1].as<double>(), -2.0);
}

TEST(Export, BadInputsThrowAndWriteNothing) {
  TempDir dir;
  const std::vector<Vec3> pts = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(0, 0, 1)};
  expect_input_error([&] { write_vtk_unstructured(dir.file("a.vtk"), pts, {{0, 1, 2, 3}, {0, 1, 2, 4}}); },
                     {"a.vtk", "tetrahedron 1", "vertex index 4"});
  expect_input_error([&] { write_vtk_unstructured(dir.file("a.vtk"), pts, {{0, 1, 2, 3}}, {{"r", {1, 2, 3}}}); },
                     {"a.vtk", "point array 'r'", "3 values"});
  expect_input_error([&] { write_vtk_unstructured(dir.file("a.vtk"), pts, {{0, 1, 2, 3}}, {}, {{"has space", {1}}}); },
                     {"a.vtk", "cell array 'has space'", "whitespace"});
  expect_input_error([&] { write_vtk_unstructured(dir.file("a.vtk"), pts, {{0, 1, 2, 3}}, {}, {{"x", {1}}, {"x", {2}}}); },
                     {"a.vtk", "'x'", "twice"});
  expect_input_error([&] { write_vtk_unstructured(dir.file("a.vtk"), pts, {{0, 1, 2, 3}}, {}, {{"x", {std::nan("")}}}); },
                     {"a.vtk", "'x'", "non-finite"});
  std::vector<Vec3> bad = pts;
  bad[2][1] = std::numeric_limits<double>::infinity();
  expect_input_error([&] { write_vtk_polylines(dir.file("c.vtk"), {bad}); }, {"c.vtk", "polyline point 2", "non-finite"});
  expect_input_error([&] { write_vtk_polylines(dir.file("c.vtk"), {pts}, {{"radius_mm", {1, 2}}}); },
                     {"c.vtk", "point array 'radius_mm'", "2 values"});
  TriangleMesh m = tetra_surface();
  m.facets.push_back({0, 1, -1});
  expect_input_error([&] { write_stl(m, dir.file("s.stl")); }, {"s.stl", "facet 4", "vertex index -1"});
  expect_input_error([&] { write_obj(m, dir.file("s.obj")); }, {"s.obj", "facet 4"});
  expect_input_error([&] { write_stl(tetra_surface(), dir.file("s.stl"), 0.0); }, {"s.stl", "scale"});
  expect_input_error([&] { write_markups_curve(dir.file("m.mrk.json"), bad, "x"); }, {"m.mrk.json", "control point 2"});
  EXPECT_TRUE(dir.empty());
  expect_input_error([&] { write_stl(tetra_surface(), dir.file("no_dir/s.stl")); }, {"no_dir/s.stl"});
  EXPECT_TRUE(dir.empty());
}
