// The hybrid exemplar tree (method/exemplar.md §5): the top levels are
// clustered on appearance from a coarse set of N* exemplars, every allowable
// pose is assigned to its nearest level-L* prototype, and each prototype's
// assigned exemplars are clustered into the last level, whose nodes (the
// leaves) point to their 3D pose sets.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "mvpose/exemplar/exemplar_renderer.h"
#include "mvpose/exemplar/features.h"
#include "mvpose/exemplar/pose_space.h"
#include "mvpose/exemplar/tree_file.h"
#include "mvpose/sq/body.h"

namespace mvpose::exemplar {

struct TreeBuildOptions {
  std::string preset = "default";
  PoseSpaceOptions pose_space = PoseSpaceOptions::Preset("default");
  ExemplarViewOptions view;
  // DT settings of the exemplars' own distance transforms (clustering and
  // the reverse chamfer term); the orientation bins are view.orientation_bins.
  int orientation_tolerance_bins = 1;
  float dt_truncation = 30.f;
  int dt_margin = 12;  // pixels around an exemplar's bounding box

  // N*: coarse exemplars that form level L* (exemplar.md: about 20000).
  int top_exemplars = 2000;
  int branching = 10;      // B, levels 1 .. L*
  // Exemplars per leaf group when a level-L* prototype's assigned exemplars
  // are clustered into leaves (the reference: 15e6 / 150000 = 100).
  int leaf_group_size = 12;
  // Group-size bounds of the partitional clustering, as fractions of the
  // target group size (exemplar.md open point 3: not given).
  double min_group_fraction = 0.3;
  double max_group_fraction = 3.0;
  // Assignment by the forward chamfer d_uni(exemplar, prototype): every
  // prototype is scored on every `screen_stride`-th point, the best
  // `screen_candidates` on all points (0 = all points for all prototypes).
  int screen_stride = 3;
  int screen_candidates = 24;
  // > 0: assignment first picks the best `screen_groups` level-2 groups
  // (the coarse exemplars clustered as levels 2-1 are) and compares only
  // with their level-3 members — coarse to fine, about 10x fewer
  // comparisons for N* = 2000; 0 = every level-3 prototype (brute force,
  // exemplar.md §5 step 2).
  int screen_groups = 8;
  // Rendered exemplars are kept between the assignment and the sub-tree
  // pass up to this many (about 1.5 kB each); more are rendered twice.
  std::int64_t max_cached_exemplars = 3000000;
  // sigma_l: edge-point sub-sampling per level 1..L (stored with the tree,
  // used by matching).
  std::array<int, 4> subsample = {3, 2, 1, 1};
  int clustering_iterations = 15;
  std::uint32_t seed = 1;
  int threads = 0;  // 0 = all cores

  // "tiny" (~1e4 poses, for tests), "default" (the demo), "reference"
  // (Table A.1 exactly; far too large to build on one machine).
  static TreeBuildOptions Preset(const std::string& name);
  bool IsValid(std::string* why = nullptr) const;
  // The build parameters recorded in the tree file (JSON object text).
  std::string ToJson() const;
  static TreeBuildOptions FromJson(std::string_view text, std::string_view source);
};

struct TreeBuildReport {
  PoseSpace::Report pose_space;
  std::array<std::int64_t, 4> nodes_per_level{};
  std::int64_t poses = 0;
  std::int64_t removed_empty_prototypes = 0;
  std::int64_t replaced_prototypes = 0;
  double mean_poses_per_leaf = 0;
  double seconds_enumerate = 0, seconds_top = 0, seconds_assign = 0, seconds_subtrees = 0,
         seconds_total = 0;
  std::string ToString() const;
};

// Stage label, done, total; may be called from worker threads (one call at
// a time).
using BuildProgress = std::function<void(const std::string&, std::int64_t, std::int64_t)>;

// Builds the tree of `shape` (throws std::invalid_argument for invalid
// options). Deterministic for given options, independent of the thread count.
TreeData BuildTree(const sq::BodyShape& shape, const TreeBuildOptions& options,
                   TreeBuildReport* report = nullptr, const BuildProgress& progress = {});

// The options a tree was built with (from its build parameters).
TreeBuildOptions BuildOptionsOf(const ExemplarTree& tree);

}  // namespace mvpose::exemplar
