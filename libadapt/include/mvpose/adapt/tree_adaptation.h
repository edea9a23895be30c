// Adaptation of an exemplar tree to a new body shape without rebuilding it
// (method/adapt.md §C, after Belongie et al. 2002): the exemplars of the
// upper levels, down to the warp level, are re-rendered with the new shape;
// for every node of the warp level, 60 points sampled along the old and the
// new outline are matched by their shape contexts (log-polar histograms, 5
// log-r x 12 theta bins, chi-squared cost (C1)) and an optimal assignment, a
// regularised thin-plate spline (C2)-(C4) maps the old points onto the new
// ones, and that warp is applied to the exemplars of all its descendants.
// The reference re-rendered its levels 1-2 (200 + 2,000 exemplars) and
// warped the 170,000 below; the level of this project's trees with about
// 2,000 nodes is the one above the leaves (the default tree: 2,282 level-3
// nodes over 17,649 leaves), which is therefore the default warp level.
// The tree structure, the pose keys and the build parameters are kept; the
// shape hash becomes the new shape's.
#pragma once

#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mvpose/exemplar/edge_point.h"
#include "mvpose/exemplar/tree_file.h"
#include "mvpose/sq/body.h"

namespace mvpose::adapt {

struct ShapeContextOptions {
  int points = 60;          // samples per outline
  int radial_bins = 5;      // log r, from inner_radius to outer_radius
  int angular_bins = 12;    // theta
  // Radii relative to the mean distance between the samples (Belongie et al.).
  double inner_radius = 0.125;
  double outer_radius = 2.0;
  // TPS regularisation lambda = alpha^2 * lambda0, alpha = the mean distance
  // between the source samples (method/adapt.md (C4)).
  double lambda0 = 1.0;
  // chi-squared cost of leaving a sample unmatched when the two outlines
  // have different numbers of samples.
  double dummy_cost = 0.25;

  bool IsValid(std::string* why = nullptr) const;
};

// `count` points spread evenly along `points` (in their order; an
// exemplar's points are in contour order); all of them if there are fewer.
std::vector<Eigen::Vector2d> SampleOutline(std::span<const exemplar::EdgePoint> points, int count);

// Row i: the normalised shape context of sample i (radial_bins *
// angular_bins bins, summing to 1 unless the sample has no neighbours in
// range).
Eigen::MatrixXd ShapeContexts(const std::vector<Eigen::Vector2d>& samples, const ShapeContextOptions& options);

// (C1): C_ij = 1/2 sum_k (a_ik - b_jk)^2 / (a_ik + b_jk), empty bins skipped.
Eigen::MatrixXd ChiSquaredCosts(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b);

// Minimum-cost assignment of rows to columns of a rectangular cost matrix
// (Hungarian algorithm, O(n^3)): result[i] is the column of row i, or -1 if
// the row is unassigned (more rows than columns).
std::vector<int> OptimalAssignment(const Eigen::MatrixXd& cost);

// The thin-plate spline (C2)-(C4) from `source` to `target` points.
class ThinPlateSpline {
 public:
  ThinPlateSpline() = default;  // the identity
  // Throws std::invalid_argument for fewer than 3 pairs or unequal sizes.
  ThinPlateSpline(const std::vector<Eigen::Vector2d>& source, const std::vector<Eigen::Vector2d>& target,
                  double lambda);
  Eigen::Vector2d operator()(const Eigen::Vector2d& p) const;
  // T(p) and its Jacobian d T / d p (closed form: dU/dp = 2 (log r^2 + 1) (p - p_i)).
  Eigen::Vector2d Evaluate(const Eigen::Vector2d& p, Eigen::Matrix2d* jacobian) const;
  Eigen::Matrix2d Jacobian(const Eigen::Vector2d& p) const;
  bool identity() const { return source_.empty(); }

 private:
  std::vector<Eigen::Vector2d> source_;
  Eigen::MatrixX2d w_;   // n x 2 kernel weights
  Eigen::Matrix<double, 3, 2> a_ = Eigen::Matrix<double, 3, 2>::Zero();  // affine part: 1, x, y
};

// The warp from one outline to another: samples, shape contexts,
// assignment, and the TPS fitted to the matched pairs.
ThinPlateSpline FitOutlineWarp(std::span<const exemplar::EdgePoint> from, std::span<const exemplar::EdgePoint> to,
                               const ShapeContextOptions& options = {});

// Warped edge points: positions through the warp (rounded), orientation bins
// turned by its Jacobian (a gradient transforms with J^-T); duplicates
// dropped, the order kept.
std::vector<exemplar::EdgePoint> WarpPoints(std::span<const exemplar::EdgePoint> points, const ThinPlateSpline& warp,
                                  int orientation_bins);

// Symmetric mean nearest-neighbour distance between two point sets
// (pixels; positions only): the chamfer error of an adapted exemplar.
double SymmetricChamfer(std::span<const exemplar::EdgePoint> a, std::span<const exemplar::EdgePoint> b);

struct TreeAdaptationOptions {
  // kWarp: the method's shape-context + TPS warps below the warp level.
  // kRerender: every exemplar of the tree re-rendered with the new shape
  // (exact; the clustering stays the generic shape's). The reference's GPU
  // renderer made this 30x slower than warping; the ray caster here renders
  // about as fast as the warps are fitted and applied (docs/adaptation.md).
  enum class Method { kWarp, kRerender } method = Method::kWarp;
  ShapeContextOptions shape_context;
  // Levels 1..warp_level are re-rendered, the warps fitted at warp_level
  // (1 <= warp_level < L); 0 = L - 1, the level above the leaves.
  int warp_level = 0;
  int threads = 0;  // 0 = all cores
  // Nodes below the warp level re-rendered with the new shape to measure
  // the chamfer error of the warped and of the unadapted exemplars (0 = no
  // check).
  int check_nodes = 200;
  std::uint32_t seed = 1;  // which nodes are checked
};

struct TreeAdaptationReport {
  int warp_level = 0;
  int rerendered = 0;       // exemplars of levels 1..warp_level rendered with the new shape
  int warped = 0;           // exemplars below the warp level warped
  int warps = 0;            // warps fitted (nodes of the warp level)
  double seconds = 0;       // adaptation, without the check
  double render_seconds = 0, warp_seconds = 0;  // its two parts
  int checked = 0;
  double chamfer_adapted = 0;    // mean SymmetricChamfer(warped, re-rendered), pixels
  double chamfer_unadapted = 0;  // mean SymmetricChamfer(old, re-rendered), pixels
  double check_seconds = 0;
  std::string ToString() const;
};

using TreeAdaptationProgress = std::function<void(const std::string& stage, int done, int total)>;

// The tree adapted to `shape`. Throws std::invalid_argument for invalid
// options or shape, a warp level outside 1..L-1, or a tree with fewer than
// 2 levels.
exemplar::TreeData AdaptTree(const exemplar::ExemplarTree& tree, const sq::BodyShape& shape, const TreeAdaptationOptions& options = {},
                   TreeAdaptationReport* report = nullptr, const TreeAdaptationProgress& progress = {});

}  // namespace mvpose::adapt
