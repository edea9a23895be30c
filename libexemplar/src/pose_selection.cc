#include "mvpose/exemplar/pose_selection.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <unordered_map>

#include <tbb/parallel_for.h>

#include "mvpose/exemplar/chamfer.h"

namespace mvpose::exemplar {

LeafDistanceTransforms::LeafDistanceTransforms(const ExemplarTree& tree, int orientation_bins,
                                               int tolerance_bins, float truncation, int margin)
    : tree_(tree),
      bins_(orientation_bins),
      tolerance_(tolerance_bins),
      margin_(margin),
      truncation_(truncation),
      first_leaf_(tree.level_begin(tree.num_levels())) {
  const std::size_t n = tree.nodes().size() - first_leaf_;
  cache_.resize(n);
  once_ = std::make_unique<std::once_flag[]>(n);
}

const OrientedDistanceTransform& LeafDistanceTransforms::Get(std::uint32_t node) const {
  if (node < first_leaf_ || node >= tree_.nodes().size())
    throw std::out_of_range("LeafDistanceTransforms: node " + std::to_string(node) + " is not a leaf");
  const std::size_t i = node - first_leaf_;
  std::call_once(once_[i], [&] {
    cache_[i] = std::make_unique<OrientedDistanceTransform>(ExemplarDistanceTransform(
        tree_.points(tree_.nodes()[node]), bins_, tolerance_, truncation_, margin_));
  });
  return *cache_[i];
}

const Density& SelectionLikelihoods::NonTarget(int top) const {
  if (top >= 0 && top < static_cast<int>(nontarget_by_top.size()) && nontarget_by_top[top])
    return *nontarget_by_top[top];
  return nontarget_pooled;
}

void SelectionLikelihoods::BuildRatios() {
  ratio_pooled = MonotoneLogRatio(target, nontarget_pooled);
  ratio_by_top.assign(nontarget_by_top.size(), MonotoneLogRatio());
  for (std::size_t k = 0; k < nontarget_by_top.size(); ++k)
    if (nontarget_by_top[k]) ratio_by_top[k] = MonotoneLogRatio(target, *nontarget_by_top[k]);
}

double SelectionLikelihoods::LogRatio(int top, double o) const {
  if (top >= 0 && top < static_cast<int>(ratio_by_top.size()) && !ratio_by_top[top].empty())
    return ratio_by_top[top](o);
  if (!ratio_pooled.empty()) return ratio_pooled(o);
  return target.LogPdf(o) - NonTarget(top).LogPdf(o);
}

bool SelectionLikelihoods::PresentIn(const DensitySet& set) {
  return set.Find("select.target") && set.Find("select.nontarget");
}

SelectionLikelihoods SelectionLikelihoods::FromDensitySet(const DensitySet& set, int num_top_nodes) {
  SelectionLikelihoods s;
  s.target = set.Get("select.target");
  s.nontarget_pooled = set.Get("select.nontarget");
  s.nontarget_by_top.resize(static_cast<std::size_t>(std::max(0, num_top_nodes)));
  for (int k = 0; k < num_top_nodes; ++k)
    if (const Density* d = set.Find("select.nontarget.top" + std::to_string(k))) s.nontarget_by_top[k] = *d;
  s.BuildRatios();
  return s;
}

void SelectionLikelihoods::AddTo(DensitySet* set) const {
  set->Set("select.target", target);
  set->Set("select.nontarget", nontarget_pooled);
  for (std::size_t k = 0; k < nontarget_by_top.size(); ++k)
    if (nontarget_by_top[k]) set->Set("select.nontarget.top" + std::to_string(k), *nontarget_by_top[k]);
}

bool SelectionOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (!(crop_pixels >= 0) || !std::isfinite(crop_pixels)) return fail("crop_pixels must be >= 0");
  if (!(nms_distance >= 0) || !std::isfinite(nms_distance)) return fail("nms_distance must be >= 0");
  if (max_candidates < 0) return fail("max_candidates must be >= 0");
  return true;
}

double LogPosePosterior(double log_target, double log_nontarget, double leaf_poses, double all_poses) {
  // log(a + b) with a = p+ |Pi_s|, b = p- (|Pi| - |Pi_s|), computed stably.
  const double la = log_target + std::log(leaf_poses);
  const double rest = std::max(all_poses - leaf_poses, 0.0);
  if (rest <= 0) return log_target - la;
  const double lb = log_nontarget + std::log(rest);
  const double hi = std::max(la, lb);
  const double log_sum = hi + std::log(std::exp(la - hi) + std::exp(lb - hi));
  return log_target - log_sum;
}

double LeafPoseLogPosterior(const ExemplarTree& tree, std::uint32_t leaf_index, double chamfer_bi,
                            const SelectionLikelihoods* likelihoods) {
  const TreeNode& leaf = tree.nodes()[leaf_index];
  const double o = std::max(1e-3, chamfer_bi);
  if (!likelihoods)
    return -o - std::log(static_cast<double>(std::max<std::uint32_t>(1, leaf.num_poses)));
  return LogPosePosteriorFromRatio(likelihoods->LogRatio(leaf.top, o), static_cast<double>(leaf.num_poses),
                                   static_cast<double>(tree.num_poses()));
}

double LogPosePosteriorFromRatio(double log_ratio, double leaf_poses, double all_poses) {
  // p+ / (p+ n + p- m) = 1 / (n + m exp(-r)).
  const double rest = std::max(all_poses - leaf_poses, 0.0);
  const double a = std::log(leaf_poses);
  if (rest <= 0) return -a;
  const double b = std::log(rest) - log_ratio;
  const double hi = std::max(a, b);
  return -(hi + std::log(std::exp(a - hi) + std::exp(b - hi)));
}

std::vector<PoseCandidate> ScoreLeafMatches(const ExemplarTree& tree, const ViewFeatures& view,
                                            int view_index, const std::vector<LeafMatch>& matches,
                                            const LeafDistanceTransforms& leaf_dts,
                                            const SelectionLikelihoods* likelihoods,
                                            const SelectionOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("selection options: " + why);
  std::vector<float> scores(matches.size());
  tbb::parallel_for(std::size_t{0}, matches.size(), [&](std::size_t i) {
    const LeafMatch& m = matches[i];
    const TreeNode& leaf = tree.nodes()[m.leaf];
    scores[i] = ChamferBi(tree.points(leaf), leaf_dts.Get(m.leaf), m.x, m.y, view.edges, view.dt,
                          options.crop_pixels)
                    .total();
  });
  std::vector<PoseCandidate> out;
  for (std::size_t i = 0; i < matches.size(); ++i) {
    const LeafMatch& m = matches[i];
    const TreeNode& leaf = tree.nodes()[m.leaf];
    const double log_post = LeafPoseLogPosterior(tree, m.leaf, scores[i], likelihoods);
    for (std::uint64_t key : tree.poses(leaf)) {
      PoseCandidate c;
      c.key = key;
      c.leaf = m.leaf;
      c.view = view_index;
      c.x = m.x;
      c.y = m.y;
      c.chamfer_bi = scores[i];
      c.log_posterior = log_post;
      out.push_back(c);
    }
  }
  return out;
}

std::vector<int> SuppressByPoseDistance(
    const std::vector<std::array<Eigen::Vector3d, sq::kNumLocations>>& locations, double radius,
    int max_keep) {
  std::vector<int> kept;
  if (locations.empty()) return kept;
  // d_x < r implies every location is within |B| r; hash kept items by the
  // cell of one location (the left wrist, the one that moves most) with
  // cells of that size, so that only the 27 neighbouring cells can hold a
  // neighbour.
  const double cell = std::max(radius * sq::kNumLocations, 1e-9);
  const int probe = static_cast<int>(sq::Location::kLeftWrist);
  struct KeyHash {
    std::size_t operator()(const std::array<std::int64_t, 3>& k) const {
      return static_cast<std::size_t>(k[0] * 73856093LL ^ k[1] * 19349663LL ^ k[2] * 83492791LL);
    }
  };
  std::unordered_map<std::array<std::int64_t, 3>, std::vector<int>, KeyHash> grid;
  auto cell_of = [&](const Eigen::Vector3d& p) {
    return std::array<std::int64_t, 3>{static_cast<std::int64_t>(std::floor(p.x() / cell)),
                                       static_cast<std::int64_t>(std::floor(p.y() / cell)),
                                       static_cast<std::int64_t>(std::floor(p.z() / cell))};
  };
  const double limit = radius * sq::kNumLocations;  // sum of distances < limit
  for (std::size_t i = 0; i < locations.size(); ++i) {
    const auto c = cell_of(locations[i][probe]);
    bool suppressed = false;
    if (radius > 0) {
      for (int dz = -1; dz <= 1 && !suppressed; ++dz)
        for (int dy = -1; dy <= 1 && !suppressed; ++dy)
          for (int dx = -1; dx <= 1 && !suppressed; ++dx) {
            const auto it = grid.find({c[0] + dx, c[1] + dy, c[2] + dz});
            if (it == grid.end()) continue;
            for (int k : it->second) {
              double sum = 0;
              for (int l = 0; l < sq::kNumLocations && sum < limit; ++l)
                sum += (locations[i][l] - locations[k][l]).norm();
              if (sum < limit) {
                suppressed = true;
                break;
              }
            }
          }
    }
    if (suppressed) continue;
    kept.push_back(static_cast<int>(i));
    grid[c].push_back(static_cast<int>(i));
    if (max_keep > 0 && static_cast<int>(kept.size()) >= max_keep) break;
  }
  return kept;
}

std::vector<PoseCandidate> SelectPoses(std::vector<PoseCandidate> candidates, const sq::BodyShape& shape,
                                       const std::function<sq::UpperBodyPose(const PoseCandidate&)>& embed,
                                       const SelectionOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("selection options: " + why);
  std::stable_sort(candidates.begin(), candidates.end(), [](const PoseCandidate& a, const PoseCandidate& b) {
    if (a.log_posterior != b.log_posterior) return a.log_posterior > b.log_posterior;
    if (a.view != b.view) return a.view < b.view;
    if (a.leaf != b.leaf) return a.leaf < b.leaf;
    return a.key < b.key;
  });
  std::vector<PoseCandidate> out;
  if (candidates.empty()) return out;
  const int max_keep = options.max_candidates;
  std::vector<std::array<Eigen::Vector3d, sq::kNumLocations>> locations(candidates.size());
  tbb::parallel_for(std::size_t{0}, candidates.size(), [&](std::size_t i) {
    const sq::PosedBody body = sq::PoseBody(shape, embed(candidates[i]));
    locations[i] = body.locations;
  });
  const std::vector<int> kept = SuppressByPoseDistance(locations, options.nms_distance, max_keep);
  out.reserve(kept.size());
  for (int i : kept) out.push_back(candidates[i]);
  return out;
}

}  // namespace mvpose::exemplar
