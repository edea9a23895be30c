#include "mvpose/exemplar/tree_file.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <functional>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "mvpose/sq/body.h"
#include "test_utils.h"

namespace mvpose::exemplar {
namespace {

namespace fs = std::filesystem;

// A 3-level tree: 2 roots, 3 inner nodes, 5 leaves.
//   0 -> {2, 3}, 1 -> {4};  2 -> {5, 6}, 3 -> {7}, 4 -> {8, 9}
TreeData SmallTree(std::uint32_t seed) {
  std::mt19937 rng(seed);
  TreeData d;
  d.build_parameters_json = R"({"preset": "hand-built", "branching": 2})";
  d.shape_hash = 0x0123456789abcdefull;
  d.level_begin = {0, 2, 5, 10};
  const std::vector<std::pair<int, int>> children = {{2, 2}, {4, 1}, {5, 2}, {7, 1}, {8, 2}};
  const std::vector<int> top = {0, 1, 0, 0, 1, 0, 0, 0, 1, 1};
  const std::map<int, std::vector<std::uint64_t>> poses = {
      {5, {100, 7}}, {6, {3}}, {7, {50, 51, 52}}, {8, {9}}, {9, {1000, 2}}};
  std::uniform_int_distribution<int> coord(-60, 60), bin(0, kDefaultOrientationBins - 1);
  for (std::uint32_t i = 0; i < 10; ++i) {
    TreeNode n;
    n.level = i < 2 ? 1 : i < 5 ? 2 : 3;
    n.top = static_cast<std::uint16_t>(top[i]);
    n.prototype_key = 1000000 + 17 * i;
    n.first_point = static_cast<std::uint32_t>(d.points.size());
    n.num_points = 3 + i % 4;
    for (std::uint32_t p = 0; p < n.num_points; ++p) {
      d.points.push_back({static_cast<std::int16_t>(coord(rng)), static_cast<std::int16_t>(coord(rng)),
                          static_cast<std::uint8_t>(bin(rng)), 0});
    }
    if (i < 5) {
      n.first_child = children[i].first;
      n.num_children = children[i].second;
    } else {
      const auto& keys = poses.at(i);
      n.first_pose = static_cast<std::uint32_t>(d.leaf_pose_keys.size());
      n.num_poses = static_cast<std::uint32_t>(keys.size());
      for (auto k : keys) {
        d.leaf_pose_keys.push_back(k);
        d.pose_to_leaf.push_back({k, i, 0});
      }
    }
    d.nodes.push_back(n);
  }
  std::sort(d.pose_to_leaf.begin(), d.pose_to_leaf.end(),
            [](const PoseLeaf& a, const PoseLeaf& b) { return a.key < b.key; });
  return d;
}

std::string ReadBytes(const fs::path& p) { return testing::ReadText(p); }
void WriteBytes(const fs::path& p, const std::string& b) { testing::WriteText(p, b); }

std::uint64_t Fnv1a(const char* data, std::size_t n) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  for (std::size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(data[i]);
    h *= 0x100000001b3ull;
  }
  return h;
}

// The file checksum as documented in tree_file.h.
std::uint64_t Checksum(const char* data, std::size_t n) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  auto step = [&h](std::uint64_t w) {
    h ^= w;
    h *= 0x100000001b3ull;
    h ^= h >> 32;
  };
  std::size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    std::uint64_t w;
    std::memcpy(&w, data + i, 8);
    step(w);
  }
  if (i < n) {
    std::uint64_t w = 0;
    std::memcpy(&w, data + i, n - i);
    step(w);
  }
  step(n);
  return h;
}

// Section table entry s (layout in tree_file.h): offset, size, count, checksum.
std::uint64_t SectionField(const std::string& file, int s, int field) {
  std::uint64_t v;
  std::memcpy(&v, file.data() + 40 + 32 * s + 8 * field, 8);
  return v;
}

void FixHeaderChecksum(std::string* file) {
  const std::uint64_t h = Checksum(file->data(), 232);
  std::memcpy(file->data() + 232, &h, 8);
}

std::string OpenError(const fs::path& p, const ExemplarTree::OpenOptions& opt = {}) {
  try {
    ExemplarTree::Open(p, opt);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

void ExpectSameTree(const ExemplarTree& t, const TreeData& d) {
  ASSERT_EQ(t.num_levels(), 3);
  EXPECT_EQ(t.build_parameters_json(), d.build_parameters_json);
  EXPECT_EQ(t.shape_hash(), d.shape_hash);
  EXPECT_EQ(t.num_poses(), d.leaf_pose_keys.size());
  ASSERT_EQ(t.nodes().size(), d.nodes.size());
  for (std::size_t i = 0; i < d.nodes.size(); ++i) EXPECT_EQ(t.nodes()[i], d.nodes[i]) << i;
  for (int l = 1; l <= 3; ++l) {
    EXPECT_EQ(t.level_begin(l), d.level_begin[l - 1]);
    const auto level = t.level(l);
    ASSERT_EQ(level.size(), d.level_begin[l] - d.level_begin[l - 1]);
    EXPECT_EQ(level.data(), t.nodes().data() + d.level_begin[l - 1]);
  }
  EXPECT_EQ(t.level_begin(4), 10u);
  for (const TreeNode& n : t.nodes()) {
    const auto pts = t.points(n);
    ASSERT_EQ(pts.size(), n.num_points);
    for (std::size_t p = 0; p < pts.size(); ++p) EXPECT_EQ(pts[p], d.points[n.first_point + p]);
    const auto kids = t.children(n);
    EXPECT_EQ(kids.size(), n.num_children);
    if (n.level == 3) {
      const auto poses = t.poses(n);
      ASSERT_EQ(poses.size(), n.num_poses);
      for (std::size_t p = 0; p < poses.size(); ++p) {
        EXPECT_EQ(poses[p], d.leaf_pose_keys[n.first_pose + p]);
        EXPECT_EQ(t.FindLeaf(poses[p]), t.index_of(n));
      }
    }
  }
  EXPECT_TRUE(std::equal(t.pose_to_leaf().begin(), t.pose_to_leaf().end(), d.pose_to_leaf.begin(),
                         d.pose_to_leaf.end()));
  for (std::uint64_t absent : {0ull, 1ull, 8ull, 53ull, 999ull, 1001ull, ~0ull})
    EXPECT_FALSE(t.FindLeaf(absent).has_value()) << absent;
  EXPECT_EQ(t.FindLeaf(51), 7u);
  EXPECT_EQ(t.FindLeaf(2), 9u);
  EXPECT_THROW(t.level(0), std::out_of_range);
  EXPECT_THROW(t.level(4), std::out_of_range);
}

TEST(TreeFile, SmallTreeIsValid) {
  std::string why;
  EXPECT_TRUE(SmallTree(1).IsValid(&why)) << why;
}

TEST(TreeFile, WriteOpenRoundTrip) {
  testing::TempDir dir;
  const TreeData d = SmallTree(testing::TestSeed());
  const fs::path path = dir.path() / "tree.mvpt";
  ExemplarTree::Write(path, d);
  const ExemplarTree t = ExemplarTree::Open(path);
  ExpectSameTree(t, d);
  EXPECT_EQ(t.file_bytes(), fs::file_size(path));
  EXPECT_EQ(fs::file_size(path) % 8, 0u);
  // Spans point into the mapping with their natural alignment.
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(t.nodes().data()) % 8, 0u);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(t.pose_to_leaf().data()) % 8, 0u);
  // Every section starts 8-byte aligned after the 240-byte header.
  const std::string bytes = ReadBytes(path);
  for (int s = 0; s < 6; ++s) {
    EXPECT_EQ(SectionField(bytes, s, 3),
              Checksum(bytes.data() + SectionField(bytes, s, 0), SectionField(bytes, s, 1)))
        << s;
    EXPECT_EQ(SectionField(bytes, s, 0) % 8, 0u) << s;
    EXPECT_GE(SectionField(bytes, s, 0), 240u) << s;
  }
  // ToData gives the same tree back.
  const TreeData copy = t.ToData();
  EXPECT_EQ(copy.nodes, d.nodes);
  EXPECT_EQ(copy.points, d.points);
  EXPECT_EQ(copy.leaf_pose_keys, d.leaf_pose_keys);
  EXPECT_EQ(copy.pose_to_leaf, d.pose_to_leaf);
  EXPECT_EQ(copy.level_begin, d.level_begin);
}

TEST(TreeFile, InMemoryTreeAndMoves) {
  const TreeData d = SmallTree(5);
  ExemplarTree t = ExemplarTree::FromData(d);
  ExpectSameTree(t, d);
  EXPECT_EQ(t.file_bytes(), 0u);
  ExemplarTree moved = std::move(t);
  ExpectSameTree(moved, d);

  testing::TempDir dir;
  ExemplarTree::Write(dir.path() / "a.mvpt", d);
  ExemplarTree mapped = ExemplarTree::Open(dir.path() / "a.mvpt");
  ExemplarTree target = ExemplarTree::FromData(d);
  target = std::move(mapped);  // releases the in-memory tree, takes the mapping
  ExpectSameTree(target, d);
  EXPECT_GT(target.file_bytes(), 0u);

  TreeData bad = d;
  bad.nodes[0].num_children = 0;
  EXPECT_THROW(ExemplarTree::FromData(bad), std::invalid_argument);
}

TEST(TreeFile, SingleLevelTree) {
  TreeData d;
  d.level_begin = {0, 1};
  TreeNode n;
  n.level = 1;
  n.num_poses = 2;
  d.nodes = {n};
  d.leaf_pose_keys = {5, 4};
  d.pose_to_leaf = {{4, 0, 0}, {5, 0, 0}};
  std::string why;
  ASSERT_TRUE(d.IsValid(&why)) << why;
  testing::TempDir dir;
  ExemplarTree::Write(dir.path() / "one.mvpt", d);
  const auto t = ExemplarTree::Open(dir.path() / "one.mvpt");
  EXPECT_EQ(t.num_levels(), 1);
  EXPECT_EQ(t.FindLeaf(4), 0u);
  EXPECT_TRUE(t.points(t.nodes()[0]).empty());
  EXPECT_EQ(t.build_parameters_json(), "");
}

TEST(TreeFile, StructuralInvariants) {
  struct Case {
    const char* name;
    std::function<void(TreeData&)> breaks;
  };
  const std::vector<Case> cases = {
      {"no levels", [](TreeData& d) { d.level_begin = {0}; }},
      {"level_begin not starting at 0", [](TreeData& d) { d.level_begin[0] = 1; }},
      {"level_begin not ending at node count", [](TreeData& d) { d.level_begin.back() = 9; }},
      {"empty level", [](TreeData& d) { d.level_begin = {0, 2, 2, 10}; }},
      {"level field", [](TreeData& d) { d.nodes[3].level = 3; }},
      {"children in the same level", [](TreeData& d) { d.nodes[2].first_child = 3; }},
      {"children beyond next level", [](TreeData& d) { d.nodes[1].num_children = 2; }},
      {"two parents", [](TreeData& d) { d.nodes[0].num_children = 3; }},
      {"no parent", [](TreeData& d) { d.nodes[4].num_children = 1; }},
      {"inner node without children", [](TreeData& d) { d.nodes[1].num_children = 0; }},
      {"inner node with poses", [](TreeData& d) { d.nodes[3].num_poses = 1; }},
      {"leaf with children", [](TreeData& d) { d.nodes[9].num_children = 1; }},
      {"leaf without poses", [](TreeData& d) { d.nodes[6].num_poses = 0; }},
      {"pose range out of bounds", [](TreeData& d) { d.nodes[9].first_pose = 8; }},
      {"point range out of bounds", [](TreeData& d) { d.nodes[9].num_points = 1000; }},
      {"wrong top of root", [](TreeData& d) { d.nodes[1].top = 0; }},
      {"wrong top of descendant", [](TreeData& d) { d.nodes[8].top = 0; }},
      {"overlapping pose ranges", [](TreeData& d) { d.nodes[6].first_pose = 0; }},
      {"pose_to_leaf unsorted", [](TreeData& d) { std::swap(d.pose_to_leaf[0], d.pose_to_leaf[1]); }},
      {"pose_to_leaf duplicate", [](TreeData& d) { d.pose_to_leaf[1].key = d.pose_to_leaf[0].key; }},
      {"pose_to_leaf wrong leaf", [](TreeData& d) { d.pose_to_leaf[0].leaf = 5; }},
      {"pose_to_leaf inner node", [](TreeData& d) { d.pose_to_leaf[0].leaf = 2; }},
      {"pose_to_leaf missing entry", [](TreeData& d) { d.pose_to_leaf.pop_back(); }},
      {"leaf key not in pose_to_leaf", [](TreeData& d) { d.leaf_pose_keys[0] = 101; }},
      {"duplicate key in leaves",
       [](TreeData& d) {  // leaf 5 holds {100, 7}; make it {7, 7} and keep the table size
         d.leaf_pose_keys[0] = 7;
       }},
      {"build parameters not an object", [](TreeData& d) { d.build_parameters_json = "[1]"; }},
      {"build parameters not JSON", [](TreeData& d) { d.build_parameters_json = "{oops"; }},
  };
  testing::TempDir dir;
  for (const Case& c : cases) {
    TreeData d = SmallTree(3);
    c.breaks(d);
    std::string why;
    EXPECT_FALSE(d.IsValid(&why)) << c.name;
    EXPECT_FALSE(why.empty()) << c.name;
    const fs::path p = dir.path() / "bad.mvpt";
    EXPECT_THROW(ExemplarTree::Write(p, d), std::invalid_argument) << c.name;
    EXPECT_FALSE(fs::exists(p)) << c.name;
  }
}

class TreeFileCorruption : public ::testing::Test {
 protected:
  void SetUp() override {
    data_ = SmallTree(testing::TestSeed());
    path_ = dir_.path() / "tree.mvpt";
    ExemplarTree::Write(path_, data_);
    bytes_ = ReadBytes(path_);
    bad_ = dir_.path() / "bad.mvpt";
  }
  std::string ErrorOf(const std::string& bytes, const ExemplarTree::OpenOptions& opt = {}) {
    WriteBytes(bad_, bytes);
    return OpenError(bad_, opt);
  }
  void ExpectRejected(const std::string& bytes, const std::string& what,
                      const ExemplarTree::OpenOptions& opt = {}) {
    const std::string msg = ErrorOf(bytes, opt);
    EXPECT_NE(msg.find(bad_.string()), std::string::npos) << "message must name the file: " << msg;
    EXPECT_NE(msg.find(what), std::string::npos) << "expected '" << what << "' in: " << msg;
  }

  testing::TempDir dir_;
  TreeData data_;
  fs::path path_, bad_;
  std::string bytes_;
};

TEST_F(TreeFileCorruption, OriginalOpens) { EXPECT_EQ(OpenError(path_), ""); }

TEST_F(TreeFileCorruption, TruncatedAtSeveralSizes) {
  const std::size_t n = bytes_.size();
  for (std::size_t size : {std::size_t{0}, std::size_t{5}, std::size_t{8}, std::size_t{11},
                           std::size_t{100}, std::size_t{239}, std::size_t{240}, std::size_t{241},
                           n / 2, n - 8, n - 1}) {
    SCOPED_TRACE(size);
    ExpectRejected(bytes_.substr(0, size), "truncated");
  }
}

TEST_F(TreeFileCorruption, TrailingBytes) {
  ExpectRejected(bytes_ + std::string(8, '\0'), "header says");
}

TEST_F(TreeFileCorruption, FlippedByteInEachSection) {
  const char* names[] = {"build parameters", "levels", "nodes", "points", "leaf poses", "pose_to_leaf"};
  for (int s = 0; s < 6; ++s) {
    const std::uint64_t offset = SectionField(bytes_, s, 0), size = SectionField(bytes_, s, 1);
    ASSERT_GT(size, 0u) << names[s];
    for (std::uint64_t at : {offset, offset + size / 2, offset + size - 1}) {
      std::string b = bytes_;
      b[at] ^= 0x10;
      ExpectRejected(b, std::string("checksum mismatch in section '") + names[s] + "'");
    }
  }
}

TEST_F(TreeFileCorruption, TwoFlippedTopBitsInOneSection) {
  // Top bits of two 64-bit words: a plain word-wise FNV would cancel them.
  const std::uint64_t offset = SectionField(bytes_, 2, 0);
  std::string b = bytes_;
  b[offset + 7] ^= static_cast<char>(0x80);
  b[offset + 15] ^= static_cast<char>(0x80);
  ExpectRejected(b, "checksum mismatch in section 'nodes'");
}

TEST_F(TreeFileCorruption, FlippedHeaderByte) {
  for (std::size_t at : {12u, 20u, 24u, 36u, 40u, 100u, 231u, 235u}) {
    std::string b = bytes_;
    b[at] ^= 0x01;
    ExpectRejected(b, "header checksum");
  }
}

TEST_F(TreeFileCorruption, WrongMagic) {
  std::string b = bytes_;
  b[3] = 'X';
  ExpectRejected(b, "wrong magic");
  ExpectRejected("not a tree file at all, but long enough to hold a header", "wrong magic");
}

TEST_F(TreeFileCorruption, WrongVersion) {
  std::string b = bytes_;
  const std::uint32_t v = 2;
  std::memcpy(b.data() + 8, &v, 4);
  FixHeaderChecksum(&b);
  ExpectRejected(b, "unsupported format version 2");
}

TEST_F(TreeFileCorruption, SectionOutOfBounds) {
  for (int s : {0, 3, 5}) {
    std::string b = bytes_;
    const std::uint64_t huge = bytes_.size() + 64;
    std::memcpy(b.data() + 40 + 32 * s, &huge, 8);
    FixHeaderChecksum(&b);
    ExpectRejected(b, "out of bounds");
  }
  // Misaligned offset.
  std::string b = bytes_;
  const std::uint64_t off = SectionField(bytes_, 2, 0) + 4;
  std::memcpy(b.data() + 40 + 32 * 2, &off, 8);
  FixHeaderChecksum(&b);
  ExpectRejected(b, "out of bounds");
  // Size not a multiple of the element count.
  b = bytes_;
  const std::uint64_t count = SectionField(bytes_, 2, 2) - 1;
  std::memcpy(b.data() + 40 + 32 * 2 + 16, &count, 8);
  FixHeaderChecksum(&b);
  ExpectRejected(b, "does not match");
}

TEST_F(TreeFileCorruption, InvalidStructureWithValidChecksums) {
  // Change the level field of node 0 and fix the checksums: the structure
  // check must still reject it.
  std::string b = bytes_;
  const std::uint64_t nodes = SectionField(bytes_, 2, 0), size = SectionField(bytes_, 2, 1);
  const std::uint16_t level = 2;
  std::memcpy(b.data() + nodes + 32, &level, 2);
  const std::uint64_t sum = Checksum(b.data() + nodes, size);
  std::memcpy(b.data() + 40 + 32 * 2 + 24, &sum, 8);
  FixHeaderChecksum(&b);
  ExpectRejected(b, "invalid structure");
}

TEST_F(TreeFileCorruption, ChecksumVerificationCanBeSkipped) {
  // A changed edge point is not structural: only the checksum catches it.
  std::string b = bytes_;
  b[SectionField(bytes_, 3, 0)] ^= 0x01;
  ExemplarTree::OpenOptions opt;
  ExpectRejected(b, "checksum mismatch", opt);
  opt.verify_checksums = false;
  EXPECT_EQ(ErrorOf(b, opt), "");
}

TEST_F(TreeFileCorruption, ShapeHash) {
  ExemplarTree::OpenOptions opt;
  opt.expected_shape_hash = data_.shape_hash;
  EXPECT_EQ(OpenError(path_, opt), "");
  opt.expected_shape_hash = data_.shape_hash ^ 1;
  const std::string msg = OpenError(path_, opt);
  EXPECT_NE(msg.find("shape hash"), std::string::npos) << msg;
  EXPECT_NE(msg.find(path_.string()), std::string::npos) << msg;
  opt.allow_other_shape = true;
  EXPECT_EQ(OpenError(path_, opt), "");
}

TEST(TreeFile, MissingFile) {
  testing::TempDir dir;
  const std::string msg = OpenError(dir.path() / "absent.mvpt");
  EXPECT_NE(msg.find("absent.mvpt"), std::string::npos) << msg;
}

TEST(TreeFile, AtomicWriteLeavesNoTemporaryFiles) {
  testing::TempDir dir;
  const fs::path path = dir.path() / "tree.mvpt";
  TreeData a = SmallTree(1), b = SmallTree(2);
  b.shape_hash = 77;
  ExemplarTree::Write(path, a);
  ExemplarTree::Write(path, b);  // replaces the file
  {
    const auto t = ExemplarTree::Open(path);
    EXPECT_EQ(t.shape_hash(), 77u);
    EXPECT_EQ(t.points(t.nodes()[0])[0], b.points[0]);
  }
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir.path())) names.push_back(e.path().filename().string());
  EXPECT_EQ(names, std::vector<std::string>{"tree.mvpt"});
  // A failing write (no such folder) leaves nothing behind either.
  EXPECT_THROW(ExemplarTree::Write(dir.path() / "no" / "tree.mvpt", a), std::runtime_error);
  EXPECT_FALSE(fs::exists(dir.path() / "no"));
  names.clear();
  for (const auto& e : fs::directory_iterator(dir.path())) names.push_back(e.path().filename().string());
  EXPECT_EQ(names, std::vector<std::string>{"tree.mvpt"});
}

TEST(TreeFile, ShapeHashIsFnvOfParameterBits) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  const auto q = shape.AsVector();
  ASSERT_EQ(q.size(), 63);
  std::string bytes;
  for (int i = 0; i < q.size(); ++i) {
    const std::uint64_t bits = std::bit_cast<std::uint64_t>(q[i]);
    bytes.append(reinterpret_cast<const char*>(&bits), 8);
  }
  EXPECT_EQ(ShapeHash(shape), Fnv1a(bytes.data(), bytes.size()));
  EXPECT_EQ(ShapeHash(shape), ShapeHash(sq::BodyShape::Generic()));
  // One ulp in one parameter changes the hash.
  auto q2 = q;
  q2[20] = std::nextafter(q2[20], 1e9);
  EXPECT_NE(ShapeHash(sq::BodyShape::FromVector(q2)), ShapeHash(shape));
}

}  // namespace
}  // namespace mvpose::exemplar
