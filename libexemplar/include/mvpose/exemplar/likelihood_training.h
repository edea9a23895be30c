// Learning the likelihoods of matching and pose selection from views with
// known truth (method/exemplar.md §6-7): per level, the chamfer scores of
// the nodes on the optimal path (target) and of the other evaluated nodes
// (non-target); for pose selection, the bi-directional score of the true
// leaf (target) and of the other matched leaves, per top-level ancestor
// (non-target). Thresholds tau_l are re-calibrated so that the true path
// survives on (1 - tau_quantile) of the training views.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "mvpose/exemplar/distributions.h"
#include "mvpose/exemplar/matcher.h"
#include "mvpose/exemplar/pose_selection.h"
#include "mvpose/exemplar/tree_file.h"

namespace mvpose::exemplar {

// One training view: its features and the truth in the view's exemplar
// frame (the ground-truth pose mapped with WorldPoseToExemplar and
// PoseSpace::Snap) and the scaled-image pixel of the true torso centre.
struct TrainingView {
  const ViewFeatures* features = nullptr;
  std::uint64_t true_key = 0;
  cv::Point true_location;
};

struct LikelihoodTrainingOptions {
  MatchOptions match;
  SelectionOptions selection;
  // Random off-path (node, location) samples per level and view for the
  // first estimate of the non-target densities.
  int random_samples_per_level = 400;
  // Second pass: off-path nodes evaluated by the traversal are kept (at
  // levels 3 and 4 with probability 1 / observe_every, deterministic by a
  // hash).
  int observe_every = 16;
  // Later passes repeat the second one with the thresholds just learned
  // while a traversal spends its evaluation budget (a permissive first
  // estimate makes the traversal visit most of the tree); at most this many
  // traversal passes in all.
  int max_traversal_passes = 3;
  // Evaluation budget per view and traversal pass (MatchOptions::
  // max_evaluations; 0 = none).
  std::int64_t max_evaluations_per_view = 4000000;
  // Off-path scores kept per view and level in a traversal pass.
  std::int64_t max_samples_per_view = 20000;
  // Pose-selection non-targets: a uniform sample of the leaf matches of
  // each view in the last traversal pass (the true leaf excluded), at most
  // this many.
  int max_selection_samples_per_view = 1000;
  std::int64_t max_samples_per_density = 200000;
  // tau_l = this quantile of the true path's level-l posterior.
  double tau_quantile = 0.02;
  int min_samples_per_top = 40;  // fewer: the top node uses the pooled non-target
  int histogram_bins = 60;
  std::uint32_t seed = 1;
  bool IsValid(std::string* why = nullptr) const;
};

struct LikelihoodTrainingReport {
  int views = 0;
  int views_skipped = 0;  // true pose not in the tree
  std::array<std::int64_t, kTreeLevels> target_samples{}, nontarget_samples{};
  std::array<double, kTreeLevels> tau{};
  std::int64_t selection_target_samples = 0, selection_nontarget_samples = 0;
  int tops_with_own_nontarget = 0;
  // With the final likelihoods: views whose true leaf is among the leaf
  // matches within 2 px of the true location, and the mean rank of the true
  // leaf among the matches.
  int true_leaf_found = 0;
  double mean_true_leaf_rank = 0;
  double mean_leaf_matches = 0;
  int traversal_passes = 0;
  // Views whose traversal spent its evaluation budget in the last pass.
  int views_over_budget = 0;
  double seconds = 0;
  std::string ToString() const;
};

// Parents of every node (level-1 nodes: UINT32_MAX).
std::vector<std::uint32_t> ParentIndex(const ExemplarTree& tree);

// The optimal path of a true leaf at a true pixel: node and grid location
// per level, consistent with the traversal's grid (MatchView).
struct TruePath {
  std::array<std::uint32_t, kTreeLevels> node{};
  std::array<cv::Point, kTreeLevels> location{};
};
TruePath PathOf(const ExemplarTree& tree, const std::vector<std::uint32_t>& parents,
                std::uint32_t leaf, const cv::Point& true_location, const ViewFeatures& view,
                const MatchOptions& options);

// Learns every density matching and pose selection need; the result holds
// MatchLikelihoods and SelectionLikelihoods (AddTo) plus provenance.
// `progress` (optional) is called with a stage name ("matching: random
// non-targets", "matching: traversal pass K", "selection scores", "match
// statistics") and the views (or matches) done of the total.
using TrainingProgressFn = std::function<void(const std::string& stage, int done, int total)>;
DensitySet TrainLikelihoods(const ExemplarTree& tree, const std::vector<TrainingView>& views,
                            const LikelihoodTrainingOptions& options,
                            LikelihoodTrainingReport* report = nullptr, const TrainingProgressFn& progress = {});

}  // namespace mvpose::exemplar
