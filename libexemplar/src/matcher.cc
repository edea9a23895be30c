#include "mvpose/exemplar/matcher.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <numeric>
#include <sstream>
#include <stdexcept>
#include <utility>

#include <opencv2/imgproc.hpp>
#include <tbb/combinable.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "mvpose/exemplar/chamfer.h"
#include "mvpose/exemplar/tree_builder.h"

namespace mvpose::exemplar {
namespace {

std::string LevelName(int level, const char* what) {
  return "match.l" + std::to_string(level) + "." + what;
}

// log(1 + exp(a)) without overflow.
double Softplus(double a) { return a > 30 ? a : std::log1p(std::exp(a)); }

// The k-th largest of values (k >= 1), -infinity if there are fewer.
double KthLargest(std::vector<double> values, int k) {
  if (k < 1 || values.size() < static_cast<std::size_t>(k)) return -std::numeric_limits<double>::infinity();
  std::nth_element(values.begin(), values.begin() + (k - 1), values.end(), std::greater<double>());
  return values[static_cast<std::size_t>(k - 1)];
}

struct Traversal {
  const ExemplarTree& tree;
  const ViewFeatures& view;
  const MatchLikelihoods* likelihoods;
  const MatchOptions& options;
  std::array<std::vector<int>, kTreeLevels> child_offsets;  // offsets for level l+1 from level l
  const MatchObserver& observer;
  const ChamferTable& table;  // d_uni of every node (set = node index) against view.dt
  double log_tau[kTreeLevels];
  // Evaluations spent across threads (only counted with a budget).
  mutable std::atomic<std::int64_t> spent{0};

  // With MatchOptions::nms_above_leaves: passed level L-1 nodes are kept in
  // Local::parents instead of being expanded.
  bool stop_above_leaves = false;

  // A floor under the leaf matches (with likelihoods and a cap K on the
  // kept matches): the best match of each leaf survives the NMS per leaf, so
  // the K-th best of any leaves' best matches is at most the posterior of
  // the K-th kept match, and a match below it can neither be kept nor, being
  // ranked after every kept one, change which are (it could only suppress
  // matches ranked after it). Matches under the floor are dropped as found;
  // the result is that of keeping them all.
  bool use_floor = false;
  std::size_t first_raise = 0;  // list size of a worker's first raise: max(2 K, 512)
  std::uint32_t leaf_begin = 0;
  // The highest floor any worker has found (valid for all).
  mutable std::atomic<double> shared_floor{-std::numeric_limits<double>::infinity()};

  struct Local {
    std::vector<LeafMatch> matches;
    std::vector<LeafMatch> parents;  // passed level L-1 nodes (stop_above_leaves)
    std::array<std::int64_t, kTreeLevels> evaluated{};
    std::array<std::int64_t, kTreeLevels> passed{};
    // With the floor: the best log posterior found per leaf, the floor, and
    // the list size at which it is raised next.
    std::vector<double> leaf_best;
    double floor = -std::numeric_limits<double>::infinity();
    std::size_t next_raise = 0;
  };

  // Raises local->floor to the K-th best of its leaves' best matches (or a
  // higher floor of another worker) and drops the matches below it.
  void RaiseFloor(Local* local) const {
    local->floor = std::max(local->floor, KthLargest(local->leaf_best, options.max_leaf_matches));
    double shared = shared_floor.load(std::memory_order_relaxed);
    while (local->floor > shared && !shared_floor.compare_exchange_weak(shared, local->floor)) {
    }
    local->floor = std::max(local->floor, shared);
    const double floor = local->floor;
    std::erase_if(local->matches, [floor](const LeafMatch& m) { return m.log_posterior < floor; });
    local->next_raise = std::max(2 * local->matches.size(), first_raise);
  }

  // `prior`: the terms of the posterior of a node at `level` that depend on
  // its parent and rho only (the same for all its siblings).
  void Visit(int level, std::uint32_t node_index, int x, int y, const PosteriorPrior& prior, Local* local) const {
    if (options.max_evaluations > 0 &&
        spent.fetch_add(1, std::memory_order_relaxed) >= options.max_evaluations)
      return;
    const float o = table.Uni(node_index, x, y);
    ++local->evaluated[level - 1];
    double log_post = 0;
    bool pass;
    if (likelihoods) {
      log_post = LogPosterior(prior, o, *likelihoods);
      pass = log_post >= log_tau[level - 1];
    } else {
      pass = o <= options.chamfer_fallback[level - 1];
    }
    if (observer) observer(level, node_index, x, y, o, log_post);
    if (!pass) return;
    ++local->passed[level - 1];
    if (level >= kTreeLevels) {
      if (use_floor) {
        if (log_post < local->floor) return;
        if (local->leaf_best.empty())
          local->leaf_best.assign(tree.nodes().size() - leaf_begin, -std::numeric_limits<double>::infinity());
        double& best = local->leaf_best[node_index - leaf_begin];
        best = std::max(best, log_post);
        local->matches.push_back({node_index, x, y, o, log_post});
        if (local->matches.size() >= std::max(local->next_raise, first_raise)) RaiseFloor(local);
        return;
      }
      local->matches.push_back({node_index, x, y, o, log_post});
      return;
    }
    if (stop_above_leaves && level == kTreeLevels - 1) {
      local->parents.push_back({node_index, x, y, o, log_post});
      return;
    }
    VisitChildren(level, node_index, x, y, log_post, local);
  }

  // Visits the children of a passed level-l node at (x, y).
  void VisitChildren(int level, std::uint32_t node_index, int x, int y, double log_post, Local* local) const {
    const TreeNode& node = tree.nodes()[node_index];
    const std::vector<int>& offsets = child_offsets[level - 1];
    const double child_rho = std::min(
        0.5, 1.0 / (static_cast<double>(node.num_children) * static_cast<double>(offsets.size() * offsets.size())));
    const PosteriorPrior prior = likelihoods ? PosteriorPrior::Of(level + 1, log_post, child_rho) : PosteriorPrior{};
    for (std::uint32_t c = 0; c < node.num_children; ++c) {
      for (int dy : offsets) {
        for (int dx : offsets) {
          const int cx = x + dx, cy = y + dy;
          if (!view.edges.roi.contains(cv::Point(cx, cy))) continue;
          Visit(level + 1, node.first_child + c, cx, cy, prior, local);
        }
      }
    }
  }
};

// Deterministic order of the matches of one view: by log posterior (with
// likelihoods), then chamfer, node and location (a total order).
struct RanksBefore {
  bool by_posterior = true;
  bool operator()(const LeafMatch& a, const LeafMatch& b) const {
    if (by_posterior && a.log_posterior != b.log_posterior) return a.log_posterior > b.log_posterior;
    if (a.chamfer != b.chamfer) return a.chamfer < b.chamfer;
    if (a.leaf != b.leaf) return a.leaf < b.leaf;
    if (a.y != b.y) return a.y < b.y;
    return a.x < b.x;
  }
};

// NMS per node of the matches in the workers' lists `list` (nodes
// [node_begin, node_begin + num_nodes)), which it empties: a lower-ranked
// match of the same node within u px in x and y of a kept one is dropped.
// NMS only compares matches of one node, so the matches are bucketed by node
// (a counting sort straight from the lists) and each node is done on its own
// (in parallel), in its rank order, with the kept matches marked in a grid
// over roi: the same result as one pass over all matches in rank order.
// Returns the kept matches grouped by node, each group in rank order.
std::vector<LeafMatch> SuppressPerNode(tbb::combinable<Traversal::Local>* locals,
                                       std::vector<LeafMatch> Traversal::Local::*list, std::uint32_t node_begin,
                                       std::size_t num_nodes, const cv::Rect& roi, int u,
                                       const RanksBefore& ranks_before) {
  std::vector<std::size_t> start(num_nodes + 1, 0);
  locals->combine_each([&](const Traversal::Local& l) {
    for (const LeafMatch& m : l.*list) ++start[m.leaf - node_begin + 1];
  });
  for (std::size_t k = 0; k < num_nodes; ++k) start[k + 1] += start[k];
  std::vector<LeafMatch> bucketed(start.back());
  {
    std::vector<std::size_t> cursor(start.begin(), start.end() - 1);
    locals->combine_each([&](Traversal::Local& l) {
      for (const LeafMatch& m : l.*list) bucketed[cursor[m.leaf - node_begin]++] = m;
      std::vector<LeafMatch>().swap(l.*list);
    });
  }
  std::vector<char> keep(bucketed.size(), 0);
  tbb::enumerable_thread_specific<std::vector<char>> grids;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, num_nodes), [&](const tbb::blocked_range<std::size_t>& r) {
    std::vector<char>& grid = grids.local();
    grid.resize(static_cast<std::size_t>(roi.area()), 0);
    for (std::size_t node = r.begin(); node < r.end(); ++node) {
      const auto b = bucketed.begin() + static_cast<std::ptrdiff_t>(start[node]);
      const auto e = bucketed.begin() + static_cast<std::ptrdiff_t>(start[node + 1]);
      if (b == e) continue;
      std::sort(b, e, ranks_before);
      for (auto it = b; it != e; ++it) {
        const int x = it->x - roi.x, y = it->y - roi.y;
        bool suppressed = false;
        for (int yy = std::max(0, y - u); yy <= std::min(roi.height - 1, y + u) && !suppressed; ++yy)
          for (int xx = std::max(0, x - u); xx <= std::min(roi.width - 1, x + u) && !suppressed; ++xx)
            suppressed = grid[static_cast<std::size_t>(yy) * roi.width + xx] != 0;
        if (suppressed) continue;
        grid[static_cast<std::size_t>(y) * roi.width + x] = 1;
        keep[static_cast<std::size_t>(it - bucketed.begin())] = 1;
      }
      for (auto it = b; it != e; ++it)  // clear the marks for the next node
        if (keep[static_cast<std::size_t>(it - bucketed.begin())])
          grid[static_cast<std::size_t>(it->y - roi.y) * roi.width + (it->x - roi.x)] = 0;
    }
  });
  std::vector<LeafMatch> kept;
  for (std::size_t i = 0; i < bucketed.size(); ++i)
    if (keep[i]) kept.push_back(bucketed[i]);
  return kept;
}

}  // namespace

bool ViewFeatures::LocationAllowed(int x, int y) const {
  if (!edges.roi.contains(cv::Point(x, y))) return false;
  if (location_mask.empty()) return true;
  return location_mask(y - edges.roi.y, x - edges.roi.x) != 0;
}

ViewFeatures ComputeViewFeatures(const cv::Mat& image, const cv::Mat& foreground,
                                 const cv::Rect& roi, const FeatureOptions& options) {
  ViewFeatures v;
  v.edges = ExtractEdges(image, foreground, roi, options);
  v.dt = OrientedDistanceTransform::Compute(v.edges, options.orientation_tolerance_bins,
                                            options.dt_truncation);
  if (!foreground.empty()) {
    cv::Mat1b m;
    cv::compare(foreground, 0, m, cv::CMP_GT);
    v.location_mask = m;
  }
  return v;
}

bool MatchLikelihoods::PresentIn(const DensitySet& set) {
  for (int l = 1; l <= kTreeLevels; ++l)
    if (!set.Find(LevelName(l, "target")) || !set.Find(LevelName(l, "nontarget"))) return false;
  return set.provenance().count("match.tau") > 0;
}

MatchLikelihoods MatchLikelihoods::FromDensitySet(const DensitySet& set) {
  MatchLikelihoods m;
  for (int l = 1; l <= kTreeLevels; ++l) {
    m.target[l - 1] = set.Get(LevelName(l, "target"));
    m.nontarget[l - 1] = set.Get(LevelName(l, "nontarget"));
  }
  m.BuildRatios();
  const auto it = set.provenance().find("match.tau");
  if (it == set.provenance().end())
    throw std::runtime_error("likelihoods: the matching thresholds \"match.tau\" are missing");
  std::istringstream s(it->second);
  for (int l = 0; l < kTreeLevels; ++l) {
    if (!(s >> m.tau[l]) || !(m.tau[l] > 0 && m.tau[l] <= 1))
      throw std::runtime_error("likelihoods: \"match.tau\" must hold 4 thresholds in (0, 1], got \"" +
                               it->second + "\"");
  }
  return m;
}

void MatchLikelihoods::BuildRatios() {
  for (int l = 0; l < kTreeLevels; ++l) ratio[l] = MonotoneLogRatio(target[l], nontarget[l]);
}

void MatchLikelihoods::AddTo(DensitySet* set) const {
  for (int l = 1; l <= kTreeLevels; ++l) {
    set->Set(LevelName(l, "target"), target[l - 1]);
    set->Set(LevelName(l, "nontarget"), nontarget[l - 1]);
  }
  std::ostringstream s;
  s.precision(17);
  for (int l = 0; l < kTreeLevels; ++l) s << (l ? " " : "") << tau[l];
  set->provenance()["match.tau"] = s.str();
}

bool MatchOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  for (int l = 0; l < kTreeLevels; ++l) {
    if (grid_steps[l] < 1) return fail("grid_steps must be >= 1");
    if (l > 0 && grid_steps[l] > grid_steps[l - 1]) return fail("grid_steps must not increase");
    if (subsample[l] < 0) return fail("subsample must be >= 0 (0 = the tree's)");
  }
  if (nms_pixels < 0) return fail("nms_pixels must be >= 0");
  if (max_leaf_matches < 0) return fail("max_leaf_matches must be >= 0");
  if (max_evaluations < 0) return fail("max_evaluations must be >= 0");
  return true;
}

MatchStats& MatchStats::operator+=(const MatchStats& o) {
  for (int l = 0; l < kTreeLevels; ++l) {
    evaluated[l] += o.evaluated[l];
    passed[l] += o.passed[l];
  }
  root_locations += o.root_locations;
  parents_after_nms += o.parents_after_nms;
  leaf_matches_before_nms += o.leaf_matches_before_nms;
  leaf_matches += o.leaf_matches;
  poses += o.poses;
  budget_exhausted = budget_exhausted || o.budget_exhausted;
  seconds += o.seconds;
  return *this;
}

std::string MatchStats::ToString() const {
  std::ostringstream s;
  s << "root locations " << root_locations << "; evaluated/passed per level:";
  for (int l = 0; l < kTreeLevels; ++l) s << " " << evaluated[l] << "/" << passed[l];
  if (parents_after_nms > 0) s << "; level " << kTreeLevels - 1 << " after NMS " << parents_after_nms;
  s << "; leaf matches " << leaf_matches_before_nms << " -> " << leaf_matches << " after NMS ("
    << poses << " poses); " << seconds * 1e3 << " ms" << (budget_exhausted ? "; evaluation budget spent" : "");
  return s.str();
}

std::vector<cv::Point> RootLocations(const ViewFeatures& view, int grid_step) {
  std::vector<cv::Point> out;
  const cv::Rect& r = view.edges.roi;
  for (int y = r.y; y < r.y + r.height; y += grid_step)
    for (int x = r.x; x < r.x + r.width; x += grid_step)
      if (view.LocationAllowed(x, y)) out.emplace_back(x, y);
  return out;
}

std::vector<int> ChildOffsets(int step, int child_step) {
  std::vector<int> out;
  // Multiples k * child_step with -step / 2 < k * child_step <= step / 2.
  const int k_min = static_cast<int>(std::floor(-0.5 * step / child_step)) + 1;
  const int k_max = static_cast<int>(std::floor(0.5 * step / child_step));
  for (int k = k_min; k <= k_max; ++k) out.push_back(k * child_step);
  if (out.empty()) out.push_back(0);
  return out;
}

std::array<int, kTreeLevels> LevelSubsample(const ExemplarTree& tree, const MatchOptions& options) {
  std::array<int, kTreeLevels> tree_subsample = {3, 2, 1, 1};
  try {
    tree_subsample = BuildOptionsOf(tree).subsample;
  } catch (const std::exception&) {
    // A tree without build parameters (hand-made in tests): the defaults.
  }
  std::array<int, kTreeLevels> out{};
  for (int l = 0; l < kTreeLevels; ++l)
    out[l] = options.subsample[l] > 0 ? options.subsample[l] : tree_subsample[l];
  return out;
}

ChamferTable TreeChamferTable(const ExemplarTree& tree, const std::array<int, kTreeLevels>& subsample,
                              const OrientedDistanceTransform& dt) {
  if (tree.num_levels() != kTreeLevels)
    throw std::invalid_argument("TreeChamferTable: the tree has " + std::to_string(tree.num_levels()) +
                                " levels, expected " + std::to_string(kTreeLevels));
  ChamferTable table(dt, PointBounds(tree.all_points()));
  const std::span<const TreeNode> nodes = tree.nodes();
  std::size_t points = 0;
  for (const TreeNode& n : nodes) points += (n.num_points + subsample[n.level - 1] - 1) / subsample[n.level - 1];
  table.Reserve(nodes.size(), points);
  for (const TreeNode& n : nodes) table.Add(tree.points(n), subsample[n.level - 1]);
  return table;
}

PosteriorPrior PosteriorPrior::Of(int level, double parent_log_posterior, double rho) {
  PosteriorPrior p;
  p.level = level;
  if (level == 1) {
    // (E7): alpha_1 = p(s-)/p(s+) * p(O|s-)/p(O|s+), rho = p(s+_1).
    p.add = std::log1p(-rho) - std::log(rho);
  } else {
    // (E6) with p(O_l | O_{l-1}, .) approximated by p(O_l | .) (exemplar.md
    // open point 4), p(s-_l | s+_{l-1}) = 1 - rho, p(s-_l | s-_{l-1}) = 1:
    // alpha_l = p-/p+ * (1 - rho P+_{l-1}) / (rho P+_{l-1}).
    const double log_rho_p = std::log(rho) + parent_log_posterior;
    p.add = std::log1p(-std::exp(log_rho_p));
    p.subtract = log_rho_p;
  }
  return p;
}

double LogPosterior(const PosteriorPrior& prior, float chamfer, const MatchLikelihoods& likelihoods) {
  const int level = prior.level;
  const double o = std::max(1e-3, static_cast<double>(chamfer));
  // log p(O|s-) / p(O|s+)
  const double log_ratio = likelihoods.ratio[level - 1].empty()
                               ? likelihoods.nontarget[level - 1].LogPdf(o) - likelihoods.target[level - 1].LogPdf(o)
                               : -likelihoods.ratio[level - 1](o);
  const double log_alpha = level == 1 ? prior.add + log_ratio : (log_ratio + prior.add) - prior.subtract;
  return -Softplus(log_alpha);  // (E5) log(1 / (1 + alpha))
}

double LogPosterior(int level, float chamfer, double parent_log_posterior, double rho,
                    const MatchLikelihoods& likelihoods) {
  return LogPosterior(PosteriorPrior::Of(level, parent_log_posterior, rho), chamfer, likelihoods);
}

std::vector<LeafMatch> MatchView(const ExemplarTree& tree, const ViewFeatures& view,
                                 const MatchLikelihoods* likelihoods, const MatchOptions& options,
                                 MatchStats* stats, const MatchObserver& observer) {
  const auto t0 = std::chrono::steady_clock::now();
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("match options: " + why);
  if (tree.num_levels() != kTreeLevels)
    throw std::invalid_argument("MatchView: the tree has " + std::to_string(tree.num_levels()) +
                                " levels, expected " + std::to_string(kTreeLevels));
  if (view.dt.empty()) throw std::invalid_argument("MatchView: the view has no distance transform");

  const std::array<int, kTreeLevels> subsample = LevelSubsample(tree, options);
  const ChamferTable table = TreeChamferTable(tree, subsample, view.dt);
  Traversal t{tree, view, likelihoods, options, {}, observer, table, {}, {}};
  static_assert(kTreeLevels >= 2, "NMS above the leaves needs a level above them");
  t.stop_above_leaves = options.nms_above_leaves;
  t.use_floor = likelihoods != nullptr && options.max_leaf_matches > 0;
  t.leaf_begin = tree.level_begin(kTreeLevels);
  t.first_raise = std::max<std::size_t>(2 * static_cast<std::size_t>(options.max_leaf_matches), 512);
  for (int l = 0; l < kTreeLevels; ++l) {
    t.log_tau[l] = likelihoods ? std::log(likelihoods->tau[l]) : 0.0;
    if (l + 1 < kTreeLevels) t.child_offsets[l] = ChildOffsets(options.grid_steps[l], options.grid_steps[l + 1]);
  }

  const std::vector<cv::Point> roots = RootLocations(view, options.grid_steps[0]);
  const auto level1 = tree.level(1);
  const std::uint32_t first = tree.level_begin(1);
  const double root_rho = std::min(
      0.5, roots.empty() ? 1.0 : 1.0 / (static_cast<double>(level1.size()) * static_cast<double>(roots.size())));
  const PosteriorPrior root_prior = likelihoods ? PosteriorPrior::Of(1, 0.0, root_rho) : PosteriorPrior{};
  tbb::combinable<Traversal::Local> locals;
  const std::size_t pairs = roots.size() * level1.size();
  // With a budget: pair k is visited at position (k * stride) mod pairs, a
  // permutation for a stride coprime with the pair count.
  std::size_t stride = 1;
  if (options.max_evaluations > 0 && pairs > 2) {
    stride = static_cast<std::size_t>(0.6180339887 * static_cast<double>(pairs)) | 1u;
    while (std::gcd(stride, pairs) != 1) stride += 2;
  }
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pairs, 8),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      Traversal::Local& local = locals.local();
                      for (std::size_t k = r.begin(); k < r.end(); ++k) {
                        const std::size_t i = stride == 1 ? k : (k * stride) % pairs;
                        const std::size_t node = i % level1.size();
                        const cv::Point& p = roots[i / level1.size()];
                        t.Visit(1, first + static_cast<std::uint32_t>(node), p.x, p.y, root_prior, &local);
                      }
                    });
  MatchStats st;
  st.root_locations = static_cast<std::int64_t>(roots.size());
  const cv::Rect& roi = view.edges.roi;
  const RanksBefore ranks_before{likelihoods != nullptr};
  if (t.stop_above_leaves) {
    // NMS of the passed level L-1 nodes, then their children from the kept ones.
    const std::uint32_t parent_begin = tree.level_begin(kTreeLevels - 1);
    const std::vector<LeafMatch> parents =
        SuppressPerNode(&locals, &Traversal::Local::parents, parent_begin,
                        tree.level_begin(kTreeLevels) - parent_begin, roi, options.nms_pixels, ranks_before);
    st.parents_after_nms = static_cast<std::int64_t>(parents.size());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, parents.size(), 16),
                      [&](const tbb::blocked_range<std::size_t>& r) {
                        Traversal::Local& local = locals.local();
                        for (std::size_t i = r.begin(); i < r.end(); ++i) {
                          const LeafMatch& p = parents[i];
                          t.VisitChildren(kTreeLevels - 1, p.leaf, p.x, p.y, p.log_posterior, &local);
                        }
                      });
  }
  st.budget_exhausted = options.max_evaluations > 0 && t.spent.load() >= options.max_evaluations;
  locals.combine_each([&](const Traversal::Local& l) {
    for (int k = 0; k < kTreeLevels; ++k) {
      st.evaluated[k] += l.evaluated[k];
      st.passed[k] += l.passed[k];
    }
  });
  if (t.use_floor) {
    // The floor from every worker's leaves together, then drop what is under it.
    std::vector<double> best(tree.nodes().size() - t.leaf_begin, -std::numeric_limits<double>::infinity());
    locals.combine_each([&](const Traversal::Local& l) {
      for (std::size_t i = 0; i < l.leaf_best.size(); ++i) best[i] = std::max(best[i], l.leaf_best[i]);
    });
    const double floor = std::max(t.shared_floor.load(), KthLargest(std::move(best), options.max_leaf_matches));
    locals.combine_each([&](Traversal::Local& l) {
      std::erase_if(l.matches, [floor](const LeafMatch& m) { return m.log_posterior < floor; });
    });
  }
  // Every passed leaf evaluation is a leaf match (the floor drops some unseen).
  st.leaf_matches_before_nms = st.passed[kTreeLevels - 1];
  std::vector<LeafMatch> kept = SuppressPerNode(&locals, &Traversal::Local::matches, t.leaf_begin,
                                                tree.nodes().size() - t.leaf_begin, roi, options.nms_pixels,
                                                ranks_before);
  std::sort(kept.begin(), kept.end(), ranks_before);
  if (options.max_leaf_matches > 0 && static_cast<int>(kept.size()) > options.max_leaf_matches)
    kept.resize(static_cast<std::size_t>(options.max_leaf_matches));
  st.leaf_matches = static_cast<std::int64_t>(kept.size());
  for (const LeafMatch& m : kept) st.poses += tree.nodes()[m.leaf].num_poses;
  st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (stats) *stats = st;
  return kept;
}

}  // namespace mvpose::exemplar
