// NRRD / MetaImage reading and writing, and the atomic file helpers.
//
// Known answers: bit-exact voxel round trips for every voxel type, encoding
// and format; geometry to 1e-12; the physical position of a voxel under a
// rotated direction matrix computed by hand; RAS → LPS; ITK's TransformMatrix
// convention; every malformed input → InputError naming the file and field.

#include <gtest/gtest.h>
#include <sys/resource.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <csignal>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "engine/anatomy/volume_io.h"
#include "engine/error.h"
#include "engine/file_util.h"

namespace fs = std::filesystem;
using endo::InputError;
using namespace endo::anatomy;

namespace {

// A fresh directory per test, removed afterwards.
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = std::string("endo_volume_io_") + info->test_suite_name() + "_" + info->name() + "_" +
                       std::to_string(::getpid());
    for (char& c : name) {
      if (c == '/') c = '_';
    }
    path_ = fs::temp_directory_path() / name;
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  const fs::path& path() const { return path_; }
  // Names of everything in the directory (to prove nothing was left behind).
  std::vector<std::string> listing() const {
    std::vector<std::string> out;
    for (const auto& e : fs::directory_iterator(path_)) out.push_back(e.path().filename().string());
    std::sort(out.begin(), out.end());
    return out;
  }

 private:
  fs::path path_;
};

void put(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::string gzip(const std::string& raw, bool gzip_wrapper = true) {
  z_stream zs{};
  EXPECT_EQ(deflateInit2(&zs, 6, Z_DEFLATED, gzip_wrapper ? 31 : 15, 8, Z_DEFAULT_STRATEGY), Z_OK);
  std::string out(deflateBound(&zs, static_cast<uLong>(raw.size())) + 64, '\0');
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(raw.data()));
  zs.avail_in = static_cast<uInt>(raw.size());
  zs.next_out = reinterpret_cast<Bytef*>(out.data());
  zs.avail_out = static_cast<uInt>(out.size());
  EXPECT_EQ(deflate(&zs, Z_FINISH), Z_STREAM_END);
  out.resize(zs.total_out);
  deflateEnd(&zs);
  return out;
}

// Runs f, expects an InputError whose message contains every needle.
template <class F>
void expect_input_error(F f, const std::vector<std::string>& needles) {
  try {
    f();
    ADD_FAILURE() << "no InputError thrown; expected one mentioning " << (needles.empty() ? "" : needles[0]);
  } catch (const InputError& e) {
    const std::string msg = e.what();
    for (const auto& n : needles) EXPECT_NE(msg.find(n), std::string::npos) << "message: " << msg << "\nmissing: " << n;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "wrong exception type: " << e.what();
  }
}

template <class T>
std::string le_bytes(const std::vector<T>& v, bool big_endian = false) {
  std::string out(v.size() * sizeof(T), '\0');
  for (std::size_t i = 0; i < v.size(); ++i) {
    unsigned char b[sizeof(T)];
    std::memcpy(b, &v[i], sizeof(T));
    if (big_endian) std::reverse(b, b + sizeof(T));
    std::memcpy(out.data() + i * sizeof(T), b, sizeof(T));
  }
  return out;
}

// A geometry with a rotation that is not axis-aligned, anisotropic spacing and an offset origin.
ImageGeometry rotated_geometry() {
  ImageGeometry g;
  g.size = {5, 4, 3};
  g.spacing = Eigen::Vector3d(0.00075, 0.0012, 0.0025);
  g.origin = Eigen::Vector3d(-0.1234, 0.0567, -0.3);
  const Eigen::Matrix3d r =
      (Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(-0.7, Eigen::Vector3d(1, 1, 0).normalized()))
          .toRotationMatrix();
  g.direction = r;
  return g;
}

// Values exactly representable in `type` (and in float), covering the type's extremes.
std::vector<float> values_for(VoxelType type, std::size_t n) {
  std::vector<float> v(n);
  std::mt19937 rng(42);
  std::vector<float> special;
  switch (type) {
    case VoxelType::int8: special = {-128.f, 127.f, 0.f, -1.f}; break;
    case VoxelType::uint8: special = {0.f, 255.f, 1.f}; break;
    case VoxelType::int16: special = {-32768.f, 32767.f, -1024.f, 3071.f}; break;
    case VoxelType::uint16: special = {0.f, 65535.f}; break;
    case VoxelType::int32: special = {-2147483648.f, 2147483520.f, -16777216.f}; break;
    case VoxelType::uint32: special = {0.f, 4294967040.f, 16777216.f}; break;
    case VoxelType::int64: special = {-9223372036854775808.f, 9223371487098961920.f, -1099511627776.f}; break;
    case VoxelType::uint64: special = {0.f, 18446742974197923840.f, 1099511627776.f}; break;
    case VoxelType::float32:
    case VoxelType::float64:
      special = {std::numeric_limits<float>::max(), -std::numeric_limits<float>::max(),
                 std::numeric_limits<float>::denorm_min(), -0.0f, std::numeric_limits<float>::infinity(),
                 -std::numeric_limits<float>::infinity(), 1e-30f};
      break;
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (i < special.size()) {
      v[i] = special[i];
      continue;
    }
    switch (type) {
      case VoxelType::int8: v[i] = static_cast<float>(static_cast<int>(rng() % 256) - 128); break;
      case VoxelType::uint8: v[i] = static_cast<float>(rng() % 256); break;
      case VoxelType::int16: v[i] = static_cast<float>(static_cast<int>(rng() % 65536) - 32768); break;
      case VoxelType::uint16: v[i] = static_cast<float>(rng() % 65536); break;
      case VoxelType::int32:
      case VoxelType::int64: v[i] = static_cast<float>(static_cast<int>(rng() % 33554432) - 16777216); break;
      case VoxelType::uint32:
      case VoxelType::uint64: v[i] = static_cast<float>(rng() % 16777217); break;
      case VoxelType::float32:
      case VoxelType::float64:
        v[i] = std::uniform_real_distribution<float>(-3000.f, 3000.f)(rng);
        break;
    }
  }
  return v;
}

const char* nrrd_name(VoxelType t) {
  switch (t) {
    case VoxelType::int8: return "signed char";
    case VoxelType::uint8: return "uchar";
    case VoxelType::int16: return "short";
    case VoxelType::uint16: return "ushort";
    case VoxelType::int32: return "int";
    case VoxelType::uint32: return "uint";
    case VoxelType::int64: return "longlong";
    case VoxelType::uint64: return "ulonglong";
    case VoxelType::float32: return "float";
    case VoxelType::float64: return "double";
  }
  return "";
}
const char* met_name(VoxelType t) {
  switch (t) {
    case VoxelType::int8: return "MET_CHAR";
    case VoxelType::uint8: return "MET_UCHAR";
    case VoxelType::int16: return "MET_SHORT";
    case VoxelType::uint16: return "MET_USHORT";
    case VoxelType::int32: return "MET_INT";
    case VoxelType::uint32: return "MET_UINT";
    case VoxelType::int64: return "MET_LONG_LONG";
    case VoxelType::uint64: return "MET_ULONG_LONG";
    case VoxelType::float32: return "MET_FLOAT";
    case VoxelType::float64: return "MET_DOUBLE";
  }
  return "";
}

void expect_geometry_near(const ImageGeometry& a, const ImageGeometry& b, double tol) {
  EXPECT_EQ(a.size, b.size);
  EXPECT_LE((a.spacing - b.spacing).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((a.origin - b.origin).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((a.direction - b.direction).cwiseAbs().maxCoeff(), tol);
}

const std::vector<VoxelType> kAllTypes = {VoxelType::int8,   VoxelType::uint8,  VoxelType::int16,  VoxelType::uint16,
                                          VoxelType::int32,  VoxelType::uint32, VoxelType::int64,  VoxelType::uint64,
                                          VoxelType::float32, VoxelType::float64};

// Geometry of the hand-made headers below: i axis (0.6, 0.8, 0)·2 mm, j axis
// (-0.8, 0.6, 0)·0.5 mm, k axis (0, 0, 1)·3 mm, origin (10, -20, 30) mm.
// Voxel (2, 4, 1): origin + 2·(1.2, 1.6, 0) + 4·(-0.4, 0.3, 0) + 1·(0, 0, 3)
//                = (10 + 2.4 - 1.6, -20 + 3.2 + 1.2, 30 + 3) = (10.8, -15.6, 33) mm.
const Eigen::Vector3d kVoxel241Mm(10.8, -15.6, 33.0);

std::string hand_nrrd_header(const std::string& space, const std::string& encoding, const std::string& type = "ushort",
                             const std::string& endian = "little") {
  return "NRRD0004\n"
         "# hand-written test header\n"
         "type: " + type + "\n"
         "dimension: 3\n"
         "space: " + space + "\n"
         "sizes: 3 5 2\n"
         "space directions: (1.2,1.6,0) (-0.4, 0.3, 0) (0,0,3)\n"
         "kinds: domain domain domain\n"
         "endian: " + endian + "\n"
         "encoding: " + encoding + "\n"
         "space origin: (10,-20,30)\n"
         "\n";
}

std::vector<std::uint16_t> index_times_ten() {
  std::vector<std::uint16_t> v(30);
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = static_cast<std::uint16_t>(10 * i);
  return v;
}

}  // namespace

// ---------------------------------------------------------------- round trips

TEST(VolumeIo, RoundTripEveryTypeFormatAndEncodingIsBitExact) {
  TempDir dir;
  const ImageGeometry g = rotated_geometry();
  int cases = 0;
  for (VoxelType type : kAllTypes) {
    Volume v;
    v.geometry = g;
    v.voxels = values_for(type, g.voxel_count());
    for (const std::string ext : {".nrrd", ".nhdr", ".mha", ".mhd"}) {
      for (bool compress : {false, true}) {
        const std::string path = dir.file("rt_" + std::to_string(static_cast<int>(type)) + (compress ? "_z" : "_r") + ext);
        write_volume(v, path, VolumeWriteOptions{compress, type});
        const Volume back = read_volume(path);
        ASSERT_EQ(back.voxels.size(), v.voxels.size()) << path;
        EXPECT_EQ(std::memcmp(back.voxels.data(), v.voxels.data(), v.voxels.size() * sizeof(float)), 0)
            << "voxels differ for " << path;
        expect_geometry_near(back.geometry, g, 1e-12);
        // The header declares the requested type and encoding.
        const std::string header = endo::read_file(path).substr(0, 700);
        if (ext == ".nrrd" || ext == ".nhdr") {
          EXPECT_NE(header.find(std::string("\ntype: ") + nrrd_name(type) + "\n"), std::string::npos) << header;
          EXPECT_NE(header.find(compress ? "encoding: gzip" : "encoding: raw"), std::string::npos);
          EXPECT_NE(header.find("space: left-posterior-superior"), std::string::npos);
        } else {
          EXPECT_NE(header.find(std::string("ElementType = ") + met_name(type) + "\n"), std::string::npos) << header;
          EXPECT_NE(header.find(compress ? "CompressedData = True" : "CompressedData = False"), std::string::npos);
        }
        ++cases;
      }
    }
  }
  EXPECT_EQ(cases, 10 * 4 * 2);
  // Detached formats left their data files beside the headers, nothing else (no temp files).
  for (const auto& name : dir.listing()) EXPECT_EQ(name.find(".tmp."), std::string::npos) << name;
  EXPECT_TRUE(fs::exists(dir.file("rt_8_z.raw.gz")));
  EXPECT_TRUE(fs::exists(dir.file("rt_8_r.raw")));
  EXPECT_TRUE(fs::exists(dir.file("rt_8_z.zraw")));
}

TEST(VolumeIo, RawDataIsTheVoxelArrayIFastest) {
  // The raw NRRD payload must be exactly the float voxels in i-fastest order.
  TempDir dir;
  Volume v;
  v.geometry.size = {4, 3, 2};
  v.voxels.resize(24);
  for (int i = 0; i < 24; ++i) v.voxels[static_cast<std::size_t>(i)] = static_cast<float>(i) * 0.5f - 3.0f;
  const std::string path = dir.file("order.nrrd");
  write_volume(v, path, VolumeWriteOptions{false, VoxelType::float32});
  const std::string bytes = endo::read_file(path);
  ASSERT_GE(bytes.size(), 96u);
  EXPECT_EQ(bytes.substr(bytes.size() - 96), le_bytes(v.voxels));
  const Volume back = read_volume(path);
  EXPECT_EQ(back.at(3, 2, 1), 24 * 0.5f - 0.5f - 3.0f);
  EXPECT_EQ(back.at(1, 2, 0), v.voxels[1 + 4 * 2]);
}

TEST(VolumeIo, MaskRoundTripAndThreshold) {
  TempDir dir;
  Mask m;
  m.geometry = rotated_geometry();
  m.voxels.resize(m.geometry.voxel_count());
  for (std::size_t i = 0; i < m.voxels.size(); ++i) m.voxels[i] = static_cast<std::uint8_t>((i * 7) % 3 == 0);
  for (const std::string ext : {".nrrd", ".nhdr", ".mha", ".mhd"}) {
    for (bool compress : {false, true}) {
      const std::string path = dir.file(std::string("mask") + (compress ? "z" : "r") + ext);
      write_mask(m, path, compress);
      const Mask back = read_mask(path);
      EXPECT_EQ(back.voxels, m.voxels) << path;
      expect_geometry_near(back.geometry, m.geometry, 1e-12);
    }
  }
  // read_mask of an intensity volume: > 0 → 1, everything else (0, negatives, NaN) → 0.
  Volume v;
  v.geometry.size = {6, 1, 1};
  v.voxels = {-5.f, 0.f, 1e-30f, 700.f, std::numeric_limits<float>::quiet_NaN(), -0.0f};
  write_volume(v, dir.file("ct.nrrd"));
  const Mask t = read_mask(dir.file("ct.nrrd"));
  EXPECT_EQ(t.voxels, (std::vector<std::uint8_t>{0, 0, 1, 1, 0, 0}));
}

TEST(VolumeIo, IntegerWriteRoundsAndRejectsOutOfRange) {
  TempDir dir;
  Volume v;
  v.geometry.size = {4, 1, 1};
  v.voxels = {2.5f, -2.5f, 0.49f, -1023.6f};
  write_volume(v, dir.file("r.nrrd"), VolumeWriteOptions{true, VoxelType::int16});
  EXPECT_EQ(read_volume(dir.file("r.nrrd")).voxels, (std::vector<float>{3.f, -3.f, 0.f, -1024.f}));

  v.voxels = {0.f, 40000.f, 0.f, 0.f};
  expect_input_error([&] { write_volume(v, dir.file("big.nrrd"), VolumeWriteOptions{true, VoxelType::int16}); },
                     {"big.nrrd", "voxel (1,0,0)", "40000"});
  v.voxels = {0.f, 0.f, std::numeric_limits<float>::quiet_NaN(), 0.f};
  expect_input_error([&] { write_volume(v, dir.file("nan.mha"), VolumeWriteOptions{false, VoxelType::uint8}); },
                     {"nan.mha", "voxel (2,0,0)"});
  v.voxels = {0.f, -1.f, 0.f, 0.f};
  expect_input_error([&] { write_volume(v, dir.file("neg.mhd"), VolumeWriteOptions{false, VoxelType::uint16}); },
                     {"neg.mhd", "voxel (1,0,0)"});
  // Nothing written for the failed ones.
  EXPECT_EQ(dir.listing(), (std::vector<std::string>{"r.nrrd"}));
}

TEST(VolumeIo, WriterRejectsInvalidGeometry) {
  TempDir dir;
  Volume v;
  v.geometry.size = {2, 2, 2};
  v.voxels.assign(7, 0.f);
  expect_input_error([&] { write_volume(v, dir.file("a.nrrd")); }, {"a.nrrd", "7 voxel values", "8"});
  v.voxels.assign(8, 0.f);
  v.geometry.spacing[1] = 0.0;
  expect_input_error([&] { write_volume(v, dir.file("a.nrrd")); }, {"a.nrrd", "spacing"});
  v.geometry.spacing[1] = 1e-3;
  v.geometry.direction.col(2) = v.geometry.direction.col(0);
  expect_input_error([&] { write_volume(v, dir.file("a.nrrd")); }, {"a.nrrd", "direction"});
  v.geometry.direction.setIdentity();
  expect_input_error([&] { write_volume(v, dir.file("a.vtk")); }, {"a.vtk", "extension"});
  EXPECT_TRUE(dir.listing().empty());
}

// ---------------------------------------------------------------- geometry known answers

TEST(VolumeIo, NrrdRotatedVoxelPhysicalPositionMatchesHandComputation) {
  TempDir dir;
  const std::string path = dir.file("rot.nrrd");
  put(path, hand_nrrd_header("left-posterior-superior", "raw") + le_bytes(index_times_ten()));
  const Volume v = read_volume(path);
  EXPECT_EQ(v.geometry.size, (std::array<int, 3>{3, 5, 2}));
  EXPECT_NEAR(v.geometry.spacing[0], 0.002, 1e-15);
  EXPECT_NEAR(v.geometry.spacing[1], 0.0005, 1e-15);
  EXPECT_NEAR(v.geometry.spacing[2], 0.003, 1e-15);
  const Eigen::Vector3d p = v.geometry.index_to_physical(Eigen::Vector3d(2, 4, 1));
  EXPECT_LE((p - kVoxel241Mm * 1e-3).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_EQ(v.at(2, 4, 1), 290.f);  // linear index 2 + 3·(4 + 5·1) = 29
  EXPECT_EQ(v.at(1, 0, 0), 10.f);
  EXPECT_EQ(v.at(0, 1, 0), 30.f);
  EXPECT_EQ(v.at(0, 0, 1), 150.f);
}

TEST(VolumeIo, NrrdRasHeaderIsConvertedToLps) {
  TempDir dir;
  for (const std::string space : {"right-anterior-superior", "RAS"}) {
    const std::string path = dir.file("ras.nrrd");
    put(path, hand_nrrd_header(space, "raw") + le_bytes(index_times_ten()));
    const Volume v = read_volume(path);
    // LPS = (-x, -y, z) of RAS for the origin and every direction.
    EXPECT_LE((v.geometry.origin - Eigen::Vector3d(-0.010, 0.020, 0.030)).cwiseAbs().maxCoeff(), 1e-15);
    Eigen::Matrix3d expected;
    expected << -0.6, 0.8, 0, -0.8, -0.6, 0, 0, 0, 1;
    EXPECT_LE((v.geometry.direction - expected).cwiseAbs().maxCoeff(), 1e-15);
    const Eigen::Vector3d p = v.geometry.index_to_physical(Eigen::Vector3d(2, 4, 1));
    EXPECT_LE((p - Eigen::Vector3d(-10.8, 15.6, 33.0) * 1e-3).cwiseAbs().maxCoeff(), 1e-15);
  }
}

TEST(VolumeIo, MetaImageTransformMatrixFollowsItkRowPerAxis) {
  // ITK writes row r of TransformMatrix = direction of image axis r.
  TempDir dir;
  std::vector<std::int16_t> vals(30);
  for (std::size_t i = 0; i < vals.size(); ++i) vals[i] = static_cast<std::int16_t>(-static_cast<int>(i) * 1000);
  const std::string header =
      "ObjectType = Image\n"
      "NDims = 3\n"
      "BinaryData = True\n"
      "BinaryDataByteOrderMSB = True\n"
      "CompressedData = False\n"
      "TransformMatrix = 0.6 0.8 0 -0.8 0.6 0 0 0 1\n"
      "Offset = 10 -20 30\n"
      "CenterOfRotation = 0 0 0\n"
      "AnatomicalOrientation = RAI\n"
      "ElementSpacing = 2 0.5 3\n"
      "DimSize = 3 5 2\n"
      "ElementType = MET_SHORT\n"
      "ElementDataFile = LOCAL\n";
  put(dir.file("rot.mha"), header + le_bytes(vals, /*big_endian=*/true));
  const Volume v = read_volume(dir.file("rot.mha"));
  const Eigen::Vector3d p = v.geometry.index_to_physical(Eigen::Vector3d(2, 4, 1));
  EXPECT_LE((p - kVoxel241Mm * 1e-3).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_EQ(v.at(2, 4, 1), -29000.f);  // big-endian int16 swapped correctly
  EXPECT_EQ(v.at(1, 0, 0), -1000.f);

  // Detached .mhd + .raw in the header's folder, with the Position/Orientation synonyms.
  std::string detached = header;
  detached.replace(detached.find("ElementDataFile = LOCAL"), 23, "ElementDataFile = rot_data.raw");
  detached.replace(detached.find("TransformMatrix"), 15, "Orientation");
  detached.replace(detached.find("Offset"), 6, "Position");
  put(dir.file("rot.mhd"), detached);
  put(dir.file("rot_data.raw"), le_bytes(vals, true));
  const Volume w = read_volume(dir.file("rot.mhd"));
  EXPECT_EQ(w.voxels, v.voxels);
  expect_geometry_near(w.geometry, v.geometry, 0.0);

  // And our writer emits the same convention.
  write_volume(v, dir.file("out.mha"), VolumeWriteOptions{false, VoxelType::int16});
  const std::string out = endo::read_file(dir.file("out.mha"));
  const auto line_start = out.find("TransformMatrix = ");
  ASSERT_NE(line_start, std::string::npos);
  std::istringstream row(out.substr(line_start + 18, out.find('\n', line_start) - line_start - 18));
  std::vector<double> tm(9);
  for (double& x : tm) row >> x;
  const std::vector<double> expected = {0.6, 0.8, 0, -0.8, 0.6, 0, 0, 0, 1};
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(tm[static_cast<std::size_t>(i)], expected[static_cast<std::size_t>(i)], 1e-15);
}

TEST(VolumeIo, WrittenAnatomicalOrientationIsItkStyle) {
  TempDir dir;
  Volume v;
  v.geometry.size = {1, 1, 1};
  v.voxels = {1.f};
  write_volume(v, dir.file("id.mha"));
  EXPECT_NE(endo::read_file(dir.file("id.mha")).find("AnatomicalOrientation = RAI\n"), std::string::npos);
  // Axial slices stored RAS-like (i → R, j → A): from L, from P.
  v.geometry.direction = Eigen::Vector3d(-1, -1, 1).asDiagonal();
  write_volume(v, dir.file("ras.mha"));
  EXPECT_NE(endo::read_file(dir.file("ras.mha")).find("AnatomicalOrientation = LPI\n"), std::string::npos);
}

// ---------------------------------------------------------------- headers from other tools

TEST(VolumeIo, ReadsSlicerStyleNrrdHeader) {
  // As 3D Slicer writes a labelmap/segmentation volume: key:=value metadata,
  // comments, space units, gzip.
  TempDir dir;
  std::vector<std::uint8_t> labels(3 * 5 * 2, 0);
  labels[29] = 1;
  labels[4] = 1;
  const std::string header =
      "NRRD0004\n"
      "# Complete NRRD file format specification at:\n"
      "# http://teem.sourceforge.net/nrrd/format.html\n"
      "type: unsigned char\n"
      "dimension: 3\n"
      "space: left-posterior-superior\n"
      "sizes: 3 5 2\n"
      "space directions: (1.2,1.6,0) (-0.40000000000000002,0.29999999999999999,0) (0,0,3)\n"
      "kinds: domain domain domain\n"
      "encoding: gzip\n"
      "space origin: (10,-20,30)\n"
      "space units: \"mm\" \"mm\" \"mm\"\n"
      "measurement frame: (1,0,0) (0,1,0) (0,0,1)\n"
      "Segment0_Color:=0.501961 0.682353 0.501961\n"
      "Segment0_ID:=Segment_1\n"
      "Segment0_Name:=carotid\n"
      "Segmentation_MasterRepresentation:=Binary labelmap\n"
      "\n";
  put(dir.file("Segmentation.seg.nrrd"), header + gzip(le_bytes(labels)));
  const Mask m = read_mask(dir.file("Segmentation.seg.nrrd"));
  EXPECT_EQ(m.voxels, labels);
  EXPECT_LE((m.geometry.index_to_physical(Eigen::Vector3d(2, 4, 1)) - kVoxel241Mm * 1e-3).cwiseAbs().maxCoeff(), 1e-15);
}

TEST(VolumeIo, ReadsItkStyleNrrdHeaderDetachedAndCrLf) {
  TempDir dir;
  const std::string header =
      "NRRD0005\r\n"
      "# Complete NRRD file format specification at:\r\n"
      "# http://teem.sourceforge.net/nrrd/format.html\r\n"
      "type: ushort\r\n"
      "dimension: 3\r\n"
      "space: left-posterior-superior\r\n"
      "sizes: 3 5 2\r\n"
      "space directions: (1.2,1.6,0) (-0.4,0.3,0) (0,0,3)\r\n"
      "kinds: domain domain domain\r\n"
      "endian: little\r\n"
      "encoding: gz\r\n"
      "space origin: (10,-20,30)\r\n"
      "data file: sub/ct.raw.gz\r\n";
  fs::create_directories(dir.path() / "sub");
  put(dir.file("ct.nhdr"), header);
  put(dir.file("sub/ct.raw.gz"), gzip(le_bytes(index_times_ten())));
  const Volume v = read_volume(dir.file("ct.nhdr"));
  EXPECT_EQ(v.at(2, 4, 1), 290.f);
  EXPECT_LE((v.geometry.index_to_physical(Eigen::Vector3d(2, 4, 1)) - kVoxel241Mm * 1e-3).cwiseAbs().maxCoeff(), 1e-15);
}

TEST(VolumeIo, EveryNrrdTypeSpellingReadsTheSameValues) {
  TempDir dir;
  struct Spelling {
    std::string name;
    int bytes;
    bool is_signed;
    bool is_float;
  };
  const std::vector<Spelling> spellings = {
      {"uchar", 1, false, false},          {"unsigned char", 1, false, false}, {"uint8", 1, false, false},
      {"uint8_t", 1, false, false},        {"signed char", 1, true, false},    {"int8", 1, true, false},
      {"int8_t", 1, true, false},          {"short", 2, true, false},          {"short int", 2, true, false},
      {"signed short", 2, true, false},    {"signed short int", 2, true, false}, {"int16", 2, true, false},
      {"int16_t", 2, true, false},         {"ushort", 2, false, false},        {"unsigned short", 2, false, false},
      {"unsigned short int", 2, false, false}, {"uint16", 2, false, false},    {"uint16_t", 2, false, false},
      {"int", 4, true, false},             {"signed int", 4, true, false},     {"int32", 4, true, false},
      {"int32_t", 4, true, false},         {"uint", 4, false, false},          {"unsigned int", 4, false, false},
      {"uint32", 4, false, false},         {"uint32_t", 4, false, false},      {"longlong", 8, true, false},
      {"long long", 8, true, false},       {"int64", 8, true, false},          {"unsigned long long", 8, false, false},
      {"uint64", 8, false, false},         {"float", 4, true, true},           {"double", 8, true, true},
  };
  for (const auto& s : spellings) {
    // Values 0..29 (and -1 for signed types at index 0), little and big endian.
    for (bool big : {false, true}) {
      std::string data;
      for (int i = 0; i < 30; ++i) {
        const int value = (s.is_signed && i == 0) ? -1 : i;
        unsigned char b[8] = {};
        if (s.is_float && s.bytes == 4) {
          const float f = static_cast<float>(value);
          std::memcpy(b, &f, 4);
        } else if (s.is_float) {
          const double d = value;
          std::memcpy(b, &d, 8);
        } else {
          const long long ll = value;
          std::memcpy(b, &ll, 8);  // little-endian machine: low bytes first
        }
        if (big) std::reverse(b, b + s.bytes);
        data.append(reinterpret_cast<const char*>(b), static_cast<std::size_t>(s.bytes));
      }
      const std::string path = dir.file("t.nrrd");
      put(path, hand_nrrd_header("LPS", "raw", s.name, big ? "big" : "little") + data);
      const Volume v = read_volume(path);
      ASSERT_EQ(v.voxels.size(), 30u) << s.name;
      EXPECT_EQ(v.voxels[0], s.is_signed ? -1.f : 0.f) << s.name;
      EXPECT_EQ(v.voxels[29], 29.f) << s.name << (big ? " big" : " little");
    }
  }
}

TEST(VolumeIo, TextEncodingsAndSkips) {
  TempDir dir;
  // NRRD text encoding.
  std::string text;
  for (int i = 0; i < 30; ++i) text += std::to_string(10 * i) + ((i % 3 == 2) ? "\n" : " ");
  put(dir.file("t.nrrd"), hand_nrrd_header("LPS", "ascii") + text);
  EXPECT_EQ(read_volume(dir.file("t.nrrd")).at(2, 4, 1), 290.f);
  // MetaImage BinaryData = False.
  put(dir.file("t.mha"),
      "NDims = 3\nDimSize = 3 5 2\nBinaryData = False\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n" + text);
  EXPECT_EQ(read_volume(dir.file("t.mha")).at(2, 4, 1), 290.f);
  // byte skip -1: the data is the last bytes of a detached file with a leading junk header.
  put(dir.file("skip.nhdr"), "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 3 5 2\nendian: little\nencoding: raw\n"
                             "byte skip: -1\ndata file: skip.dat\n");
  put(dir.file("skip.dat"), std::string(17, 'x') + le_bytes(index_times_ten()));
  EXPECT_EQ(read_volume(dir.file("skip.nhdr")).at(2, 4, 1), 290.f);
  // Positive byte skip and line skip.
  put(dir.file("skip2.nhdr"), "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 3 5 2\nendian: little\nencoding: raw\n"
                              "line skip: 2\nbyte skip: 3\ndata file: skip2.dat\n");
  put(dir.file("skip2.dat"), "line one\nline two\nabc" + le_bytes(index_times_ten()));
  EXPECT_EQ(read_volume(dir.file("skip2.nhdr")).at(2, 4, 1), 290.f);
  // MetaImage HeaderSize.
  put(dir.file("hs.mhd"), "NDims = 3\nDimSize = 3 5 2\nBinaryData = True\nHeaderSize = 5\nElementType = MET_USHORT\n"
                          "ElementDataFile = hs.raw\n");
  put(dir.file("hs.raw"), "12345" + le_bytes(index_times_ten()));
  EXPECT_EQ(read_volume(dir.file("hs.mhd")).at(2, 4, 1), 290.f);
  // Spacings without space directions; no space: axis-aligned LPS.
  put(dir.file("sp.nrrd"), "NRRD0001\ntype: uint8\ndimension: 3\nsizes: 3 5 2\nspacings: 0.5 0.25 2\nencoding: raw\n\n" +
                               std::string(30, '\x07'));
  const Volume sp = read_volume(dir.file("sp.nrrd"));
  EXPECT_EQ(sp.geometry.spacing, Eigen::Vector3d(0.0005, 0.00025, 0.002));
  EXPECT_EQ(sp.geometry.direction, Eigen::Matrix3d::Identity());
  EXPECT_EQ(sp.at(2, 4, 1), 7.f);
  // Concatenated gzip members.
  const std::string raw = le_bytes(index_times_ten());
  put(dir.file("multi.nrrd"), hand_nrrd_header("LPS", "gzip") + gzip(raw.substr(0, 21)) + gzip(raw.substr(21)));
  EXPECT_EQ(read_volume(dir.file("multi.nrrd")).at(2, 4, 1), 290.f);
  // MetaImage zlib stream with CompressedDataSize (as ITK writes it).
  const std::string z = gzip(raw, false);
  put(dir.file("z.mha"), "ObjectType = Image\nNDims = 3\nDimSize = 3 5 2\nBinaryData = True\nCompressedData = True\n"
                         "CompressedDataSize = " + std::to_string(z.size()) +
                             "\nElementType = MET_USHORT\nElementDataFile = LOCAL\n" + z);
  EXPECT_EQ(read_volume(dir.file("z.mha")).at(2, 4, 1), 290.f);
}

// ---------------------------------------------------------------- bad inputs

struct BadCase {
  std::string file;
  std::string content;
  std::vector<std::string> needles;  // besides the file name
};

TEST(VolumeIo, EveryBadInputIsAnInputErrorNamingFileAndField) {
  TempDir dir;
  const std::string raw = le_bytes(index_times_ten());  // 60 bytes for 3×5×2 ushort
  const std::string good = hand_nrrd_header("LPS", "raw");
  const auto with = [&](const std::string& from, const std::string& to) {
    std::string h = good;
    const auto p = h.find(from);
    EXPECT_NE(p, std::string::npos) << from;
    h.replace(p, from.size(), to);
    return h;
  };
  const std::string mha_head =
      "ObjectType = Image\nNDims = 3\nDimSize = 3 5 2\nElementSpacing = 1 1 1\nBinaryData = True\n"
      "ElementType = MET_USHORT\n";
  const std::vector<BadCase> cases = {
      {"truncated.nrrd", good + raw.substr(0, 50), {"truncated", "data", "50 bytes", "60 bytes"}},
      {"toolong.nrrd", good + raw + "xx", {"do not match", "data", "62 bytes"}},
      {"bzip2.nrrd", with("encoding: raw", "encoding: bzip2") + raw, {"field 'encoding'", "bzip2"}},
      {"hex.nrrd", with("encoding: raw", "encoding: hex") + raw, {"field 'encoding'", "hex"}},
      {"nosizes.nrrd", with("sizes: 3 5 2\n", "") + raw, {"field 'sizes'", "missing"}},
      {"notype.nrrd", with("type: ushort\n", "") + raw, {"field 'type'", "missing"}},
      {"noendian.nrrd", with("endian: little\n", "") + raw, {"field 'endian'", "missing"}},
      {"noencoding.nrrd", with("encoding: raw\n", "") + raw, {"field 'encoding'", "missing"}},
      {"badtype.nrrd", with("type: ushort", "type: block") + raw, {"field 'type'", "block"}},
      {"nonnum_sizes.nrrd", with("sizes: 3 5 2", "sizes: 3 five 2") + raw, {"field 'sizes'", "five"}},
      {"nonnum_dir.nrrd", with("(1.2,1.6,0)", "(1.2,abc,0)") + raw, {"field 'space directions'", "abc"}},
      {"nonnum_origin.nrrd", with("(10,-20,30)", "(10,-20,x)") + raw, {"field 'space origin'", "'x'"}},
      {"zero_size.nrrd", with("sizes: 3 5 2", "sizes: 0 5 2") + raw, {"field 'sizes'", "size 0"}},
      {"neg_size.nrrd", with("sizes: 3 5 2", "sizes: 3 -5 2") + raw, {"field 'sizes'", "size -5"}},
      {"dim4.nrrd", with("dimension: 3", "dimension: 4") + raw, {"field 'dimension'", "dimension 4"}},
      {"dim2.nrrd", with("dimension: 3", "dimension: 2") + raw, {"field 'dimension'", "dimension 2"}},
      {"none_dir.nrrd", with("(1.2,1.6,0)", "none") + raw, {"field 'space directions'", "none"}},
      {"zero_dir.nrrd", with("(0,0,3)", "(0,0,0)") + raw, {"field 'space directions'", "zero-length"}},
      {"nan_dir.nrrd", with("(0,0,3)", "(0,nan,3)") + raw, {"field 'space directions'", "non-finite"}},
      {"twod_dir.nrrd", with("(0,0,3)", "(0,3)") + raw, {"field 'space directions'", "2-component"}},
      {"nan_spacings.nrrd",
       "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 3 5 2\nspacings: 1 nan 1\nencoding: raw\n\n" + std::string(30, 'a'),
       {"field 'spacings'", "nan"}},
      {"zero_spacings.nrrd",
       "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 3 5 2\nspacings: 1 0 1\nencoding: raw\n\n" + std::string(30, 'a'),
       {"field 'spacings'", "spacing 0"}},
      {"neg_spacings.nrrd",
       "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 3 5 2\nspacings: 1 1 -2\nencoding: raw\n\n" + std::string(30, 'a'),
       {"field 'spacings'", "spacing -2"}},
      {"text_spacings.nrrd",
       "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 3 5 2\nspacings: 1 one 1\nencoding: raw\n\n" + std::string(30, 'a'),
       {"field 'spacings'", "one"}},
      {"space.nrrd", with("space: LPS", "space: scanner-xyz") + raw, {"field 'space'", "scanner-xyz"}},
      {"units.nrrd", with("kinds:", "space units: \"m\" \"m\" \"m\"\nkinds:") + raw, {"field 'space units'", "'m'"}},
      {"kinds.nrrd", with("kinds: domain domain domain", "kinds: list domain domain") + raw, {"field 'kinds'", "list"}},
      {"dup.nrrd", with("kinds:", "sizes: 3 5 2\nkinds:") + raw, {"field 'sizes'", "twice"}},
      {"magic.nrrd", "NRRD0009\n" + good.substr(9) + raw, {"magic", "NRRD0009"}},
      {"notnrrd.nrrd", "P5\n3 5\n255\n", {"magic"}},
      {"empty.nrrd", "", {"magic"}},
      {"badline.nrrd", with("kinds:", "this line has no colon\nkinds:") + raw, {":8", "this line has no colon"}},
      {"noblank.nrrd", good.substr(0, good.size() - 1), {"truncated", "data", "0 bytes"}},
      {"text_short.nrrd", with("encoding: raw", "encoding: text") + "1 2 3", {"data", "truncated", "3 samples"}},
      {"text_bad.nrrd", with("encoding: raw", "encoding: text") + "1 2 three", {"data", "non-numeric", "three"}},
      {"skip_gz.nrrd", with("encoding: raw", "encoding: gzip\nbyte skip: -1") + gzip(raw), {"field 'byte skip'"}},
      {"missing_data.nhdr", with("encoding: raw\n", "encoding: raw\ndata file: nowhere.raw\n"),
       {"field 'data file'", "nowhere.raw", "not found"}},
      {"no_data_field.nhdr", good, {"field 'data file'", "missing"}},
      {"list.nhdr", with("encoding: raw\n", "encoding: raw\ndata file: LIST\n"), {"field 'data file'", "LIST"}},
      // MetaImage.
      {"truncated.mha", mha_head + "ElementDataFile = LOCAL\n" + raw.substr(0, 59), {"truncated", "data", "59 bytes"}},
      {"toolong.mha", mha_head + "ElementDataFile = LOCAL\n" + raw + "1", {"do not match", "data"}},
      {"nodims.mha", "NDims = 3\nElementType = MET_USHORT\nElementDataFile = LOCAL\n" + raw, {"field 'DimSize'", "missing"}},
      {"notype.mha", "NDims = 3\nDimSize = 3 5 2\nElementDataFile = LOCAL\n" + raw, {"field 'ElementType'", "missing"}},
      {"nondims.mha", "DimSize = 3 5 2\nElementType = MET_USHORT\nElementDataFile = LOCAL\n" + raw, {"field 'NDims'", "missing"}},
      {"nodata.mha", mha_head, {"field 'ElementDataFile'", "missing"}},
      {"ndims4.mha", "NDims = 4\nDimSize = 3 5 2 1\nElementType = MET_USHORT\nElementDataFile = LOCAL\n" + raw,
       {"field 'NDims'", "NDims 4"}},
      {"badtype.mha", "NDims = 3\nDimSize = 3 5 2\nElementType = MET_STRING\nElementDataFile = LOCAL\n" + raw,
       {"field 'ElementType'", "MET_STRING"}},
      {"zerodim.mha", "NDims = 3\nDimSize = 3 0 2\nElementType = MET_USHORT\nElementDataFile = LOCAL\n" + raw,
       {"field 'DimSize'", "size 0"}},
      {"nanspacing.mha",
       "NDims = 3\nDimSize = 3 5 2\nElementSpacing = 1 1 nan\nElementType = MET_USHORT\nElementDataFile = LOCAL\n" + raw,
       {"field 'ElementSpacing'", "nan"}},
      {"negspacing.mha",
       "NDims = 3\nDimSize = 3 5 2\nElementSpacing = -1 1 1\nElementType = MET_USHORT\nElementDataFile = LOCAL\n" + raw,
       {"field 'ElementSpacing'", "spacing -1"}},
      {"textspacing.mha",
       "NDims = 3\nDimSize = 3 5 2\nElementSpacing = 1 b 1\nElementType = MET_USHORT\nElementDataFile = LOCAL\n" + raw,
       {"field 'ElementSpacing'", "'b'"}},
      {"badmatrix.mha",
       "NDims = 3\nDimSize = 3 5 2\nTransformMatrix = 2 0 0 0 1 0 0 0 1\nElementType = MET_USHORT\nElementDataFile = LOCAL\n" + raw,
       {"field 'TransformMatrix'", "length 2"}},
      {"shortmatrix.mha",
       "NDims = 3\nDimSize = 3 5 2\nTransformMatrix = 1 0 0 0 1 0\nElementType = MET_USHORT\nElementDataFile = LOCAL\n" + raw,
       {"field 'TransformMatrix'", "6 values"}},
      {"orient.mha", mha_head + "AnatomicalOrientation = RRI\nElementDataFile = LOCAL\n" + raw,
       {"field 'AnatomicalOrientation'", "RRI"}},
      {"units.mha", mha_head + "DistanceUnits = um\nElementDataFile = LOCAL\n" + raw, {"field 'DistanceUnits'", "um"}},
      {"channels.mha", mha_head + "ElementNumberOfChannels = 3\nElementDataFile = LOCAL\n" + raw,
       {"field 'ElementNumberOfChannels'"}},
      {"objtype.mha", "ObjectType = Tube\n" + mha_head.substr(19) + "ElementDataFile = LOCAL\n" + raw,
       {"field 'ObjectType'", "Tube"}},
      {"boolean.mha", mha_head + "BinaryDataByteOrderMSB = maybe\nElementDataFile = LOCAL\n" + raw,
       {"field 'BinaryDataByteOrderMSB'", "maybe"}},
      {"zsize.mha", mha_head + "CompressedData = True\nCompressedDataSize = 999\nElementDataFile = LOCAL\n" + gzip(raw, false),
       {"truncated", "CompressedDataSize = 999"}},
      {"badline.mha", mha_head + "no equals sign here\nElementDataFile = LOCAL\n" + raw, {":7", "no equals sign here"}},
      {"missing.mhd", mha_head + "ElementDataFile = missing_file.raw\n", {"field 'ElementDataFile'", "missing_file.raw", "not found"}},
      {"pattern.mhd", mha_head + "ElementDataFile = slice%03d.raw 1 2 1\n", {"field 'ElementDataFile'", "multi-file"}},
      {"unknown.vol", good + raw, {"extension", ".vol"}},
  };
  int checked = 0;
  for (const auto& c : cases) {
    const std::string path = dir.file(c.file);
    put(path, c.content);
    std::vector<std::string> needles = c.needles;
    needles.push_back(c.file);
    SCOPED_TRACE(c.file);
    expect_input_error([&] { (void)read_volume(path); }, needles);
    expect_input_error([&] { (void)read_mask(path); }, needles);
    ++checked;
  }
  EXPECT_EQ(checked, static_cast<int>(cases.size()));
  EXPECT_GE(checked, 60);
  expect_input_error([&] { (void)read_volume(dir.file("does_not_exist.nrrd")); }, {"does_not_exist.nrrd", "not found"});
}

TEST(VolumeIo, CompressedDataErrors) {
  TempDir dir;
  const std::string raw = le_bytes(index_times_ten());
  const std::string head = hand_nrrd_header("LPS", "gzip");
  const std::string z = gzip(raw);
  // Corrupt: flip bits inside the deflate stream.
  std::string bad = z;
  for (std::size_t i = 12; i < bad.size() - 10; i += 3) bad[i] = static_cast<char>(bad[i] ^ 0x5a);
  put(dir.file("corrupt.nrrd"), head + bad);
  expect_input_error([&] { (void)read_volume(dir.file("corrupt.nrrd")); }, {"corrupt.nrrd", "data"});
  // Corrupt the CRC only: zlib reports the bad check.
  std::string crc = z;
  crc[crc.size() - 6] = static_cast<char>(crc[crc.size() - 6] ^ 0xff);
  put(dir.file("crc.nrrd"), head + crc);
  expect_input_error([&] { (void)read_volume(dir.file("crc.nrrd")); }, {"crc.nrrd", "data", "corrupt"});
  // Truncated compressed stream.
  put(dir.file("cut.nrrd"), head + z.substr(0, z.size() / 2));
  expect_input_error([&] { (void)read_volume(dir.file("cut.nrrd")); }, {"cut.nrrd", "data", "truncated"});
  // Header sizes larger / smaller than the compressed data holds.
  std::string larger = head;
  larger.replace(larger.find("sizes: 3 5 2"), 12, "sizes: 3 5 3");
  put(dir.file("larger.nrrd"), larger + z);
  expect_input_error([&] { (void)read_volume(dir.file("larger.nrrd")); }, {"larger.nrrd", "data", "60 bytes", "90 bytes"});
  std::string smaller = head;
  smaller.replace(smaller.find("sizes: 3 5 2"), 12, "sizes: 3 5 1");
  put(dir.file("smaller.nrrd"), smaller + z);
  expect_input_error([&] { (void)read_volume(dir.file("smaller.nrrd")); }, {"smaller.nrrd", "data", "more than the 30 bytes"});
  // Not compressed at all.
  put(dir.file("plain.nrrd"), head + raw);
  expect_input_error([&] { (void)read_volume(dir.file("plain.nrrd")); }, {"plain.nrrd", "data", "corrupt"});
}

TEST(VolumeIo, RandomCorruptionsNeverCrash) {
  // Invariant over many random cases: a damaged file either reads (when the
  // damage missed everything that matters) or throws InputError; nothing else.
  TempDir dir;
  Volume v;
  v.geometry = rotated_geometry();
  v.voxels = values_for(VoxelType::int16, v.geometry.voxel_count());
  std::vector<std::string> originals;
  for (const std::string ext : {".nrrd", ".mha"}) {
    for (bool compress : {false, true}) {
      const std::string p = dir.file(std::string("orig") + (compress ? "z" : "r") + ext);
      write_volume(v, p, VolumeWriteOptions{compress, VoxelType::int16});
      originals.push_back(p);
    }
  }
  std::mt19937 rng(7);
  int errors = 0;
  int reads = 0;
  for (const auto& orig : originals) {
    const std::string bytes = endo::read_file(orig);
    const std::string ext = fs::path(orig).extension().string();
    for (int trial = 0; trial < 150; ++trial) {
      std::string damaged = bytes;
      if (trial % 2 == 0) {
        damaged.resize(rng() % bytes.size());  // truncation anywhere, header included
      } else {
        const int flips = 1 + static_cast<int>(rng() % 4);
        for (int f = 0; f < flips; ++f) damaged[rng() % damaged.size()] = static_cast<char>(rng() % 256);
      }
      const std::string p = dir.file("damaged" + ext);
      put(p, damaged);
      try {
        const Volume back = read_volume(p);
        EXPECT_EQ(back.voxels.size(), back.geometry.voxel_count());
        ++reads;
      } catch (const InputError& e) {
        EXPECT_NE(std::string(e.what()).find("damaged" + ext), std::string::npos) << e.what();
        ++errors;
      }
    }
  }
  EXPECT_EQ(errors + reads, 4 * 150);
  EXPECT_GE(errors, 300);  // every truncation at least
}

// ---------------------------------------------------------------- atomic files

TEST(FileUtil, AtomicWriteReplacesAndLeavesNoTempFile) {
  TempDir dir;
  const std::string p = dir.file("out.bin");
  endo::write_file_atomic(p, "first");
  endo::write_file_atomic(p, std::string("second\0with nul", 15));
  EXPECT_EQ(endo::read_file(p), std::string("second\0with nul", 15));
  EXPECT_EQ(dir.listing(), (std::vector<std::string>{"out.bin"}));
  endo::write_file_atomic(p, "");
  EXPECT_EQ(endo::read_file(p), "");
}

TEST(FileUtil, FailedWritesThrowAndLeaveNothing) {
  TempDir dir;
  expect_input_error([&] { endo::write_file_atomic(dir.file("no/such/dir/x.nrrd"), "abc"); }, {"no/such/dir/x.nrrd"});
  fs::create_directories(dir.path() / "adir");
  expect_input_error([&] { endo::write_file_atomic(dir.file("adir"), "abc"); }, {"adir", "directory"});
  EXPECT_EQ(dir.listing(), (std::vector<std::string>{"adir"}));

  // A write that fails midway (file size limit → EFBIG): the temp file is removed.
  const std::string p = dir.file("big.bin");
  endo::write_file_atomic(p, "old content");
  struct rlimit old_limit {};
  ASSERT_EQ(getrlimit(RLIMIT_FSIZE, &old_limit), 0);
  auto* old_handler = std::signal(SIGXFSZ, SIG_IGN);
  struct rlimit small = old_limit;
  small.rlim_cur = 4096;
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &small), 0);
  bool threw = false;
  std::string message;
  try {
    endo::write_file_atomic(p, std::string(100000, 'z'));
  } catch (const InputError& e) {
    threw = true;
    message = e.what();
  }
  setrlimit(RLIMIT_FSIZE, &old_limit);
  std::signal(SIGXFSZ, old_handler);
  EXPECT_TRUE(threw);
  EXPECT_NE(message.find("big.bin"), std::string::npos) << message;
  EXPECT_EQ(endo::read_file(p), "old content");  // the old file is untouched
  EXPECT_EQ(dir.listing(), (std::vector<std::string>{"adir", "big.bin"}));
}

TEST(FileUtil, DetachedWriteFailureRemovesItsDataFile) {
  // The .nhdr header cannot be written (the path is a directory) after the
  // data file was: the data file is removed again.
  TempDir dir;
  fs::create_directories(dir.path() / "vol.nhdr");
  Volume v;
  v.geometry.size = {2, 2, 2};
  v.voxels.assign(8, 1.f);
  expect_input_error([&] { write_volume(v, dir.file("vol.nhdr"), VolumeWriteOptions{false, VoxelType::float32}); },
                     {"vol.nhdr", "directory"});
  EXPECT_EQ(dir.listing(), (std::vector<std::string>{"vol.nhdr"}));
  expect_input_error([&] { write_volume(v, dir.file("missing_dir/vol.mha")); }, {"missing_dir/vol.mha"});
}

TEST(FileUtil, ReadFileErrors) {
  TempDir dir;
  expect_input_error([&] { (void)endo::read_file(dir.file("nope.txt")); }, {"nope.txt", "not found"});
  expect_input_error([&] { (void)endo::read_file(dir.path().string()); }, {"directory"});
}
