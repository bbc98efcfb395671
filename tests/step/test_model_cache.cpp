// The contact cache (engine/model_cache.h) on the step tests' small renal
// phantom (tests/step/step_fixtures.h, decimated to 3000 facets):
//   - every field of the stored structures survives a save/load bit for bit
//     (and their member counts and sizes are pinned, so a new field that the
//     cache would drop stops this test from compiling);
//   - a Model made from the cache steps bit-identically (state_digest after
//     every step, outputs) to one made by make_model, through wall contact;
//   - a corrupt, truncated, foreign or stale entry is reported with the file
//     and what was wrong, rebuilt and rewritten; an unwritable cache still
//     gives the Model;
//   - the key changes with every input the products depend on.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "engine/error.h"
#include "engine/file_util.h"
#include "engine/model_cache.h"
#include "tests/step/step_fixtures.h"

namespace endo {
namespace {

namespace fs = std::filesystem;
using step_testing::renal_anatomy;

// The structures the cache stores, pinned (see model_cache.cpp): a new member
// must be added to the cache, to the comparisons below and to these counts.
static_assert(detail::aggregate_member_count<contact::CondensedWall>() == 8);
static_assert(detail::aggregate_member_count<contact::SpaceBoxes>() == 8);
static_assert(detail::aggregate_member_count<contact::SpaceBoxNode>() == 4);
static_assert(detail::aggregate_member_count<contact::Obb>() == 3);
static_assert(detail::aggregate_member_count<ContactBake>() == 3);
static_assert(sizeof(contact::CondensedWall) == 176);
static_assert(sizeof(contact::SpaceBoxes) == 144);
static_assert(sizeof(contact::SpaceBoxNode) == 136);

class TempDir {
 public:
  explicit TempDir(const std::string& tag)
      : path_(fs::temp_directory_path() / ("endo_model_cache_" + tag + "_" + std::to_string(::getpid()))) {
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  std::string str() const { return path_.string(); }

 private:
  fs::path path_;
};

template <class T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}
template <class T>
bool same_bits(const T& a, const T& b) {
  return std::memcmp(&a, &b, sizeof(T)) == 0;
}

// Every member of ContactBake, bit for bit.
void expect_identical(const ContactBake& a, const ContactBake& b) {
  EXPECT_TRUE(same_bytes(a.facet_branch, b.facet_branch));
  const contact::SpaceBoxes &x = a.boxes, &y = b.boxes;
  ASSERT_EQ(x.nodes.size(), y.nodes.size());
  for (std::size_t i = 0; i < x.nodes.size(); ++i) {
    const contact::SpaceBoxNode &p = x.nodes[i], &q = y.nodes[i];
    ASSERT_TRUE(same_bits(p.box.center, q.box.center)) << i;
    ASSERT_TRUE(same_bits(p.box.axes, q.box.axes)) << i;
    ASSERT_TRUE(same_bits(p.box.half_extents, q.box.half_extents)) << i;
    ASSERT_EQ(p.child, q.child) << i;
    ASSERT_EQ(p.first, q.first) << i;
    ASSERT_EQ(p.count, q.count) << i;
  }
  EXPECT_EQ(x.branch_labels, y.branch_labels);
  EXPECT_EQ(x.branch_roots, y.branch_roots);
  EXPECT_EQ(x.facet_order, y.facet_order);
  EXPECT_EQ(x.leaf_size, y.leaf_size);
  EXPECT_TRUE(same_bits(x.scale, y.scale));
  EXPECT_EQ(x.max_depth, y.max_depth);
  EXPECT_TRUE(same_bytes(x.facet_normals, y.facet_normals));
  const contact::CondensedWall &v = a.wall, &w = b.wall;
  EXPECT_EQ(v.lumen_vertex_count, w.lumen_vertex_count);
  EXPECT_TRUE(same_bytes(v.vertex_compliance, w.vertex_compliance));
  EXPECT_TRUE(same_bytes(v.edge_compliance, w.edge_compliance));
  EXPECT_TRUE(same_bytes(v.thickness, w.thickness));
  EXPECT_TRUE(same_bytes(v.vertex_position, w.vertex_position));
  EXPECT_TRUE(same_bytes(v.vertex_normal, w.vertex_normal));
  EXPECT_TRUE(same_bytes(v.vertex_normal_compliance, w.vertex_normal_compliance));
  EXPECT_TRUE(same_bytes(v.edge_normal_compliance, w.edge_normal_compliance));
}

const ContactBake& built_contact() {
  static const ContactBake c = bake_contact(*renal_anatomy(), ModelParams{}.box_leaf_size);
  return c;
}

ModelParams params() {
  ModelParams mp;
  mp.rod_nodes = 151;
  return mp;
}

// state_digest after every step of 2 s of scripted insertion with a rotation
// sweep (the script of test_step's determinism test: it reaches the wall).
struct Trace {
  std::vector<std::uint64_t> digests;
  std::vector<Output> outputs;
  int contacts = 0;
};
Trace run(const Model& m) {
  Trace r;
  State s = make_state(m);
  for (int i = 1; i <= 2000; ++i) {
    const double t = i * 1e-3;
    const Output o = step(m, s, Input{0.025 * t, 0.5 * std::sin(2.0 * 3.14159265358979 * t)});
    r.digests.push_back(state_digest(s));
    r.outputs.push_back(o);
    r.contacts += o.contact_count;
  }
  return r;
}

void expect_same_run(const Trace& a, const Trace& b) {
  ASSERT_EQ(a.digests.size(), b.digests.size());
  for (std::size_t i = 0; i < a.digests.size(); ++i) {
    ASSERT_EQ(a.digests[i], b.digests[i]) << "step " << i + 1;
    ASSERT_TRUE(same_bits(a.outputs[i].axial_force_N, b.outputs[i].axial_force_N)) << i;
    ASSERT_TRUE(same_bits(a.outputs[i].torque_Nm, b.outputs[i].torque_Nm)) << i;
    ASSERT_EQ(a.outputs[i].contact_count, b.outputs[i].contact_count) << i;
  }
}

std::string read_bytes(const std::string& path) { return read_file(path); }
void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

TEST(ModelCache, SaveAndLoadKeepEveryFieldBitForBit) {
  TempDir dir("roundtrip");
  const anatomy::AnatomyModel& a = *renal_anatomy();
  const ContactBake& c = built_contact();
  ASSERT_GT(c.wall.edge_compliance.size(), 1000u);
  ASSERT_GT(c.boxes.nodes.size(), 100u);
  const std::string key = contact_cache_key(a, 8);
  const std::string path = contact_cache_path(dir.str(), key);
  EXPECT_EQ(fs::path(path).parent_path().string(), dir.str());
  EXPECT_EQ(fs::path(path).filename().string().rfind("contact-", 0), 0u);
  save_contact_bake(c, key, path);
  const ContactBake loaded = load_contact_bake(path, key, a, 8);
  expect_identical(c, loaded);
  // Serialising the loaded products gives the same bytes as the file.
  EXPECT_EQ(serialise_contact_bake(loaded, key), read_bytes(path));
}

TEST(ModelCache, CacheLoadedModelStepsBitIdenticallyToTheBuiltModel) {
  TempDir dir("steps");
  const Model built = make_model(renal_anatomy(), step_testing::test_wire(), params());
  ModelCacheInfo cold, warm;
  const Model written = make_model_cached(renal_anatomy(), step_testing::test_wire(), params(), dir.str(), &cold);
  EXPECT_FALSE(cold.from_cache);
  EXPECT_EQ(cold.warning, "");
  ASSERT_TRUE(fs::exists(cold.path));
  const Model loaded = make_model_cached(renal_anatomy(), step_testing::test_wire(), params(), dir.str(), &warm);
  EXPECT_TRUE(warm.from_cache);
  EXPECT_EQ(warm.warning, "");
  EXPECT_EQ(warm.path, cold.path);
  bool has_load = false;
  for (const ModelPhase& p : warm.phases) {
    EXPECT_NE(p.name, "condense wall");  // nothing was condensed
    has_load = has_load || p.name == "contact cache load";
  }
  EXPECT_TRUE(has_load);
  EXPECT_TRUE(same_bits(built.coupling_stiffness, loaded.coupling_stiffness));
  const Trace a = run(built), b = run(loaded), c = run(written);
  EXPECT_GT(a.contacts, 0);  // the wall (condensed compliance) is part of what is compared
  expect_same_run(a, b);
  expect_same_run(a, c);
}

// Each damage to the entry: the message names the file and the fault, the
// products are rebuilt and the entry rewritten (the next start loads it).
TEST(ModelCache, DamagedEntryIsReportedRebuiltAndRewritten) {
  TempDir dir("damage");
  const auto anatomy = renal_anatomy();
  ModelCacheInfo first;
  const Model reference = make_model_cached(anatomy, step_testing::test_wire(), params(), dir.str(), &first);
  const std::string path = first.path;
  const std::string good = read_bytes(path);
  ASSERT_GT(good.size(), 100000u);
  const std::uint64_t reference_digest = state_digest(make_state(reference));

  struct Damage {
    const char* name;
    std::string bytes;
    const char* expected_text;
  };
  std::string flipped = good;
  flipped[good.size() / 2] = static_cast<char>(flipped[good.size() / 2] ^ 0x10);
  std::string magic = good;
  magic[0] = 'X';
  std::string version = good;
  version[8] = static_cast<char>(version[8] + 1);
  std::string key = good;
  key[8 + 4 + 8 + 3] = static_cast<char>(key[8 + 4 + 8 + 3] ^ 0x01);  // a byte of the key text
  const std::vector<Damage> damages = {
      {"truncated to half", good.substr(0, good.size() / 2), "data ends at byte"},
      {"last byte missing", good.substr(0, good.size() - 1), "data ends at byte"},
      {"empty", "", "bad magic"},
      {"one bit flipped", flipped, "(corrupt)"},
      {"bad magic", magic, "bad magic"},
      {"another version", version, "format version"},
      {"another key", key, "its key text differs"},
      {"trailing byte", good + "x", "trailing bytes"},
  };
  for (const Damage& d : damages) {
    SCOPED_TRACE(d.name);
    write_bytes(path, d.bytes);
    try {
      load_contact_bake(path, contact_cache_key(*anatomy, 8), *anatomy, 8);
      ADD_FAILURE() << "load accepted a damaged entry";
    } catch (const InputError& e) {
      EXPECT_EQ(e.where(), path);
      EXPECT_NE(std::string(e.what()).find(d.expected_text), std::string::npos) << e.what();
    }
    ModelCacheInfo info;
    const Model m = make_model_cached(anatomy, step_testing::test_wire(), params(), dir.str(), &info);
    EXPECT_FALSE(info.from_cache);
    EXPECT_NE(info.warning.find("contact cache entry not used, rebuilding it"), std::string::npos) << info.warning;
    EXPECT_NE(info.warning.find(path), std::string::npos) << info.warning;
    EXPECT_NE(info.warning.find(d.expected_text), std::string::npos) << info.warning;
    EXPECT_EQ(state_digest(make_state(m)), reference_digest);
    EXPECT_EQ(read_bytes(path), good);  // rewritten, whole
    ModelCacheInfo again;
    make_model_cached(anatomy, step_testing::test_wire(), params(), dir.str(), &again);
    EXPECT_TRUE(again.from_cache);
    EXPECT_EQ(again.warning, "");
  }
}

TEST(ModelCache, UnwritableCacheStillGivesTheModel) {
  TempDir dir("unwritable");
  const std::string not_a_dir = dir.str() + "/file";
  write_bytes(not_a_dir, "x");
  ModelCacheInfo info;
  const Model m = make_model_cached(renal_anatomy(), step_testing::test_wire(), params(), not_a_dir, &info);
  EXPECT_FALSE(info.from_cache);
  EXPECT_NE(info.warning.find("contact cache entry not written"), std::string::npos) << info.warning;
  const Model built = make_model(renal_anatomy(), step_testing::test_wire(), params());
  EXPECT_EQ(state_digest(make_state(m)), state_digest(make_state(built)));
  // No cache folder at all: make_model.
  ModelCacheInfo none;
  make_model_cached(renal_anatomy(), step_testing::test_wire(), params(), "", &none);
  EXPECT_EQ(none.path, "");
  EXPECT_FALSE(none.from_cache);
}

std::shared_ptr<anatomy::AnatomyModel> copy_of(const anatomy::AnatomyModel& src) {
  auto a = std::make_shared<anatomy::AnatomyModel>();
  a->source_name = src.source_name;
  a->lumen = src.lumen;
  a->topology = src.topology;
  a->wall = src.wall;
  a->centerline = src.centerline;  // no lookup: the key does not read it
  return a;
}

TEST(ModelCache, KeyChangesWithEverythingTheProductsDependOn) {
  const anatomy::AnatomyModel& a = *renal_anatomy();
  const std::string base = contact_cache_key(a, 8);
  EXPECT_EQ(contact_cache_key(*copy_of(a), 8), base);
  EXPECT_NE(contact_cache_key(a, 4), base);
  std::vector<std::pair<const char*, void (*)(anatomy::AnatomyModel&)>> edits = {
      {"lumen vertex", [](anatomy::AnatomyModel& m) { m.lumen.vertices[7].x() += 1e-12; }},
      {"lumen facet", [](anatomy::AnatomyModel& m) { std::swap(m.lumen.facets[3][0], m.lumen.facets[3][1]); }},
      {"spring stiffness (wall material)", [](anatomy::AnatomyModel& m) { m.wall.springs[11].stiffness *= 1.0 + 1e-15; }},
      {"tether stiffness", [](anatomy::AnatomyModel& m) { m.wall.tether_stiffness *= 2.0; }},
      {"wall thickness", [](anatomy::AnatomyModel& m) { m.wall.thickness[5] += 1e-9; }},
      {"wall node", [](anatomy::AnatomyModel& m) { m.wall.nodes.back().z() += 1e-9; }},
      {"tethered nodes", [](anatomy::AnatomyModel& m) { m.wall.tethered_nodes.pop_back(); }},
      {"centerline point", [](anatomy::AnatomyModel& m) { m.centerline.branches[0].points[2].position.y() += 1e-9; }},
      {"centerline parent", [](anatomy::AnatomyModel& m) { m.centerline.branches.back().parent_point += 1; }},
  };
  for (const auto& [name, edit] : edits) {
    auto b = copy_of(a);
    edit(*b);
    EXPECT_NE(contact_cache_key(*b, 8), base) << name;
    EXPECT_NE(contact_cache_path("c", contact_cache_key(*b, 8)), contact_cache_path("c", base)) << name;
  }
}

// Products that do not fit the anatomy are refused (a guard for files).
TEST(ModelCache, ProductsThatDoNotFitTheAnatomyAreRefused) {
  const auto anatomy = renal_anatomy();
  auto expect_refused = [&](ContactBake c, const char* text) {
    try {
      make_model(anatomy, step_testing::test_wire(), params(), std::move(c));
      ADD_FAILURE() << "accepted: " << text;
    } catch (const InputError& e) {
      EXPECT_EQ(e.where(), "make_model: contact");
      EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
    }
  };
  ContactBake c = built_contact();
  c.facet_branch.pop_back();
  expect_refused(c, "facet_branch of size");
  c = built_contact();
  c.boxes.facet_order[1] = c.boxes.facet_order[0];
  expect_refused(c, "not a permutation");
  c = built_contact();
  c.boxes.nodes[0].child[0] = 0;
  expect_refused(c, "has child 0");
  c = built_contact();
  c.wall.edge_normal_compliance.pop_back();
  expect_refused(c, "wall.edge_normal_compliance of size");
  c = built_contact();
  c.boxes.facet_normals.pop_back();
  expect_refused(c, "boxes.facet_normals of size");
  c = built_contact();
  c.boxes.leaf_size = 4;
  expect_refused(c, "leaf size 4");
  // The untouched products are accepted.
  EXPECT_NO_THROW(make_model(anatomy, step_testing::test_wire(), params(), built_contact()));
}

}  // namespace
}  // namespace endo
