#include "mvpose/exemplar/likelihood_training.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <random>
#include <sstream>
#include <stdexcept>

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "mvpose/exemplar/chamfer.h"
#include "mvpose/exemplar/tree_builder.h"

namespace mvpose::exemplar {
namespace {

constexpr std::uint32_t kNoParent = std::numeric_limits<std::uint32_t>::max();

std::uint64_t Mix(std::uint64_t h) {
  h ^= h >> 33;
  h *= 0xff51afd7ed558ccdULL;
  h ^= h >> 33;
  h *= 0xc4ceb9fe1a85ec53ULL;
  h ^= h >> 33;
  return h;
}

// Keeps at most `cap` samples, chosen by a seeded shuffle (deterministic).
void Cap(std::vector<double>* v, std::int64_t cap, std::uint32_t seed) {
  if (static_cast<std::int64_t>(v->size()) <= cap) return;
  std::mt19937 rng(seed);
  std::shuffle(v->begin(), v->end(), rng);
  v->resize(static_cast<std::size_t>(cap));
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto i = static_cast<std::size_t>(std::floor(pos));
  const std::size_t j = std::min(i + 1, v.size() - 1);
  return v[i] + (pos - static_cast<double>(i)) * (v[j] - v[i]);
}

struct ViewTruth {
  bool valid = false;
  std::uint32_t leaf = 0;
  TruePath path;
  std::size_t roots = 0;
};

// Log posteriors of the true path under `m` (the traversal's recursion).
std::array<double, kTreeLevels> PathLogPosteriors(const ExemplarTree& tree, const ViewFeatures& view,
                                                  const ViewTruth& truth, const MatchLikelihoods& m,
                                                  const MatchOptions& options,
                                                  const std::array<int, kTreeLevels>& subsample) {
  std::array<double, kTreeLevels> out{};
  double parent = 0;
  double rho = std::min(0.5, 1.0 / (static_cast<double>(tree.level(1).size()) *
                                    static_cast<double>(std::max<std::size_t>(1, truth.roots))));
  for (int l = 1; l <= kTreeLevels; ++l) {
    const TreeNode& node = tree.nodes()[truth.path.node[l - 1]];
    const cv::Point p = truth.path.location[l - 1];
    const float o = ChamferUni(tree.points(node), subsample[l - 1], p.x, p.y, view.dt);
    parent = LogPosterior(l, o, parent, rho, m);
    out[l - 1] = parent;
    if (l < kTreeLevels) {
      const auto n_off = ChildOffsets(options.grid_steps[l - 1], options.grid_steps[l]).size();
      rho = std::min(0.5, 1.0 / (static_cast<double>(node.num_children) * static_cast<double>(n_off * n_off)));
    }
  }
  return out;
}

}  // namespace

bool LikelihoodTrainingOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  std::string sub;
  if (!match.IsValid(&sub)) return fail("match: " + sub);
  if (!selection.IsValid(&sub)) return fail("selection: " + sub);
  if (random_samples_per_level < 1) return fail("random_samples_per_level must be >= 1");
  if (observe_every < 1) return fail("observe_every must be >= 1");
  if (max_traversal_passes < 1) return fail("max_traversal_passes must be >= 1");
  if (max_evaluations_per_view < 0) return fail("max_evaluations_per_view must be >= 0");
  if (max_samples_per_view < 10) return fail("max_samples_per_view must be >= 10");
  if (max_samples_per_density < 10) return fail("max_samples_per_density must be >= 10");
  if (!(tau_quantile >= 0 && tau_quantile < 0.5)) return fail("tau_quantile must be in [0, 0.5)");
  if (min_samples_per_top < 2) return fail("min_samples_per_top must be >= 2");
  if (max_selection_samples_per_view < 1) return fail("max_selection_samples_per_view must be >= 1");
  if (histogram_bins < 5) return fail("histogram_bins must be >= 5");
  return true;
}

std::string LikelihoodTrainingReport::ToString() const {
  std::ostringstream s;
  s << "training views " << views << " (" << views_skipped << " skipped: true pose not in the tree)\n";
  for (int l = 0; l < kTreeLevels; ++l)
    s << "  level " << l + 1 << ": " << target_samples[l] << " target / " << nontarget_samples[l]
      << " non-target scores, tau = " << tau[l] << "\n";
  s << "  selection: " << selection_target_samples << " target / " << selection_nontarget_samples
    << " non-target scores, " << tops_with_own_nontarget << " top nodes with their own non-target density\n";
  s << "  true leaf found in " << true_leaf_found << " of " << views - views_skipped
    << " views (mean rank " << mean_true_leaf_rank << " of " << mean_leaf_matches
    << " leaf matches); " << traversal_passes << " traversal pass(es), " << views_over_budget
    << " view(s) over the evaluation budget; " << seconds << " s";
  return s.str();
}

std::vector<std::uint32_t> ParentIndex(const ExemplarTree& tree) {
  std::vector<std::uint32_t> parents(tree.nodes().size(), kNoParent);
  for (std::uint32_t i = 0; i < tree.nodes().size(); ++i) {
    const TreeNode& n = tree.nodes()[i];
    for (std::uint32_t c = 0; c < n.num_children; ++c) parents[n.first_child + c] = i;
  }
  return parents;
}

TruePath PathOf(const ExemplarTree& tree, const std::vector<std::uint32_t>& parents,
                std::uint32_t leaf, const cv::Point& t, const ViewFeatures& view,
                const MatchOptions& options) {
  TruePath path;
  if (leaf < tree.level_begin(kTreeLevels) || leaf >= tree.nodes().size())
    throw std::invalid_argument("PathOf: node " + std::to_string(leaf) + " is not a leaf");
  std::uint32_t n = leaf;
  for (int l = kTreeLevels; l >= 1; --l) {
    if (n == kNoParent) throw std::logic_error("PathOf: the tree is shallower than its levels");
    path.node[l - 1] = n;
    n = parents[n];
  }
  // Level 1: the root grid point whose cell contains t; then, per level,
  // the child offset closest to the remaining difference.
  // The descendants of a root r reach r + lo .. r + lo + g - 1, lo being the
  // sum of the most negative child offsets of the levels below: choose the
  // root whose reach holds t.
  const cv::Rect& roi = view.edges.roi;
  const int g = options.grid_steps[0];
  int lo = 0;
  for (int l = 1; l < kTreeLevels; ++l) lo += ChildOffsets(options.grid_steps[l - 1], options.grid_steps[l]).front();
  auto root = [&](int tv, int start) {
    return start + g * static_cast<int>(std::floor(static_cast<double>(tv - start - lo) / g));
  };
  cv::Point p(root(t.x, roi.x), root(t.y, roi.y));
  path.location[0] = p;
  for (int l = 1; l < kTreeLevels; ++l) {
    const auto offsets = ChildOffsets(options.grid_steps[l - 1], options.grid_steps[l]);
    auto closest = [&](int d) {
      int best = offsets.front();
      for (int o : offsets)
        if (std::abs(o - d) < std::abs(best - d)) best = o;
      return best;
    };
    p = cv::Point(p.x + closest(t.x - p.x), p.y + closest(t.y - p.y));
    path.location[l] = p;
  }
  return path;
}

DensitySet TrainLikelihoods(const ExemplarTree& tree, const std::vector<TrainingView>& views,
                            const LikelihoodTrainingOptions& options,
                            LikelihoodTrainingReport* report, const TrainingProgressFn& progress) {
  const int num_views = static_cast<int>(views.size());
  auto say = [&](const std::string& stage, int done, int total) {
    if (progress) progress(stage, done, total);
  };
  const auto t0 = std::chrono::steady_clock::now();
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("likelihood training options: " + why);
  if (tree.num_levels() != kTreeLevels)
    throw std::invalid_argument("TrainLikelihoods: the tree must have 4 levels");
  LikelihoodTrainingReport rep;
  rep.views = static_cast<int>(views.size());
  const std::vector<std::uint32_t> parents = ParentIndex(tree);
  const std::array<int, kTreeLevels> subsample = LevelSubsample(tree, options.match);
  const TreeBuildOptions build = [&] {
    try {
      return BuildOptionsOf(tree);
    } catch (const std::exception&) {
      return TreeBuildOptions::Preset("tiny");
    }
  }();
  const LeafDistanceTransforms leaf_dts(tree, build.view.orientation_bins, build.orientation_tolerance_bins,
                                        build.dt_truncation, build.dt_margin,
                                        LeafDistanceTransforms::DefaultMaxBytes());

  // Truth per view.
  std::vector<ViewTruth> truth(views.size());
  for (std::size_t v = 0; v < views.size(); ++v) {
    if (!views[v].features) throw std::invalid_argument("TrainLikelihoods: a view has no features");
    const auto leaf = tree.FindLeaf(views[v].true_key);
    if (!leaf || !views[v].features->edges.roi.contains(views[v].true_location)) {
      ++rep.views_skipped;
      continue;
    }
    truth[v].valid = true;
    truth[v].leaf = *leaf;
    truth[v].path = PathOf(tree, parents, *leaf, views[v].true_location, *views[v].features, options.match);
    truth[v].roots = RootLocations(*views[v].features, options.match.grid_steps[0]).size();
  }

  // Pass 1: target scores on the true path, random off-path non-targets.
  std::array<std::vector<double>, kTreeLevels> target, nontarget;
  std::vector<double> select_target;
  std::mt19937 rng(options.seed);
  for (std::size_t v = 0; v < views.size(); ++v) {
    say("matching: random non-targets", static_cast<int>(v), num_views);
    if (!truth[v].valid) continue;
    const ViewFeatures& f = *views[v].features;
    for (int l = 1; l <= kTreeLevels; ++l) {
      const std::uint32_t node = truth[v].path.node[l - 1];
      const cv::Point p = truth[v].path.location[l - 1];
      target[l - 1].push_back(ChamferUni(tree.points(tree.nodes()[node]), subsample[l - 1], p.x, p.y, f.dt));
      const auto lvl = tree.level(l);
      const std::uint32_t begin = tree.level_begin(l);
      const std::vector<cv::Point> roots = RootLocations(f, options.match.grid_steps[0]);
      if (roots.empty()) continue;
      std::uniform_int_distribution<std::size_t> pick_node(0, lvl.size() - 1), pick_loc(0, roots.size() - 1);
      for (int s = 0; s < options.random_samples_per_level; ++s) {
        const auto n = static_cast<std::uint32_t>(begin + pick_node(rng));
        const cv::Point q = roots[pick_loc(rng)];
        if (n == node && std::abs(q.x - p.x) <= options.match.grid_steps[0] &&
            std::abs(q.y - p.y) <= options.match.grid_steps[0])
          continue;
        nontarget[l - 1].push_back(ChamferUni(tree.points(tree.nodes()[n]), subsample[l - 1], q.x, q.y, f.dt));
      }
    }
    const TreeNode& leaf = tree.nodes()[truth[v].leaf];
    select_target.push_back(ChamferBi(tree.points(leaf), *leaf_dts.Get(truth[v].leaf), views[v].true_location.x,
                                      views[v].true_location.y, f.edges, f.dt, options.selection.crop_pixels)
                                .total());
  }
  if (target[0].size() < 2)
    throw std::runtime_error("TrainLikelihoods: fewer than 2 usable training views (the true poses are not in the tree)");

  MatchLikelihoods m;
  auto fit_all = [&] {
    for (int l = 0; l < kTreeLevels; ++l) {
      m.target[l] = FitDensity(target[l], options.histogram_bins);
      m.nontarget[l] = FitDensity(nontarget[l], options.histogram_bins);
    }
    m.BuildRatios();
  };
  auto calibrate_tau = [&] {
    std::array<std::vector<double>, kTreeLevels> path_post;
    for (std::size_t v = 0; v < views.size(); ++v) {
      if (!truth[v].valid) continue;
      const auto lp = PathLogPosteriors(tree, *views[v].features, truth[v], m, options.match, subsample);
      for (int l = 0; l < kTreeLevels; ++l) path_post[l].push_back(lp[l]);
    }
    for (int l = 0; l < kTreeLevels; ++l) {
      const double q = Quantile(path_post[l], options.tau_quantile);
      m.tau[l] = std::clamp(std::exp(q), 1e-300, 1.0);
    }
  };
  fit_all();
  calibrate_tau();

  // Pass 2 (and later): the traversal's own off-path evaluations.
  std::array<std::int64_t, kTreeLevels> pass1_counts{};
  for (int l = 0; l < kTreeLevels; ++l) pass1_counts[l] = static_cast<std::int64_t>(nontarget[l].size());
  std::vector<double> select_nontarget;
  std::vector<std::vector<double>> select_nontarget_top(tree.level(1).size());
  MatchOptions budgeted = options.match;
  budgeted.max_evaluations = options.max_evaluations_per_view;
  std::vector<std::vector<LeafMatch>> last_matches(views.size());
  for (int pass = 0; pass < options.max_traversal_passes; ++pass) {
    for (auto& n : nontarget) n.clear();
    int over_budget = 0;
    const std::string stage = "matching: traversal pass " + std::to_string(pass + 1);
    for (std::size_t v = 0; v < views.size(); ++v) {
      say(stage, static_cast<int>(v), num_views);
      if (!truth[v].valid) continue;
      const ViewFeatures& f = *views[v].features;
      const TruePath& path = truth[v].path;
      tbb::enumerable_thread_specific<std::array<std::vector<double>, kTreeLevels>> per_thread;
      const auto observer = [&](int level, std::uint32_t node, int x, int y, float o, double) {
        if (node == path.node[level - 1] && x == path.location[level - 1].x && y == path.location[level - 1].y)
          return;
        const std::uint64_t h = Mix((static_cast<std::uint64_t>(node) << 32) ^
                                    (static_cast<std::uint64_t>(static_cast<std::uint32_t>(x)) << 16) ^
                                    static_cast<std::uint64_t>(static_cast<std::uint32_t>(y)) ^
                                    (static_cast<std::uint64_t>(v) << 48));
        // Levels 1-2 see few evaluations: all are kept; deeper levels are thinned.
        if (level > 2 && h % static_cast<std::uint64_t>(options.observe_every) != 0) return;
        per_thread.local()[level - 1].push_back(o);
      };
      MatchStats stats;
      const std::vector<LeafMatch> matches = MatchView(tree, f, &m, budgeted, &stats, observer);
      if (stats.budget_exhausted) ++over_budget;
      std::array<std::vector<double>, kTreeLevels> local;
      for (const auto& t : per_thread)
        for (int l = 0; l < kTreeLevels; ++l) local[l].insert(local[l].end(), t[l].begin(), t[l].end());
      for (int l = 0; l < kTreeLevels; ++l) {
        std::sort(local[l].begin(), local[l].end());  // thread order must not matter
        Cap(&local[l], options.max_samples_per_view, options.seed + 1000u * static_cast<std::uint32_t>(v + 1) +
                                                         static_cast<std::uint32_t>(l));
        nontarget[l].insert(nontarget[l].end(), local[l].begin(), local[l].end());
      }
      // Pose-selection non-targets: a uniform sample of the view's leaf
      // matches other than the true leaf (here or nearby). The best-ranked
      // matches would be a sample biased towards good scores: most of them
      // are poses close to the truth at the true location, which would put
      // the non-target density left of the target one and invert (E8).
      last_matches[v].clear();
      for (const LeafMatch& lm : matches)
        if (lm.leaf != truth[v].leaf) last_matches[v].push_back(lm);
      if (static_cast<int>(last_matches[v].size()) > options.max_selection_samples_per_view) {
        std::mt19937 sample_rng(options.seed + 7919u * static_cast<std::uint32_t>(v + 1));
        std::shuffle(last_matches[v].begin(), last_matches[v].end(), sample_rng);
        last_matches[v].resize(static_cast<std::size_t>(options.max_selection_samples_per_view));
      }
    }
    // Keep the pass-1 samples for levels the traversal never reached.
    for (int l = 0; l < kTreeLevels; ++l) {
      if (nontarget[l].size() < 20) {
        rep.nontarget_samples[l] = pass1_counts[l];  // the first-pass fit is kept
        continue;
      }
      rep.nontarget_samples[l] = 0;
      Cap(&nontarget[l], options.max_samples_per_density, options.seed + static_cast<std::uint32_t>(l));
      m.nontarget[l] = FitDensity(nontarget[l], options.histogram_bins);
    }
    m.BuildRatios();
    calibrate_tau();
    rep.traversal_passes = pass + 1;
    rep.views_over_budget = over_budget;
    if (over_budget == 0) break;
  }
  {
    // Bi-directional scores of the kept matches (per-leaf distance
    // transforms are built on first use, in parallel).
    std::vector<std::pair<std::size_t, std::size_t>> jobs;
    for (std::size_t v = 0; v < views.size(); ++v)
      for (std::size_t k = 0; k < last_matches[v].size(); ++k) jobs.emplace_back(v, k);
    std::vector<double> scores(jobs.size());
    say("selection scores", 0, static_cast<int>(jobs.size()));
    tbb::parallel_for(std::size_t{0}, jobs.size(), [&](std::size_t j) {
      const ViewFeatures& f = *views[jobs[j].first].features;
      const LeafMatch& lm = last_matches[jobs[j].first][jobs[j].second];
      scores[j] = ChamferBi(tree.points(tree.nodes()[lm.leaf]), *leaf_dts.Get(lm.leaf), lm.x, lm.y, f.edges, f.dt,
                            options.selection.crop_pixels)
                      .total();
    });
    for (std::size_t j = 0; j < jobs.size(); ++j) {
      const LeafMatch& lm = last_matches[jobs[j].first][jobs[j].second];
      select_nontarget.push_back(scores[j]);
      select_nontarget_top[tree.nodes()[lm.leaf].top].push_back(scores[j]);
    }
  }

  // The report's match statistics with the final likelihoods.
  std::int64_t found = 0;
  double rank_sum = 0, matches_sum = 0;
  for (std::size_t v = 0; v < views.size(); ++v) {
    say("match statistics", static_cast<int>(v), num_views);
    if (!truth[v].valid) continue;
    const std::vector<LeafMatch> matches = MatchView(tree, *views[v].features, &m, budgeted);
    matches_sum += static_cast<double>(matches.size());
    for (std::size_t r = 0; r < matches.size(); ++r) {
      const LeafMatch& lm = matches[r];
      if (lm.leaf == truth[v].leaf && std::abs(lm.x - views[v].true_location.x) <= 2 &&
          std::abs(lm.y - views[v].true_location.y) <= 2) {
        ++found;
        rank_sum += static_cast<double>(r + 1);
        break;
      }
    }
  }

  SelectionLikelihoods s;
  s.target = FitDensity(select_target, DensityFamily::kLogNormal);  // exemplar.md §7: one log-normal
  if (select_nontarget.size() < 20) {
    // Too few matches to learn from: the non-target is the random-location score.
    select_nontarget.clear();
    for (std::size_t v = 0; v < views.size(); ++v) {
      if (!truth[v].valid) continue;
      const ViewFeatures& f = *views[v].features;
      const std::vector<cv::Point> roots = RootLocations(f, options.match.grid_steps[0]);
      std::uniform_int_distribution<std::size_t> pick_loc(0, roots.size() - 1);
      const auto leaves = tree.level(kTreeLevels);
      std::uniform_int_distribution<std::size_t> pick_leaf(0, leaves.size() - 1);
      for (int k = 0; k < 50 && !roots.empty(); ++k) {
        const auto n = static_cast<std::uint32_t>(tree.level_begin(kTreeLevels) + pick_leaf(rng));
        const cv::Point q = roots[pick_loc(rng)];
        select_nontarget.push_back(ChamferBi(tree.points(tree.nodes()[n]), *leaf_dts.Get(n), q.x, q.y, f.edges, f.dt,
                                             options.selection.crop_pixels)
                                       .total());
      }
    }
  }
  Cap(&select_nontarget, options.max_samples_per_density, options.seed + 11u);
  s.nontarget_pooled = FitDensity(select_nontarget, options.histogram_bins);
  s.nontarget_by_top.resize(select_nontarget_top.size());
  for (std::size_t k = 0; k < select_nontarget_top.size(); ++k) {
    if (static_cast<int>(select_nontarget_top[k].size()) < options.min_samples_per_top) continue;
    Cap(&select_nontarget_top[k], options.max_samples_per_density, options.seed + 100u + static_cast<std::uint32_t>(k));
    s.nontarget_by_top[k] = FitDensity(select_nontarget_top[k], options.histogram_bins);
    ++rep.tops_with_own_nontarget;
  }

  DensitySet set;
  m.AddTo(&set);
  s.AddTo(&set);
  set.provenance()["match.training_views"] = std::to_string(views.size() - static_cast<std::size_t>(rep.views_skipped));
  for (int l = 0; l < kTreeLevels; ++l) {
    rep.target_samples[l] = static_cast<std::int64_t>(target[l].size());
    if (rep.nontarget_samples[l] == 0) rep.nontarget_samples[l] = static_cast<std::int64_t>(nontarget[l].size());
    rep.tau[l] = m.tau[l];
  }
  rep.selection_target_samples = static_cast<std::int64_t>(select_target.size());
  rep.selection_nontarget_samples = static_cast<std::int64_t>(select_nontarget.size());
  rep.true_leaf_found = static_cast<int>(found);
  rep.mean_true_leaf_rank = found > 0 ? rank_sum / static_cast<double>(found) : 0;
  const int used = rep.views - rep.views_skipped;
  rep.mean_leaf_matches = used > 0 ? matches_sum / used : 0;
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (report) *report = rep;
  return set;
}

}  // namespace mvpose::exemplar
