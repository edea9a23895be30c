#include "mvpose/exemplar/pose_selection.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <unordered_map>
#include <utility>

#include <tbb/parallel_for.h>
#include <unistd.h>

#include "mvpose/exemplar/chamfer.h"

namespace mvpose::exemplar {

struct LeafDistanceTransforms::Slot {
  std::mutex mutex;  // guards dt; held while the DT is built
  std::shared_ptr<const OrientedDistanceTransform> dt;
  std::atomic<std::uint64_t> last_use{0};
  std::atomic<std::int64_t> bytes{0};  // of dt, 0 when not cached
};

LeafDistanceTransforms::LeafDistanceTransforms(const ExemplarTree& tree, int orientation_bins,
                                               int tolerance_bins, float truncation, int margin,
                                               std::int64_t max_bytes)
    : tree_(tree),
      bins_(orientation_bins),
      tolerance_(tolerance_bins),
      margin_(margin),
      truncation_(truncation),
      first_leaf_(tree.level_begin(tree.num_levels())),
      num_leaves_(tree.nodes().size() - first_leaf_),
      slots_(std::make_unique<Slot[]>(num_leaves_)) {
  set_max_bytes(max_bytes);
}

LeafDistanceTransforms::~LeafDistanceTransforms() = default;

void LeafDistanceTransforms::set_max_bytes(std::int64_t max_bytes) {
  if (max_bytes < 0)
    throw std::invalid_argument("LeafDistanceTransforms: max_bytes must be >= 0 (0 = no bound), got " +
                                std::to_string(max_bytes));
  max_bytes_.store(max_bytes);
}

std::int64_t LeafDistanceTransforms::DefaultMaxBytes() {
  const long pages = sysconf(_SC_PHYS_PAGES);
  const long page_size = sysconf(_SC_PAGESIZE);
  if (pages <= 0 || page_size <= 0) return 0;
  return static_cast<std::int64_t>(pages) * page_size / 4;
}

std::shared_ptr<const OrientedDistanceTransform> LeafDistanceTransforms::Get(std::uint32_t node) const {
  if (node < first_leaf_ || node >= tree_.nodes().size())
    throw std::out_of_range("LeafDistanceTransforms: node " + std::to_string(node) + " is not a leaf");
  Slot& slot = slots_[node - first_leaf_];
  std::shared_ptr<const OrientedDistanceTransform> dt;
  bool grew = false;
  {
    std::lock_guard<std::mutex> lock(slot.mutex);
    slot.last_use.store(clock_.fetch_add(1, std::memory_order_relaxed) + 1, std::memory_order_relaxed);
    if (!slot.dt) {
      slot.dt = std::make_shared<const OrientedDistanceTransform>(ExemplarDistanceTransform(
          tree_.points(tree_.nodes()[node]), bins_, tolerance_, truncation_, margin_));
      const std::int64_t b =
          static_cast<std::int64_t>(slot.dt->bins() + 1) * slot.dt->roi().area() * std::int64_t{sizeof(float)};
      slot.bytes.store(b, std::memory_order_relaxed);
      const std::int64_t now = bytes_.fetch_add(b) + b;
      std::int64_t peak = peak_bytes_.load(std::memory_order_relaxed);
      while (now > peak && !peak_bytes_.compare_exchange_weak(peak, now)) {
      }
      built_.fetch_add(1, std::memory_order_relaxed);
      grew = true;
    }
    dt = slot.dt;
  }
  const std::int64_t bound = max_bytes_.load(std::memory_order_relaxed);
  if (grew && bound > 0 && bytes_.load() > bound) Shrink();
  return dt;
}

void LeafDistanceTransforms::Shrink() const {
  // One thread shrinks at a time; a thread that built a DT above the bound
  // waits for it, so the bound is exceeded at most by one DT per thread.
  std::lock_guard<std::mutex> shrinking(shrink_mutex_);
  const std::int64_t bound = max_bytes_.load();
  if (bound <= 0 || bytes_.load() <= bound) return;
  const std::int64_t target = bound - bound / 4;
  std::vector<std::pair<std::uint64_t, std::uint32_t>> cached;  // (last use, slot)
  // The first round skips DTs used since its snapshot (other threads go
  // on using the cache meanwhile); the second drops in its order regardless.
  for (int round = 0; round < 2 && bytes_.load() > target; ++round) {
    cached.clear();
    for (std::size_t i = 0; i < num_leaves_; ++i)
      if (slots_[i].bytes.load(std::memory_order_relaxed) > 0)
        cached.emplace_back(slots_[i].last_use.load(std::memory_order_relaxed), static_cast<std::uint32_t>(i));
    std::sort(cached.begin(), cached.end());
    for (const auto& [last_use, i] : cached) {
      if (bytes_.load() <= target) break;
      Slot& slot = slots_[i];
      std::shared_ptr<const OrientedDistanceTransform> held;  // released outside the slot's lock
      {
        std::lock_guard<std::mutex> lock(slot.mutex);
        if (!slot.dt || (round == 0 && slot.last_use.load(std::memory_order_relaxed) != last_use)) continue;
        held = std::move(slot.dt);
        bytes_.fetch_sub(slot.bytes.exchange(0));
      }
      dropped_.fetch_add(1, std::memory_order_relaxed);
    }
  }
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

double LeafPoseLogPosteriorBound(const ExemplarTree& tree, std::uint32_t leaf, double forward,
                                 const SelectionLikelihoods* likelihoods) {
  if (likelihoods && likelihoods->ratio_pooled.empty()) return std::numeric_limits<double>::infinity();
  const double b = LeafPoseLogPosterior(tree, leaf, forward, likelihoods);
  return b + 1e-9 * (1.0 + std::abs(b));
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
    scores[i] = ChamferBi(tree.points(leaf), *leaf_dts.Get(m.leaf), m.x, m.y, view.edges, view.dt,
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

PoseSuppressor::PoseSuppressor(double radius)
    // d_x < r implies every location is within |B| r: cells of that size
    // around one location (the left wrist, the one that moves most) hold
    // every possible neighbour in the 27 cells around an item's own.
    : radius_(radius), cell_(std::max(radius * sq::kNumLocations, 1e-9)) {}

std::size_t PoseSuppressor::CellHash::operator()(const std::array<std::int64_t, 3>& k) const {
  return static_cast<std::size_t>(k[0] * 73856093LL ^ k[1] * 19349663LL ^ k[2] * 83492791LL);
}

std::array<std::int64_t, 3> PoseSuppressor::CellOf(const Eigen::Vector3d& p) const {
  return {static_cast<std::int64_t>(std::floor(p.x() / cell_)), static_cast<std::int64_t>(std::floor(p.y() / cell_)),
          static_cast<std::int64_t>(std::floor(p.z() / cell_))};
}

bool PoseSuppressor::Offer(const PoseLocations& locations) {
  constexpr int kProbe = static_cast<int>(sq::Location::kLeftWrist);
  constexpr int kOther = static_cast<int>(sq::Location::kRightWrist);
  const auto c = CellOf(locations[kProbe]);
  if (radius_ > 0) {
    const double limit = radius_ * sq::kNumLocations;  // sum of distances < limit
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const auto it = grid_.find({c[0] + dx, c[1] + dy, c[2] + dz});
          if (it == grid_.end()) continue;
          for (int k : it->second) {
            // The sum of non-negative terms is >= each of them (in floating
            // point too): one far right wrist (the cells hash the left one)
            // rules a kept item out before the whole sum.
            if ((locations[kOther] - kept_[k][kOther]).norm() >= limit) continue;
            double sum = 0;
            for (int l = 0; l < sq::kNumLocations && sum < limit; ++l) sum += (locations[l] - kept_[k][l]).norm();
            if (sum < limit) return false;
          }
        }
  }
  grid_[c].push_back(static_cast<int>(kept_.size()));
  kept_.push_back(locations);
  return true;
}

std::vector<int> SuppressByPoseDistance(const std::vector<PoseLocations>& locations, double radius, int max_keep) {
  std::vector<int> kept;
  PoseSuppressor nms(radius);
  for (std::size_t i = 0; i < locations.size(); ++i) {
    if (!nms.Offer(locations[i])) continue;
    kept.push_back(static_cast<int>(i));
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

SelectionStats& SelectionStats::operator+=(const SelectionStats& o) {
  leaf_matches += o.leaf_matches;
  scored += o.scored;
  embedded += o.embedded;
  poses += o.poses;
  return *this;
}

namespace {

// A leaf match in the selection heap: its (E8) score, exact or an upper bound.
struct RankedMatch {
  double score = 0;
  bool exact = false;
  float chamfer_bi = 0;  // with exact
  float forward = 0;     // the forward term of d_bi (the bound's)
  int view = 0;          // view_index
  std::uint32_t leaf = 0;
  std::uint32_t order = 0;  // position in the pooled list (views in turn, matches in order)
};

// True when a ranks after b: lower score; at equal score a bound before an
// exact score (it may still tie), then SelectPoses' order (view, leaf) and
// the pooled order.
bool RanksAfter(const RankedMatch& a, const RankedMatch& b) {
  if (a.score != b.score) return a.score < b.score;
  if (a.exact != b.exact) return a.exact;
  if (a.view != b.view) return a.view > b.view;
  if (a.leaf != b.leaf) return a.leaf > b.leaf;
  return a.order > b.order;
}

}  // namespace

std::vector<PoseCandidate> SelectFromLeafMatches(const ExemplarTree& tree, const std::vector<ViewLeafMatches>& views,
                                                 const LeafDistanceTransforms& leaf_dts,
                                                 const SelectionLikelihoods* likelihoods, const sq::BodyShape& shape,
                                                 const std::function<sq::UpperBodyPose(const PoseCandidate&)>& embed,
                                                 const SelectionOptions& options, SelectionStats* stats) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("selection options: " + why);
  SelectionStats st;
  // The pooled list: where each match comes from.
  struct Source {
    const ViewLeafMatches* view;
    const LeafMatch* match;
  };
  std::vector<Source> pooled;
  for (const ViewLeafMatches& v : views) {
    if (!v.view || !v.matches) throw std::invalid_argument("SelectFromLeafMatches: a view has no features or matches");
    for (const LeafMatch& m : *v.matches) {
      pooled.push_back({&v, &m});
      st.poses += tree.nodes()[m.leaf].num_poses;
    }
  }
  st.leaf_matches = static_cast<std::int64_t>(pooled.size());
  const auto exact_score = [&](const Source& s, float forward, float* bi) {
    const LeafMatch& m = *s.match;
    *bi = ChamferBi(forward, *leaf_dts.Get(m.leaf), m.x, m.y, s.view->view->edges, options.crop_pixels).total();
    return LeafPoseLogPosterior(tree, m.leaf, *bi, likelihoods);
  };
  std::vector<RankedMatch> heap(pooled.size());
  std::atomic<std::int64_t> scored{0};
  tbb::parallel_for(std::size_t{0}, pooled.size(), [&](std::size_t i) {
    const Source& s = pooled[i];
    RankedMatch& r = heap[i];
    r.view = s.view->view_index;
    r.leaf = s.match->leaf;
    r.order = static_cast<std::uint32_t>(i);
    r.forward = ChamferUni(tree.points(tree.nodes()[r.leaf]), 1, s.match->x, s.match->y, s.view->view->dt);
    r.score = LeafPoseLogPosteriorBound(tree, r.leaf, r.forward, likelihoods);
    if (!std::isfinite(r.score)) {  // no bound: the full score
      r.score = exact_score(s, r.forward, &r.chamfer_bi);
      r.exact = true;
      scored.fetch_add(1, std::memory_order_relaxed);
    }
  });
  std::make_heap(heap.begin(), heap.end(), RanksAfter);

  std::vector<PoseCandidate> out;
  PoseSuppressor nms(options.nms_distance);
  const int max_keep = options.max_candidates;
  const auto full = [&] { return max_keep > 0 && static_cast<int>(out.size()) >= max_keep; };
  // Candidates in rank order waiting to be placed (in parallel) and offered (in order).
  std::vector<PoseCandidate> pending;
  std::vector<PoseLocations> pending_locations;
  const auto flush = [&] {
    pending_locations.resize(pending.size());
    tbb::parallel_for(std::size_t{0}, pending.size(), [&](std::size_t i) {
      pending_locations[i] = sq::PoseBody(shape, embed(pending[i])).locations;
    });
    for (std::size_t i = 0; i < pending.size() && !full(); ++i) {
      ++st.embedded;
      if (nms.Offer(pending_locations[i])) out.push_back(pending[i]);
    }
    pending.clear();
  };
  constexpr std::size_t kScoreBatch = 256, kPlaceBatch = 4096;
  std::vector<RankedMatch> batch, group;
  std::vector<std::uint64_t> keys;
  while (!heap.empty() && !full()) {
    if (!heap.front().exact) {
      // Score the bounds at the top (a batch, in parallel) and put them back.
      batch.clear();
      while (!heap.empty() && !heap.front().exact && batch.size() < kScoreBatch) {
        std::pop_heap(heap.begin(), heap.end(), RanksAfter);
        batch.push_back(heap.back());
        heap.pop_back();
      }
      tbb::parallel_for(std::size_t{0}, batch.size(), [&](std::size_t i) {
        batch[i].score = exact_score(pooled[batch[i].order], batch[i].forward, &batch[i].chamfer_bi);
        batch[i].exact = true;
      });
      scored.fetch_add(static_cast<std::int64_t>(batch.size()), std::memory_order_relaxed);
      for (const RankedMatch& r : batch) {
        heap.push_back(r);
        std::push_heap(heap.begin(), heap.end(), RanksAfter);
      }
      continue;
    }
    // The best match and the exact ties of its leaf in its view: SelectPoses
    // orders their poses by key, then by pooled order.
    group.clear();
    do {
      std::pop_heap(heap.begin(), heap.end(), RanksAfter);
      group.push_back(heap.back());
      heap.pop_back();
    } while (!heap.empty() && heap.front().exact && heap.front().score == group.front().score &&
             heap.front().view == group.front().view && heap.front().leaf == group.front().leaf);
    const auto poses = tree.poses(tree.nodes()[group.front().leaf]);
    keys.assign(poses.begin(), poses.end());
    std::sort(keys.begin(), keys.end());
    for (std::uint64_t key : keys) {
      for (const RankedMatch& r : group) {
        const LeafMatch& m = *pooled[r.order].match;
        pending.push_back({key, r.leaf, r.view, m.x, m.y, r.chamfer_bi, r.score});
      }
    }
    // Place a batch once it could fill what is left to keep (or is large).
    const std::size_t wanted =
        max_keep > 0 ? std::min(kPlaceBatch, static_cast<std::size_t>(max_keep) - out.size()) : kPlaceBatch;
    if (pending.size() >= wanted) flush();
  }
  if (!full()) flush();
  st.scored = scored.load();
  if (stats) *stats = st;
  return out;
}

}  // namespace mvpose::exemplar
