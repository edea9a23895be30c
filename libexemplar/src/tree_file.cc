// The exemplar-tree file: writer, mmap reader and structural validation; the
// layout is documented in tree_file.h.
#include "mvpose/exemplar/tree_file.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <bit>
#include <cerrno>
#include <cstddef>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

#include <fcntl.h>
#include <nlohmann/json.hpp>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "mvpose/sq/body.h"

namespace mvpose::exemplar {
namespace {

static_assert(std::endian::native == std::endian::little,
              "the tree file is little-endian and mapped directly");

constexpr char kMagic[8] = {'M', 'V', 'P', 'T', 'R', 'E', 'E', '\0'};
constexpr std::uint32_t kVersion = 1;
constexpr int kNumSections = 6;
enum Section { kParams = 0, kLevels, kNodes, kPoints, kLeafPoses, kPoseToLeaf };
constexpr std::array<const char*, kNumSections> kSectionNames = {
    "build parameters", "levels", "nodes", "points", "leaf poses", "pose_to_leaf"};
constexpr std::array<std::uint64_t, kNumSections> kElementBytes = {
    1, sizeof(std::uint32_t), sizeof(TreeNode), sizeof(EdgePoint), sizeof(std::uint64_t),
    sizeof(PoseLeaf)};

struct SectionEntry {
  std::uint64_t offset = 0;
  std::uint64_t size = 0;
  std::uint64_t count = 0;
  std::uint64_t checksum = 0;
};

struct FileHeader {
  char magic[8] = {};
  std::uint32_t version = 0;
  std::uint32_t header_bytes = 0;
  std::uint64_t file_bytes = 0;
  std::uint64_t shape_hash = 0;
  std::uint32_t num_sections = 0;
  std::uint32_t num_levels = 0;
  SectionEntry sections[kNumSections] = {};
  std::uint64_t header_checksum = 0;  // of the bytes before this field
};
static_assert(sizeof(FileHeader) == 240);
static_assert(offsetof(FileHeader, version) == 8);
static_assert(offsetof(FileHeader, file_bytes) == 16);
static_assert(offsetof(FileHeader, sections) == 40);
static_assert(offsetof(FileHeader, header_checksum) == 232);
static_assert(offsetof(TreeNode, prototype_key) == 24 && offsetof(TreeNode, level) == 32 &&
              offsetof(TreeNode, top) == 34 && offsetof(TreeNode, reserved) == 36);
static_assert(offsetof(PoseLeaf, leaf) == 8);

constexpr std::uint64_t kFnvOffset = 0xcbf29ce484222325ull;
constexpr std::uint64_t kFnvPrime = 0x100000001b3ull;

// FNV-1a 64 of bytes (the shape hash).
std::uint64_t Fnv1a(const void* data, std::size_t bytes, std::uint64_t h = kFnvOffset) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < bytes; ++i) {
    h ^= p[i];
    h *= kFnvPrime;
  }
  return h;
}

// Section and header checksum: FNV-1a-style over 64-bit little-endian words
// (a trailing partial word zero-padded), with an xor-shift after each
// multiply so that high bits feed back into low ones, and the byte count mixed
// in last. Word-wise because byte-wise FNV-1a takes seconds on a reference-size
// tree.
std::uint64_t WordChecksum(const void* data, std::size_t bytes) {
  const auto* p = static_cast<const unsigned char*>(data);
  std::uint64_t h = kFnvOffset;
  const auto step = [&h](std::uint64_t w) {
    h ^= w;
    h *= kFnvPrime;
    h ^= h >> 32;
  };
  std::size_t i = 0;
  for (; i + 8 <= bytes; i += 8) {
    std::uint64_t w;
    std::memcpy(&w, p + i, 8);
    step(w);
  }
  if (i < bytes) {
    std::uint64_t w = 0;
    std::memcpy(&w, p + i, bytes - i);
    step(w);
  }
  step(static_cast<std::uint64_t>(bytes));
  return h;
}

// Bijective 64-bit mixer (splitmix64 finalizer) for the key fingerprints.
std::uint64_t MixKey(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

std::uint64_t Align8(std::uint64_t x) { return (x + 7) & ~std::uint64_t{7}; }

std::string Hex(std::uint64_t v) {
  std::ostringstream s;
  s << "0x" << std::hex << v;
  return s.str();
}

struct View {
  std::string_view params;
  std::span<const std::uint32_t> levels;
  std::span<const TreeNode> nodes;
  std::span<const EdgePoint> points;
  std::span<const std::uint64_t> leaf_poses;
  std::span<const PoseLeaf> pose_to_leaf;
};

View ViewOf(const TreeData& d) {
  return {d.build_parameters_json, d.level_begin, d.nodes, d.points, d.leaf_pose_keys,
          d.pose_to_leaf};
}

bool ValidateStructure(const View& v, std::string* why) {
  auto fail = [&](const std::string& msg) {
    if (why) *why = msg;
    return false;
  };
  if (!v.params.empty()) {
    const auto j = nlohmann::json::parse(v.params.begin(), v.params.end(), nullptr, false);
    if (j.is_discarded() || !j.is_object())
      return fail("build parameters are not a JSON object");
  }
  if (v.levels.size() < 2) return fail("level_begin needs L + 1 >= 2 entries");
  const std::size_t L = v.levels.size() - 1;
  if (L > std::numeric_limits<std::uint16_t>::max()) return fail("too many levels");
  if (v.nodes.size() > std::numeric_limits<std::uint32_t>::max())
    return fail("too many nodes for 32-bit indices");
  if (v.levels[0] != 0) return fail("level_begin[0] must be 0");
  for (std::size_t l = 1; l <= L; ++l) {
    if (v.levels[l] <= v.levels[l - 1])
      return fail("level " + std::to_string(l) + " is empty or level_begin is not increasing");
  }
  if (v.levels[L] != v.nodes.size())
    return fail("level_begin[L] = " + std::to_string(v.levels[L]) + " but there are " +
                std::to_string(v.nodes.size()) + " nodes");
  if (v.levels[1] > std::uint32_t{std::numeric_limits<std::uint16_t>::max()} + 1)
    return fail("more level-1 nodes than TreeNode::top can index");

  constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
  std::vector<std::uint32_t> parent(v.nodes.size(), kNone);
  std::uint64_t total_poses = 0;
  for (std::size_t l = 1; l <= L; ++l) {
    for (std::uint32_t i = v.levels[l - 1]; i < v.levels[l]; ++i) {
      const TreeNode& n = v.nodes[i];
      const std::string at = "node " + std::to_string(i) + " (level " + std::to_string(l) + ")";
      if (n.level != l) return fail(at + " has level field " + std::to_string(n.level));
      if (std::uint64_t{n.first_point} + n.num_points > v.points.size())
        return fail(at + ": point range out of bounds");
      if (l == 1) {
        if (n.top != i) return fail(at + ": top must be its own index " + std::to_string(i));
      } else {
        if (parent[i] == kNone) return fail(at + " has no parent");
        if (n.top != v.nodes[parent[i]].top)
          return fail(at + ": top differs from its parent's");
      }
      if (l < L) {
        if (n.num_children == 0) return fail(at + " is an inner node without children");
        if (n.num_poses != 0) return fail(at + " is an inner node with poses");
        if (n.first_child < v.levels[l] ||
            std::uint64_t{n.first_child} + n.num_children > v.levels[l + 1])
          return fail(at + ": children are not in level " + std::to_string(l + 1));
        for (std::uint32_t c = n.first_child; c < n.first_child + n.num_children; ++c) {
          if (parent[c] != kNone) return fail("node " + std::to_string(c) + " has two parents");
          parent[c] = i;
        }
      } else {
        if (n.num_children != 0) return fail(at + " is a leaf with children");
        if (n.num_poses == 0) return fail(at + " is a leaf without poses");
        if (std::uint64_t{n.first_pose} + n.num_poses > v.leaf_poses.size())
          return fail(at + ": pose range out of bounds");
        total_poses += n.num_poses;
      }
    }
  }
  if (total_poses != v.leaf_poses.size())
    return fail("the leaves hold " + std::to_string(total_poses) + " poses but leaf_pose_keys has " +
                std::to_string(v.leaf_poses.size()));
  if (v.pose_to_leaf.size() != v.leaf_poses.size())
    return fail("pose_to_leaf has " + std::to_string(v.pose_to_leaf.size()) +
                " entries but leaf_pose_keys has " + std::to_string(v.leaf_poses.size()));
  const std::uint32_t first_leaf = v.levels[L - 1], end_leaf = v.levels[L];
  for (std::size_t e = 0; e < v.pose_to_leaf.size(); ++e) {
    if (e > 0 && !(v.pose_to_leaf[e - 1].key < v.pose_to_leaf[e].key))
      return fail("pose_to_leaf is not sorted by key with unique keys at entry " + std::to_string(e));
    if (v.pose_to_leaf[e].leaf < first_leaf || v.pose_to_leaf[e].leaf >= end_leaf)
      return fail("pose_to_leaf entry " + std::to_string(e) + " points to node " +
                  std::to_string(v.pose_to_leaf[e].leaf) + ", which is not a leaf");
  }
  // The leaves' pose ranges must partition leaf_pose_keys, and the entries
  // of pose_to_leaf pointing to a leaf must hold exactly that leaf's keys.
  // Checked in O(P) with sequential access (a per-leaf binary search per key
  // costs a cache miss each at 15e6 poses): per-leaf counts and a per-leaf
  // order-independent 64-bit fingerprint of the keys. pose_to_leaf keys are
  // unique (checked above), so equal counts and fingerprints make it a
  // bijection with the leaves' poses; a false accept needs a 2^-64 coincidence.
  const std::size_t num_leaves = end_leaf - first_leaf;
  std::vector<char> covered(v.leaf_poses.size(), 0);
  std::vector<std::uint64_t> leaf_fp(num_leaves, 0), table_fp(num_leaves, 0);
  std::vector<std::uint32_t> table_count(num_leaves, 0);
  for (std::uint32_t i = first_leaf; i < end_leaf; ++i) {
    const TreeNode& n = v.nodes[i];
    std::uint64_t fp = 0;
    for (std::uint64_t p = n.first_pose; p < std::uint64_t{n.first_pose} + n.num_poses; ++p) {
      if (covered[p]) return fail("pose slot " + std::to_string(p) + " belongs to two leaves");
      covered[p] = 1;
      fp += MixKey(v.leaf_poses[p]);
    }
    leaf_fp[i - first_leaf] = fp;
  }
  for (const PoseLeaf& e : v.pose_to_leaf) {
    ++table_count[e.leaf - first_leaf];
    table_fp[e.leaf - first_leaf] += MixKey(e.key);
  }
  for (std::size_t j = 0; j < num_leaves; ++j) {
    const TreeNode& n = v.nodes[first_leaf + j];
    if (table_count[j] != n.num_poses || table_fp[j] != leaf_fp[j])
      return fail("leaf " + std::to_string(first_leaf + j) + ": its " + std::to_string(n.num_poses) +
                  " pose keys differ from the " + std::to_string(table_count[j]) +
                  " pose_to_leaf entries pointing to it");
  }
  return true;
}

std::string TempNameFor(const std::filesystem::path& path) {
  static std::atomic<unsigned> counter{0};
  return path.filename().string() + ".tmp-" + std::to_string(::getpid()) + "-" +
         std::to_string(counter.fetch_add(1));
}

[[noreturn]] void FileError(const std::filesystem::path& path, const std::string& what) {
  throw std::runtime_error(path.string() + ": " + what);
}

}  // namespace

bool TreeData::IsValid(std::string* why) const { return ValidateStructure(ViewOf(*this), why); }

std::uint64_t ShapeHash(const sq::BodyShape& shape) {
  const sq::BodyShape::Vector q = shape.AsVector();
  std::uint64_t h = kFnvOffset;
  for (int i = 0; i < q.size(); ++i) {
    const std::uint64_t bits = std::bit_cast<std::uint64_t>(q[i]);
    h = Fnv1a(&bits, sizeof(bits), h);  // little-endian bytes (static_assert above)
  }
  return h;
}

ExemplarTree::ExemplarTree(ExemplarTree&& other) noexcept { *this = std::move(other); }

ExemplarTree& ExemplarTree::operator=(ExemplarTree&& other) noexcept {
  if (this == &other) return *this;
  Release();
  owned_ = std::move(other.owned_);
  map_ = std::exchange(other.map_, nullptr);
  map_bytes_ = std::exchange(other.map_bytes_, 0);
  build_parameters_json_ = std::move(other.build_parameters_json_);
  shape_hash_ = std::exchange(other.shape_hash_, 0);
  levels_ = std::exchange(other.levels_, {});
  nodes_ = std::exchange(other.nodes_, {});
  points_ = std::exchange(other.points_, {});
  leaf_poses_ = std::exchange(other.leaf_poses_, {});
  pose_to_leaf_ = std::exchange(other.pose_to_leaf_, {});
  return *this;
}

ExemplarTree::~ExemplarTree() { Release(); }

void ExemplarTree::Release() noexcept {
  if (map_) ::munmap(map_, static_cast<std::size_t>(map_bytes_));
  map_ = nullptr;
  map_bytes_ = 0;
  owned_.reset();
  levels_ = {};
  nodes_ = {};
  points_ = {};
  leaf_poses_ = {};
  pose_to_leaf_ = {};
}

ExemplarTree ExemplarTree::FromData(TreeData data) {
  std::string why;
  if (!data.IsValid(&why)) throw std::invalid_argument("ExemplarTree::FromData: invalid tree: " + why);
  ExemplarTree t;
  t.owned_ = std::make_unique<TreeData>(std::move(data));
  const TreeData& d = *t.owned_;
  t.build_parameters_json_ = d.build_parameters_json;
  t.shape_hash_ = d.shape_hash;
  t.levels_ = d.level_begin;
  t.nodes_ = d.nodes;
  t.points_ = d.points;
  t.leaf_poses_ = d.leaf_pose_keys;
  t.pose_to_leaf_ = d.pose_to_leaf;
  return t;
}

ExemplarTree ExemplarTree::Open(const std::filesystem::path& path, const OpenOptions& options) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) FileError(path, std::string("cannot open: ") + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    const int err = errno;
    ::close(fd);
    FileError(path, std::string("cannot stat: ") + std::strerror(err));
  }
  const std::uint64_t size = static_cast<std::uint64_t>(st.st_size);
  ExemplarTree t;  // owns the mapping from here on, so every throw unmaps
  if (size > 0) {
    void* m = ::mmap(nullptr, static_cast<std::size_t>(size), PROT_READ, MAP_PRIVATE, fd, 0);
    if (m == MAP_FAILED) {
      const int err = errno;
      ::close(fd);
      FileError(path, std::string("cannot mmap: ") + std::strerror(err));
    }
    t.map_ = m;
    t.map_bytes_ = size;
  }
  ::close(fd);
  const auto* base = static_cast<const unsigned char*>(t.map_);

  const auto truncated = [&](std::uint64_t needed, const char* what) {
    FileError(path, "truncated file: " + std::to_string(size) + " bytes, " + what + " needs " +
                        std::to_string(needed));
  };
  if (size < sizeof(kMagic)) truncated(sizeof(FileHeader), "the header");
  if (std::memcmp(base, kMagic, sizeof(kMagic)) != 0)
    FileError(path, "not an exemplar tree file (wrong magic)");
  if (size < offsetof(FileHeader, header_bytes)) truncated(sizeof(FileHeader), "the header");
  std::uint32_t version = 0;
  std::memcpy(&version, base + offsetof(FileHeader, version), sizeof(version));
  if (version != kVersion)
    FileError(path, "unsupported format version " + std::to_string(version) + " (this reader knows " +
                        std::to_string(kVersion) + ")");
  if (size < sizeof(FileHeader)) truncated(sizeof(FileHeader), "the header");
  FileHeader h;
  std::memcpy(&h, base, sizeof(h));
  if (WordChecksum(base, offsetof(FileHeader, header_checksum)) != h.header_checksum)
    FileError(path, "header checksum mismatch (corrupted header)");
  if (h.header_bytes != sizeof(FileHeader) || h.num_sections != kNumSections)
    FileError(path, "invalid header (header size " + std::to_string(h.header_bytes) + ", " +
                        std::to_string(h.num_sections) + " sections)");
  if (size < h.file_bytes) truncated(h.file_bytes, "the header");
  if (size > h.file_bytes)
    FileError(path, "file has " + std::to_string(size) + " bytes but its header says " +
                        std::to_string(h.file_bytes));

  std::uint64_t previous_end = sizeof(FileHeader);
  for (int s = 0; s < kNumSections; ++s) {
    const SectionEntry& e = h.sections[s];
    const std::string name = std::string("section '") + kSectionNames[s] + "'";
    if (e.offset % 8 != 0 || e.offset < previous_end || e.offset > size || e.size > size - e.offset)
      FileError(path, name + " out of bounds (offset " + std::to_string(e.offset) + ", size " +
                          std::to_string(e.size) + ", file " + std::to_string(size) + " bytes)");
    if (e.count > e.size / kElementBytes[s] || e.count * kElementBytes[s] != e.size)
      FileError(path, name + ": size " + std::to_string(e.size) + " does not match " +
                          std::to_string(e.count) + " elements");
    if (options.verify_checksums && WordChecksum(base + e.offset, e.size) != e.checksum)
      FileError(path, "checksum mismatch in " + name);
    previous_end = e.offset + e.size;
  }
  if (h.sections[kLevels].count != std::uint64_t{h.num_levels} + 1)
    FileError(path, "header says " + std::to_string(h.num_levels) + " levels but the levels section has " +
                        std::to_string(h.sections[kLevels].count) + " entries");

  const auto at = [&](int s) { return base + h.sections[s].offset; };
  const auto count = [&](int s) { return static_cast<std::size_t>(h.sections[s].count); };
  t.build_parameters_json_.assign(reinterpret_cast<const char*>(at(kParams)), count(kParams));
  t.shape_hash_ = h.shape_hash;
  t.levels_ = {reinterpret_cast<const std::uint32_t*>(at(kLevels)), count(kLevels)};
  t.nodes_ = {reinterpret_cast<const TreeNode*>(at(kNodes)), count(kNodes)};
  t.points_ = {reinterpret_cast<const EdgePoint*>(at(kPoints)), count(kPoints)};
  t.leaf_poses_ = {reinterpret_cast<const std::uint64_t*>(at(kLeafPoses)), count(kLeafPoses)};
  t.pose_to_leaf_ = {reinterpret_cast<const PoseLeaf*>(at(kPoseToLeaf)), count(kPoseToLeaf)};

  std::string why;
  const View v{t.build_parameters_json_, t.levels_, t.nodes_, t.points_, t.leaf_poses_,
               t.pose_to_leaf_};
  if (!ValidateStructure(v, &why)) FileError(path, "invalid structure: " + why);
  if (options.expected_shape_hash && *options.expected_shape_hash != t.shape_hash_ &&
      !options.allow_other_shape) {
    FileError(path, "built for shape hash " + Hex(t.shape_hash_) + " but " +
                        Hex(*options.expected_shape_hash) +
                        " was expected (a tree of another body shape; allow_other_shape accepts it)");
  }
  return t;
}

void ExemplarTree::Write(const std::filesystem::path& path, const TreeData& data) {
  std::string why;
  if (!data.IsValid(&why))
    throw std::invalid_argument("ExemplarTree::Write: " + path.string() + ": invalid tree: " + why);
  const std::array<std::pair<const void*, std::uint64_t>, kNumSections> blobs = {{
      {data.build_parameters_json.data(), data.build_parameters_json.size()},
      {data.level_begin.data(), data.level_begin.size()},
      {data.nodes.data(), data.nodes.size()},
      {data.points.data(), data.points.size()},
      {data.leaf_pose_keys.data(), data.leaf_pose_keys.size()},
      {data.pose_to_leaf.data(), data.pose_to_leaf.size()},
  }};
  FileHeader h;
  std::memcpy(h.magic, kMagic, sizeof(kMagic));
  h.version = kVersion;
  h.header_bytes = sizeof(FileHeader);
  h.shape_hash = data.shape_hash;
  h.num_sections = kNumSections;
  h.num_levels = static_cast<std::uint32_t>(data.level_begin.size() - 1);
  std::uint64_t offset = sizeof(FileHeader);
  for (int s = 0; s < kNumSections; ++s) {
    SectionEntry& e = h.sections[s];
    e.offset = Align8(offset);
    e.count = blobs[s].second;
    e.size = e.count * kElementBytes[s];
    e.checksum = WordChecksum(blobs[s].first, static_cast<std::size_t>(e.size));
    offset = e.offset + e.size;
  }
  h.file_bytes = Align8(offset);
  h.header_checksum = WordChecksum(&h, offsetof(FileHeader, header_checksum));

  const std::filesystem::path tmp = path.parent_path() / TempNameFor(path);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) FileError(tmp, "cannot open for writing");
    out.write(reinterpret_cast<const char*>(&h), sizeof(h));
    std::uint64_t pos = sizeof(h);
    static constexpr char kZeros[8] = {};
    for (int s = 0; s < kNumSections && out; ++s) {
      const SectionEntry& e = h.sections[s];
      out.write(kZeros, static_cast<std::streamsize>(e.offset - pos));
      out.write(static_cast<const char*>(blobs[s].first), static_cast<std::streamsize>(e.size));
      pos = e.offset + e.size;
    }
    out.write(kZeros, static_cast<std::streamsize>(h.file_bytes - pos));
    out.flush();
    if (!out) {
      out.close();
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      FileError(tmp, "write error");
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    FileError(path, "cannot rename " + tmp.string() + " into place: " + ec.message());
  }
}

std::span<const TreeNode> ExemplarTree::level(int l) const {
  if (l < 1 || l > num_levels())
    throw std::out_of_range("ExemplarTree::level(" + std::to_string(l) + "): levels are 1.." +
                            std::to_string(num_levels()));
  return nodes_.subspan(levels_[l - 1], levels_[l] - levels_[l - 1]);
}

std::uint32_t ExemplarTree::level_begin(int l) const {
  if (l < 1 || l > num_levels() + 1)
    throw std::out_of_range("ExemplarTree::level_begin(" + std::to_string(l) + "): expected 1.." +
                            std::to_string(num_levels() + 1));
  return levels_[l - 1];
}

std::span<const TreeNode> ExemplarTree::children(const TreeNode& n) const {
  if (std::uint64_t{n.first_child} + n.num_children > nodes_.size())
    throw std::out_of_range("ExemplarTree::children: child range out of bounds");
  return nodes_.subspan(n.first_child, n.num_children);
}

std::span<const EdgePoint> ExemplarTree::points(const TreeNode& n) const {
  if (std::uint64_t{n.first_point} + n.num_points > points_.size())
    throw std::out_of_range("ExemplarTree::points: point range out of bounds");
  return points_.subspan(n.first_point, n.num_points);
}

std::span<const std::uint64_t> ExemplarTree::poses(const TreeNode& leaf) const {
  if (std::uint64_t{leaf.first_pose} + leaf.num_poses > leaf_poses_.size())
    throw std::out_of_range("ExemplarTree::poses: pose range out of bounds");
  return leaf_poses_.subspan(leaf.first_pose, leaf.num_poses);
}

std::uint32_t ExemplarTree::index_of(const TreeNode& n) const {
  const TreeNode* p = &n;
  if (nodes_.empty() || p < nodes_.data() || p >= nodes_.data() + nodes_.size())
    throw std::out_of_range("ExemplarTree::index_of: not a node of this tree");
  return static_cast<std::uint32_t>(p - nodes_.data());
}

std::optional<std::uint32_t> ExemplarTree::FindLeaf(std::uint64_t pose_key) const {
  const auto it = std::lower_bound(pose_to_leaf_.begin(), pose_to_leaf_.end(), pose_key,
                                   [](const PoseLeaf& a, std::uint64_t k) { return a.key < k; });
  if (it == pose_to_leaf_.end() || it->key != pose_key) return std::nullopt;
  return it->leaf;
}

TreeData ExemplarTree::ToData() const {
  TreeData d;
  d.build_parameters_json = build_parameters_json_;
  d.shape_hash = shape_hash_;
  d.level_begin.assign(levels_.begin(), levels_.end());
  d.nodes.assign(nodes_.begin(), nodes_.end());
  d.points.assign(points_.begin(), points_.end());
  d.leaf_pose_keys.assign(leaf_poses_.begin(), leaf_poses_.end());
  d.pose_to_leaf.assign(pose_to_leaf_.begin(), pose_to_leaf_.end());
  return d;
}

}  // namespace mvpose::exemplar
