// Hierarchical Bayesian matching of one view against the exemplar tree
// (method/exemplar.md §6): coarse to fine over the tree levels and the
// image grid gamma_l, pruned by the recursive posterior (E5)-(E7) against
// per-level thresholds tau_l, then non-maximum suppression per leaf.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "mvpose/exemplar/chamfer.h"
#include "mvpose/exemplar/distributions.h"
#include "mvpose/exemplar/features.h"
#include "mvpose/exemplar/tree_file.h"

namespace mvpose::exemplar {

inline constexpr int kTreeLevels = 4;

// One view of one person at the exemplar scale: scene edges, their oriented
// DT, and where the exemplar origin (the torso centre) may lie.
struct ViewFeatures {
  EdgeMap edges;
  OrientedDistanceTransform dt;
  // Over edges.roi: non-zero where a match location is allowed (the
  // person's foreground); empty = everywhere in the roi.
  cv::Mat1b location_mask;

  bool LocationAllowed(int x, int y) const;
};

// Builds ViewFeatures from a crop of the scaled image (image, foreground
// and roi as in ExtractEdges); the location mask is the (undilated)
// foreground.
ViewFeatures ComputeViewFeatures(const cv::Mat& image, const cv::Mat& foreground,
                                 const cv::Rect& roi, const FeatureOptions& options);

// The learned parts of matching: per level l = 1..L the densities of O_l on
// the optimal path (target) and off it (non-target), and the thresholds
// tau_l on the posterior. Stored in a DensitySet as "match.l<l>.target",
// "match.l<l>.nontarget" and the provenance entry "match.tau".
struct MatchLikelihoods {
  std::array<Density, kTreeLevels> target{};
  std::array<Density, kTreeLevels> nontarget{};
  std::array<double, kTreeLevels> tau{0.01, 0.016, 0.02, 0.024};  // the reference's values
  // Non-increasing log ratios of target to non-target (BuildRatios); empty
  // = the raw density ratio.
  std::array<MonotoneLogRatio, kTreeLevels> ratio{};

  void BuildRatios();

  static bool PresentIn(const DensitySet& set);
  static MatchLikelihoods FromDensitySet(const DensitySet& set);  // throws naming what is missing
  void AddTo(DensitySet* set) const;
};

struct MatchOptions {
  std::array<int, kTreeLevels> grid_steps = {6, 3, 1, 1};  // gamma_l, pixels
  // sigma_l; all zero = the tree's own (its build parameters).
  std::array<int, kTreeLevels> subsample = {0, 0, 0, 0};
  int nms_pixels = 2;  // u_PosHyp
  // Without likelihoods (an untrained tree) a node passes if its chamfer
  // score O_l is at most this (pixels) — a documented fallback, not the method.
  std::array<float, kTreeLevels> chamfer_fallback = {9.f, 8.f, 7.f, 6.f};
  // Safety cap on leaf matches kept after NMS (0 = no cap).
  int max_leaf_matches = 0;
  // NMS above the leaves (an extension; false = the method): the passed
  // level L-1 nodes get the same NMS as the leaves (per node, nms_pixels)
  // before their children are evaluated, so that a leaf is evaluated at the
  // kept locations of its parent only rather than at every location where
  // the parent passed, most of which the leaf NMS would drop again.
  bool nms_above_leaves = false;
  // Safety budget of node evaluations per view (0 = none, the method). Once
  // it is spent no further node is evaluated; the (root, level-1 node) pairs
  // are then visited in a fixed pseudo-random order, so that what was
  // evaluated is an even sample of the image rather than its top rows.
  // MatchStats::budget_exhausted tells when it bound.
  std::int64_t max_evaluations = 0;

  bool IsValid(std::string* why = nullptr) const;
};

struct LeafMatch {
  std::uint32_t leaf = 0;  // node index
  int x = 0, y = 0;        // scaled-image pixel of the exemplar origin
  float chamfer = 0;       // O_L = d_uni at the leaf
  double log_posterior = 0;  // log p(s+_L | O_1:L) (0 in the fallback mode)
};

struct MatchStats {
  std::array<std::int64_t, kTreeLevels> evaluated{};
  std::array<std::int64_t, kTreeLevels> passed{};
  std::int64_t root_locations = 0;
  std::int64_t parents_after_nms = 0;  // level L-1 nodes expanded (nms_above_leaves), else 0
  std::int64_t leaf_matches_before_nms = 0;
  std::int64_t leaf_matches = 0;
  std::int64_t poses = 0;  // sum of |Pi_s| over the kept leaf matches
  bool budget_exhausted = false;  // MatchOptions::max_evaluations was reached
  double seconds = 0;
  // Sums counts and seconds (budget_exhausted: any); a run's total over views and frames.
  MatchStats& operator+=(const MatchStats& o);
  std::string ToString() const;
};

// Called for every evaluated (node, location) with its score and log
// posterior (training); may be called concurrently from several threads.
using MatchObserver =
    std::function<void(int level, std::uint32_t node, int x, int y, float chamfer, double log_posterior)>;

// The root grid: locations roi.x + k * gamma_1 (and likewise in y) inside
// the roi whose location mask is set.
std::vector<cv::Point> RootLocations(const ViewFeatures& view, int grid_step);
// Offsets of the children's locations at the next level: multiples of
// `child_step` in (-step / 2, step / 2] (a partition of the image plane).
std::vector<int> ChildOffsets(int step, int child_step);

// Matches one view. `likelihoods` null = the chamfer fallback. Leaf matches
// sorted by decreasing log posterior (fallback: increasing chamfer), after
// NMS per leaf. Parallel over root (node, location) pairs.
std::vector<LeafMatch> MatchView(const ExemplarTree& tree, const ViewFeatures& view,
                                 const MatchLikelihoods* likelihoods, const MatchOptions& options,
                                 MatchStats* stats = nullptr, const MatchObserver& observer = {});

// sigma_l as used: options.subsample where set, else the tree's build
// parameters (3, 2, 1, 1 for a tree without them).
std::array<int, kTreeLevels> LevelSubsample(const ExemplarTree& tree, const MatchOptions& options);

// d_uni of every node of `tree` against `dt` (set index = node index), the
// points of a level-l node subsampled by subsample[l - 1]: what the
// traversal looks up.
ChamferTable TreeChamferTable(const ExemplarTree& tree, const std::array<int, kTreeLevels>& subsample,
                              const OrientedDistanceTransform& dt);

// The terms of the level-l posterior (E5)-(E7) that depend on the parent's
// posterior and rho only: computed once for all the children of a node.
struct PosteriorPrior {
  int level = 1;
  double add = 0, subtract = 0;  // log alpha = (log ratio + add) - subtract (level 1: add + log ratio)
  static PosteriorPrior Of(int level, double parent_log_posterior, double rho);
};
// LogPosterior(level, chamfer, parent, rho, likelihoods) with
// prior = PosteriorPrior::Of(level, parent, rho): the same value.
double LogPosterior(const PosteriorPrior& prior, float chamfer, const MatchLikelihoods& likelihoods);

// Log of the level-l posterior (E5)-(E7) given the score, the parent's
// posterior and the transition prior rho = p(s+_l | s+_{l-1}) (level 1:
// the prior p(s+_1)). Exposed for tests and training.
double LogPosterior(int level, float chamfer, double parent_log_posterior, double rho,
                    const MatchLikelihoods& likelihoods);

}  // namespace mvpose::exemplar
