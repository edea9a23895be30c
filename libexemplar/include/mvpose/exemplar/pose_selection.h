// 3D candidate pose selection (method/exemplar.md §7): every leaf match is
// re-scored with the bi-directional chamfer distance (E3), its poses get the
// posterior (E8) that divides by |Pi_s|, candidates of all views are pooled,
// ranked, suppressed by the pose distance d_x (u_PosSel) and truncated
// (K_PosSel).
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

#include "mvpose/exemplar/distributions.h"
#include "mvpose/exemplar/matcher.h"
#include "mvpose/exemplar/pose_space.h"
#include "mvpose/exemplar/tree_file.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/kinematics.h"

namespace mvpose::exemplar {

// Lazily computed, cached DTs of the tree's leaf exemplars (for the reverse
// chamfer term). Thread-safe: a leaf asked for by several threads at once is
// built once.
//
// The cache can be bounded (max_bytes > 0): when a new DT takes the bytes of
// the cached channels above the bound, the least recently used DTs are
// dropped until the cache holds at most 3/4 of it, and a dropped DT is
// rebuilt, identical, when it is asked for again. A DT handed out stays
// valid while its holder keeps the pointer, so the memory in use can exceed
// the bound by the DTs that threads hold at that moment (one or two each).
// All leaves of the default tree take about 4.8 GiB (docs/performance.md).
class LeafDistanceTransforms {
 public:
  LeafDistanceTransforms(const ExemplarTree& tree, int orientation_bins, int tolerance_bins,
                         float truncation, int margin, std::int64_t max_bytes = 0);
  ~LeafDistanceTransforms();
  LeafDistanceTransforms(const LeafDistanceTransforms&) = delete;
  LeafDistanceTransforms& operator=(const LeafDistanceTransforms&) = delete;

  // Throws std::out_of_range for a node that is not a leaf.
  std::shared_ptr<const OrientedDistanceTransform> Get(std::uint32_t node) const;

  // The bound in bytes (0 = none); may be changed at any time, from any
  // thread (a lower bound takes effect at the next DT built).
  void set_max_bytes(std::int64_t max_bytes);
  // The default bound: a quarter of the machine's physical memory (0, no
  // bound, where it cannot be read).
  static std::int64_t DefaultMaxBytes();
  std::int64_t max_bytes() const { return max_bytes_.load(); }
  // DTs built so far (a rebuilt one counts again), dropped so far, and the
  // bytes of the channels the cache holds now (and at most, so far).
  std::int64_t built() const { return built_.load(); }
  std::int64_t dropped() const { return dropped_.load(); }
  std::int64_t bytes() const { return bytes_.load(); }
  std::int64_t peak_bytes() const { return peak_bytes_.load(); }
  std::int64_t num_leaves() const { return static_cast<std::int64_t>(num_leaves_); }

 private:
  struct Slot;
  void Shrink() const;

  const ExemplarTree& tree_;
  int bins_, tolerance_, margin_;
  float truncation_;
  std::uint32_t first_leaf_;
  std::size_t num_leaves_;
  std::unique_ptr<Slot[]> slots_;
  mutable std::mutex shrink_mutex_;
  mutable std::atomic<std::uint64_t> clock_{0};
  std::atomic<std::int64_t> max_bytes_{0};
  mutable std::atomic<std::int64_t> built_{0}, dropped_{0}, bytes_{0}, peak_bytes_{0};
};

// Target p(O | s+) (one log-normal over all exemplars) and non-target
// p(O | s-) per top-level ancestor, with a pooled fallback for ancestors
// without enough training samples. Stored as "select.target",
// "select.nontarget", "select.nontarget.top<k>".
struct SelectionLikelihoods {
  Density target;
  Density nontarget_pooled;
  std::vector<std::optional<Density>> nontarget_by_top;  // index = top-level node
  // Non-increasing log ratios (BuildRatios): pooled and per top node.
  MonotoneLogRatio ratio_pooled;
  std::vector<MonotoneLogRatio> ratio_by_top;

  const Density& NonTarget(int top) const;
  void BuildRatios();
  // log p(O|s+) - log p(O|s-) of a leaf under top-level node `top`.
  double LogRatio(int top, double o) const;
  static bool PresentIn(const DensitySet& set);
  static SelectionLikelihoods FromDensitySet(const DensitySet& set, int num_top_nodes);
  void AddTo(DensitySet* set) const;
};

struct SelectionOptions {
  float crop_pixels = 10.f;        // reverse-term crop (exemplar.md §4)
  double nms_distance = 0.0125;    // u_PosSel, metres (d_x)
  int max_candidates = 30000;      // K_PosSel
  bool IsValid(std::string* why = nullptr) const;
};

// A 3D pose candidate of one view: a pose of a matched leaf.
struct PoseCandidate {
  std::uint64_t key = 0;   // pose-space key (exemplar frame)
  std::uint32_t leaf = 0;  // node index
  int view = 0;
  int x = 0, y = 0;        // scaled-image pixel of the match (exemplar origin)
  float chamfer_bi = 0;    // (E3) of the leaf at (x, y)
  double log_posterior = 0;  // log of (E8)
};

// Leaf matches of one view -> its pose candidates, with (E3) and (E8).
// Without likelihoods the score is -chamfer_bi - log |Pi_s| (a documented
// fallback that keeps the implicit viewpoint selection).
std::vector<PoseCandidate> ScoreLeafMatches(const ExemplarTree& tree, const ViewFeatures& view,
                                            int view_index, const std::vector<LeafMatch>& matches,
                                            const LeafDistanceTransforms& leaf_dts,
                                            const SelectionLikelihoods* likelihoods,
                                            const SelectionOptions& options);

// log (E8) of the poses of `leaf` for a bi-directional score; without
// likelihoods -chamfer_bi - log |Pi_s| (the documented fallback).
double LeafPoseLogPosterior(const ExemplarTree& tree, std::uint32_t leaf, double chamfer_bi,
                            const SelectionLikelihoods* likelihoods);

// An upper bound of LeafPoseLogPosterior from the forward term of d_bi
// alone (d_bi = forward + reverse with reverse >= 0, and the score does not
// increase with d_bi), a little above it so that rounding cannot put it
// below; +infinity for likelihoods without their monotone ratios
// (SelectionLikelihoods::BuildRatios), where no bound holds.
double LeafPoseLogPosteriorBound(const ExemplarTree& tree, std::uint32_t leaf, double forward,
                                 const SelectionLikelihoods* likelihoods);

// (E8) in logs: log p(O|s+) - log(p(O|s+) |Pi_s| + p(O|s-) (|Pi| - |Pi_s|)).
double LogPosePosterior(double log_target, double log_nontarget, double leaf_poses, double all_poses);
// The same from the log ratio r = log p(O|s+) - log p(O|s-).
double LogPosePosteriorFromRatio(double log_ratio, double leaf_poses, double all_poses);

using PoseLocations = std::array<Eigen::Vector3d, sq::kNumLocations>;

// Incremental single-pass NMS: items are offered in decreasing score; an
// item is kept unless a kept item's mean location distance (Q10) is below
// `radius` (0 = keep everything). Kept items are hashed by the cell of one
// location, so an offer looks at 27 cells, not at every kept item.
class PoseSuppressor {
 public:
  explicit PoseSuppressor(double radius);
  // Keeps the item (and returns true) unless a kept one is within radius.
  bool Offer(const PoseLocations& locations);
  int kept() const { return static_cast<int>(kept_.size()); }

 private:
  struct CellHash {
    std::size_t operator()(const std::array<std::int64_t, 3>& k) const;
  };
  std::array<std::int64_t, 3> CellOf(const Eigen::Vector3d& p) const;
  double radius_, cell_;
  std::vector<PoseLocations> kept_;
  std::unordered_map<std::array<std::int64_t, 3>, std::vector<int>, CellHash> grid_;
};

// Single-pass NMS on items already sorted by decreasing score (with
// PoseSuppressor). `locations[i]` holds the 8 locations of item i. Returns
// the kept indices (at most max_keep; 0 = no limit).
std::vector<int> SuppressByPoseDistance(const std::vector<PoseLocations>& locations, double radius, int max_keep);

// Pools the candidates of all views, ranks them by (E8), suppresses by d_x
// in a world-aligned, root-centred frame and truncates. `embed` maps a
// candidate to its world-aligned pose with the root at the origin (the
// caller knows the cameras: exemplar.md §7, "our choice").
std::vector<PoseCandidate> SelectPoses(std::vector<PoseCandidate> candidates, const sq::BodyShape& shape,
                                       const std::function<sq::UpperBodyPose(const PoseCandidate&)>& embed,
                                       const SelectionOptions& options);

// One view's leaf matches (MatchView) for SelectFromLeafMatches.
struct ViewLeafMatches {
  const ViewFeatures* view = nullptr;
  int view_index = 0;
  const std::vector<LeafMatch>* matches = nullptr;
};

struct SelectionStats {
  std::int64_t leaf_matches = 0;  // offered, over all views
  std::int64_t scored = 0;        // of them, with the bi-directional score (E3) computed
  std::int64_t embedded = 0;      // pose candidates placed and offered to the NMS
  std::int64_t poses = 0;         // pose candidates of all leaf matches (what SelectPoses would sort)
  SelectionStats& operator+=(const SelectionStats& o);
};

// The same result as SelectPoses on the pooled ScoreLeafMatches of every
// view (same candidates, same order, ties included), without expanding
// every matched leaf into its poses: leaf matches are ranked in a heap,
// first by an upper bound of (E8) from the forward chamfer term alone (the
// reverse term is >= 0 and the log ratio does not increase), and get the
// full score (E3) only when the bound reaches the top; poses are placed
// and suppressed in rank order until K_PosSel are kept. The cost then
// follows K_PosSel, not the number of leaf matches.
std::vector<PoseCandidate> SelectFromLeafMatches(const ExemplarTree& tree, const std::vector<ViewLeafMatches>& views,
                                                 const LeafDistanceTransforms& leaf_dts,
                                                 const SelectionLikelihoods* likelihoods, const sq::BodyShape& shape,
                                                 const std::function<sq::UpperBodyPose(const PoseCandidate&)>& embed,
                                                 const SelectionOptions& options, SelectionStats* stats = nullptr);

}  // namespace mvpose::exemplar
