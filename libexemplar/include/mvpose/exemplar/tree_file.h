// The exemplar-tree file (method/exemplar.md §5): tree nodes with their
// exemplar edge points and the leaf -> 3D pose tables, in one binary file that
// is opened read-only with mmap so that the spans point straight into the
// mapping.
//
// Layout (version 1, little-endian, every section 8-byte aligned and padded
// with zero bytes to a multiple of 8):
//   offset 0   FileHeader (240 bytes)
//     char[8]  magic "MVPTREE\0"
//     u32      format version (1)
//     u32      header size in bytes (240)
//     u64      file size in bytes
//     u64      shape hash (ShapeHash of the body shape the tree was built for)
//     u32      number of sections (6)
//     u32      number of levels L
//     6 x {u64 offset, u64 size in bytes, u64 element count, u64 checksum}
//     u64      checksum of the 232 header bytes before it
//   sections, in this order:
//     0 build parameters  JSON object text (UTF-8), count = bytes
//     1 levels            u32[L + 1]  (TreeData::level_begin)
//     2 nodes             TreeNode[]  (40 bytes each)
//     3 points            EdgePoint[] (6 bytes each)
//     4 leaf poses        u64[]       (TreeData::leaf_pose_keys)
//     5 pose_to_leaf      PoseLeaf[]  (16 bytes each, sorted by key)
// Checksums (header and sections, padding excluded): h = FNV-1a 64 offset
// basis; for every 64-bit little-endian word w of the bytes (a trailing
// partial word zero-padded) and finally for the byte count:
// h = (h ^ w) * FNV prime; h ^= h >> 32.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "mvpose/exemplar/edge_point.h"

namespace mvpose::sq {
struct BodyShape;
}

namespace mvpose::exemplar {

struct TreeNode {            // 40 bytes, part of the file layout
  std::uint32_t first_point = 0, num_points = 0;   // into points()
  std::uint32_t first_child = 0, num_children = 0; // into nodes(); children are contiguous
  std::uint32_t first_pose = 0, num_poses = 0;     // leaves only: into leaf_pose_keys()
  std::uint64_t prototype_key = 0;                 // pose-space key of the node's exemplar
  std::uint16_t level = 0;                         // 1..L
  std::uint16_t top = 0;                           // index of its level-1 ancestor among the level-1 nodes
  std::uint32_t reserved = 0;

  friend bool operator==(const TreeNode&, const TreeNode&) = default;
};
static_assert(sizeof(TreeNode) == 40, "TreeNode is part of the tree file layout");

struct PoseLeaf {  // 16 bytes, part of the file layout; sorted by key
  std::uint64_t key = 0;
  std::uint32_t leaf = 0;  // node index (into nodes()) of the leaf holding the pose
  std::uint32_t reserved = 0;

  friend bool operator==(const PoseLeaf&, const PoseLeaf&) = default;
};
static_assert(sizeof(PoseLeaf) == 16, "PoseLeaf is part of the tree file layout");

struct TreeData {  // what a builder produces
  std::string build_parameters_json;  // free JSON object text (pose space, exemplar view, clustering settings)
  std::uint64_t shape_hash = 0;
  // L+1 entries: nodes of level l (1-based) are [level_begin[l-1], level_begin[l]).
  std::vector<std::uint32_t> level_begin;
  std::vector<TreeNode> nodes;
  std::vector<EdgePoint> points;
  std::vector<std::uint64_t> leaf_pose_keys;
  std::vector<PoseLeaf> pose_to_leaf;

  // Structural invariants: L >= 1, levels non-empty and contiguous from 0 to
  // nodes.size(); node.level matches its range; children of a level-l node
  // lie in level l+1 and every node below level 1 has exactly one parent;
  // node.top is the level-1 ancestor's index; point and pose ranges in
  // bounds; leaves (level L) have poses and no children, inner nodes have
  // children and no poses; pose_to_leaf sorted by key, unique, and a
  // bijection with the leaves' pose ranges. *why names the first violation.
  bool IsValid(std::string* why = nullptr) const;
};

// FNV-1a 64 of the bits of the 63 shape parameters (BodyShape::AsVector()
// order, little-endian IEEE doubles): stable across runs and machines.
std::uint64_t ShapeHash(const sq::BodyShape& shape);

struct TreeOpenOptions {
  std::optional<std::uint64_t> expected_shape_hash;
  bool allow_other_shape = false;  // accept a shape hash other than expected
  bool verify_checksums = true;    // of the sections (the header's is always verified)
};

class ExemplarTree {
 public:
  using OpenOptions = TreeOpenOptions;

  // mmap read-only; rejects with std::runtime_error naming the file and the
  // problem: wrong magic, unknown version, truncated file, section out of
  // bounds, checksum mismatch, invalid structure, or a shape hash other than
  // expected (unless allowed).
  static ExemplarTree Open(const std::filesystem::path& path, const OpenOptions& options = {});
  // In memory; throws std::invalid_argument if the data are not valid.
  static ExemplarTree FromData(TreeData data);
  // Atomic (temporary name in the same folder, then rename); throws
  // std::invalid_argument for invalid data, std::runtime_error for I/O.
  static void Write(const std::filesystem::path& path, const TreeData& data);

  ExemplarTree(ExemplarTree&& other) noexcept;
  ExemplarTree& operator=(ExemplarTree&& other) noexcept;
  ExemplarTree(const ExemplarTree&) = delete;
  ExemplarTree& operator=(const ExemplarTree&) = delete;
  ~ExemplarTree();  // unmaps

  int num_levels() const { return static_cast<int>(levels_.size()) - 1; }
  std::span<const TreeNode> nodes() const { return nodes_; }
  std::span<const TreeNode> level(int l) const;  // l = 1..L; throws std::out_of_range
  std::uint32_t level_begin(int l) const;        // l = 1..L+1 (L+1: number of nodes)
  std::span<const TreeNode> children(const TreeNode& n) const;
  std::span<const EdgePoint> points(const TreeNode& n) const;
  std::span<const std::uint64_t> poses(const TreeNode& leaf) const;
  // Node index of a node of this tree (a reference into nodes()).
  std::uint32_t index_of(const TreeNode& n) const;
  std::optional<std::uint32_t> FindLeaf(std::uint64_t pose_key) const;  // binary search in pose_to_leaf
  std::span<const std::uint64_t> leaf_pose_keys() const { return leaf_poses_; }
  std::span<const PoseLeaf> pose_to_leaf() const { return pose_to_leaf_; }
  std::span<const EdgePoint> all_points() const { return points_; }
  std::uint64_t num_poses() const { return leaf_poses_.size(); }
  const std::string& build_parameters_json() const { return build_parameters_json_; }
  std::uint64_t shape_hash() const { return shape_hash_; }
  std::uint64_t file_bytes() const { return map_bytes_; }  // 0 for in-memory trees

  // A copy of the contents (e.g. to modify and write again).
  TreeData ToData() const;

 private:
  ExemplarTree() = default;
  void Release() noexcept;

  std::unique_ptr<TreeData> owned_;  // in-memory trees
  void* map_ = nullptr;              // mapped trees
  std::uint64_t map_bytes_ = 0;
  std::string build_parameters_json_;
  std::uint64_t shape_hash_ = 0;
  std::span<const std::uint32_t> levels_;
  std::span<const TreeNode> nodes_;
  std::span<const EdgePoint> points_;
  std::span<const std::uint64_t> leaf_poses_;
  std::span<const PoseLeaf> pose_to_leaf_;
};

}  // namespace mvpose::exemplar
