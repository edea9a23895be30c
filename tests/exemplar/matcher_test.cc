#include "mvpose/exemplar/matcher.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <numbers>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "mvpose/exemplar/chamfer.h"
#include "mvpose/exemplar/exemplar_renderer.h"
#include "mvpose/exemplar/pose_space.h"
#include "mvpose/exemplar/tree_builder.h"
#include "mvpose/sq/body.h"
#include "exemplar_test_utils.h"
#include "test_utils.h"

namespace mvpose::exemplar {
namespace {

using mvpose::testing::kNoParent;
using mvpose::testing::MakeDensity;
using mvpose::testing::MakeFrame;
using mvpose::testing::SyntheticFrame;
using mvpose::testing::Tiny;
using mvpose::testing::TinyTree;

// ------------------------------------------------------------ grid helpers

TEST(ChildOffsets, ValuesOfTheMethodsGrid) {
  EXPECT_EQ(ChildOffsets(6, 3), (std::vector<int>{0, 3}));
  EXPECT_EQ(ChildOffsets(3, 1), (std::vector<int>{-1, 0, 1}));
  EXPECT_EQ(ChildOffsets(1, 1), (std::vector<int>{0}));
}

TEST(ChildOffsets, PartitionTheParentCell) {
  for (int step = 1; step <= 12; ++step) {
    for (int child = 1; child <= step; ++child) {
      SCOPED_TRACE(std::to_string(step) + " -> " + std::to_string(child));
      const std::vector<int> off = ChildOffsets(step, child);
      ASSERT_FALSE(off.empty());
      // Brute force: the multiples of child in (-step/2, step/2].
      std::vector<int> expected;
      for (int k = -step; k <= step; ++k)
        if (2 * k * child > -step && 2 * k * child <= step) expected.push_back(k * child);
      if (expected.empty()) expected.push_back(0);
      EXPECT_EQ(off, expected);
      // Where child divides step, the children's cells tile the parent's:
      // step / child offsets, spaced by child.
      if (step % child == 0) {
        EXPECT_EQ(static_cast<int>(off.size()), step / child);
      }
    }
  }
}

// A view over `roi` with a few edge points and an optional location mask.
ViewFeatures HandMadeView(const cv::Rect& roi, const cv::Mat1b& mask) {
  std::vector<EdgePoint> pts;
  for (int k = 0; k < 10; ++k)
    pts.push_back({static_cast<std::int16_t>(roi.x + 3 * k), static_cast<std::int16_t>(roi.y + 2 * k),
                   static_cast<std::uint8_t>(k % kDefaultOrientationBins), 0});
  ViewFeatures v;
  v.edges = EdgeMapFromPoints(pts, roi, kDefaultOrientationBins);
  v.dt = OrientedDistanceTransform::Compute(v.edges, 1, 30.f);
  v.location_mask = mask;
  return v;
}

TEST(RootLocations, RespectTheMaskAndTheGrid) {
  std::mt19937 rng(mvpose::testing::TestSeed());
  const cv::Rect roi(13, -7, 47, 38);
  cv::Mat1b mask(roi.size());
  std::bernoulli_distribution on(0.4);
  for (int y = 0; y < mask.rows; ++y)
    for (int x = 0; x < mask.cols; ++x) mask(y, x) = on(rng) ? 255 : 0;
  for (int step : {1, 3, 6, 7}) {
    SCOPED_TRACE("step " + std::to_string(step));
    // Without a mask: the whole grid, row-major.
    const ViewFeatures open = HandMadeView(roi, cv::Mat1b());
    std::vector<cv::Point> expected;
    for (int y = roi.y; y < roi.br().y; y += step)
      for (int x = roi.x; x < roi.br().x; x += step) expected.emplace_back(x, y);
    EXPECT_EQ(RootLocations(open, step), expected);
    EXPECT_EQ(expected.size(), static_cast<std::size_t>(((roi.width + step - 1) / step) * ((roi.height + step - 1) / step)));
    // With the mask: exactly the grid points whose mask is set.
    const ViewFeatures masked = HandMadeView(roi, mask);
    std::vector<cv::Point> expected_masked;
    for (const cv::Point& p : expected)
      if (mask(p.y - roi.y, p.x - roi.x)) expected_masked.push_back(p);
    EXPECT_EQ(RootLocations(masked, step), expected_masked);
    for (const cv::Point& p : RootLocations(masked, step)) EXPECT_TRUE(masked.LocationAllowed(p.x, p.y));
  }
  const ViewFeatures masked = HandMadeView(roi, mask);
  EXPECT_FALSE(masked.LocationAllowed(roi.x - 1, roi.y));
  EXPECT_FALSE(masked.LocationAllowed(roi.x, roi.br().y));
}

// ------------------------------------------------------------ posterior

double NormalPdf(double x, double mu, double sigma) {
  return std::exp(-0.5 * (x - mu) * (x - mu) / (sigma * sigma)) / (sigma * std::sqrt(2 * std::numbers::pi));
}
double LogNormalPdf(double x, double mu, double sigma) {
  const double z = std::log(x) - mu;
  return std::exp(-0.5 * z * z / (sigma * sigma)) / (x * sigma * std::sqrt(2 * std::numbers::pi));
}
double HandPdf(const Density& d, double x) {
  return d.family == DensityFamily::kNormal ? NormalPdf(x, d.mu, d.sigma) : LogNormalPdf(x, d.mu, d.sigma);
}

// Target mean < non-target mean, per level.
MatchLikelihoods TestLikelihoods(DensityFamily family) {
  MatchLikelihoods m;
  for (int l = 0; l < kTreeLevels; ++l) {
    if (family == DensityFamily::kNormal) {
      m.target[l] = MakeDensity(family, 2.0 - 0.2 * l, 1.5);
      m.nontarget[l] = MakeDensity(family, 6.5 - 0.3 * l, 1.5);
    } else {
      m.target[l] = MakeDensity(family, std::log(2.0) - 0.05 * l, 0.5);
      m.nontarget[l] = MakeDensity(family, std::log(6.0), 0.5);
    }
  }
  return m;
}

TEST(LogPosterior, EqualsTheRecursionE5ToE7) {
  for (DensityFamily family : {DensityFamily::kNormal, DensityFamily::kLogNormal}) {
    const MatchLikelihoods m = TestLikelihoods(family);
    for (int level = 1; level <= kTreeLevels; ++level) {
      for (double o_requested : {0.5, 1.7, 3.0, 4.25, 7.0}) {
        // The score is a float: evaluate the formula at the value passed.
        const double o = static_cast<double>(static_cast<float>(o_requested));
        for (double rho : {0.5, 0.1, 1e-3, 1e-6}) {
          for (double parent_post : {1.0, 0.9, 0.2, 1e-4}) {
            SCOPED_TRACE("family " + std::string(DensityFamilyName(family)) + " level " + std::to_string(level) +
                         " O " + std::to_string(o) + " rho " + std::to_string(rho) + " P+ " +
                         std::to_string(parent_post));
            const double pt = HandPdf(m.target[level - 1], o), pn = HandPdf(m.nontarget[level - 1], o);
            double alpha;
            if (level == 1) {
              alpha = (1 - rho) / rho * pn / pt;  // (E7), p(s+_1) = rho
            } else {
              // (E6) with p(s+|s+) = rho, p(s-|s+) = 1 - rho, p(s-|s-) = 1 and
              // the level's target / non-target densities for the three
              // transitions.
              const double p_plus = parent_post, p_minus = 1 - parent_post;
              alpha = (p_plus * pn * (1 - rho) + p_minus * pn) / (p_plus * pt * rho);
            }
            const double expected = std::log(1.0 / (1.0 + alpha));  // (E5)
            const double got =
                LogPosterior(level, static_cast<float>(o), std::log(parent_post), rho, m);
            EXPECT_NEAR(got, expected, 1e-10 * std::max(1.0, std::abs(expected)));
            EXPECT_LE(got, 0.0);
          }
        }
      }
    }
  }
}

TEST(LogPosterior, LowerChamferGivesHigherPosterior) {
  for (DensityFamily family : {DensityFamily::kNormal, DensityFamily::kLogNormal}) {
    const MatchLikelihoods m = TestLikelihoods(family);
    for (int level = 1; level <= kTreeLevels; ++level) {
      for (double parent : {0.0, -0.5, -5.0}) {
        double previous = std::numeric_limits<double>::infinity();
        for (double o = 0.5; o <= 9.0; o += 0.25) {
          const double p = LogPosterior(level, static_cast<float>(o), parent, 0.01, m);
          EXPECT_LT(p, previous) << DensityFamilyName(family) << " level " << level << " O " << o;
          previous = p;
        }
      }
      // And a better parent gives a better child (l > 1).
      if (level > 1) {
        EXPECT_GT(LogPosterior(level, 2.f, std::log(0.9), 0.01, m), LogPosterior(level, 2.f, std::log(0.1), 0.01, m));
      }
    }
  }
}

// ------------------------------------------------------------ matching a synthetic frame

struct ObservedEvaluation {
  int level;
  std::uint32_t node;
  int x, y;
  float chamfer;
  double log_posterior;
};

struct MatchRun {
  std::vector<LeafMatch> matches;
  MatchStats stats;
  std::vector<ObservedEvaluation> evaluations;
};

MatchRun RunMatch(const ExemplarTree& tree, const ViewFeatures& view, const MatchLikelihoods* likelihoods,
                  const MatchOptions& options) {
  MatchRun run;
  std::mutex mutex;
  run.matches = MatchView(tree, view, likelihoods, options, &run.stats,
                          [&](int level, std::uint32_t node, int x, int y, float chamfer, double log_post) {
                            std::lock_guard<std::mutex> lock(mutex);
                            run.evaluations.push_back({level, node, x, y, chamfer, log_post});
                          });
  return run;
}

// Rank (1-based) of the first leaf match of `leaf` within `radius` px of
// `truth` (Chebyshev), 0 if none.
int RankOf(const std::vector<LeafMatch>& matches, std::uint32_t leaf, const cv::Point& truth, int radius) {
  for (std::size_t i = 0; i < matches.size(); ++i)
    if (matches[i].leaf == leaf && std::abs(matches[i].x - truth.x) <= radius && std::abs(matches[i].y - truth.y) <= radius)
      return static_cast<int>(i) + 1;
  return 0;
}

class SyntheticFrameMatching : public ::testing::Test {
 protected:
  static std::vector<std::uint64_t> TestKeys(std::uint32_t seed, int n) {
    const ExemplarTree& tree = *Tiny().tree;
    std::mt19937 rng(seed);
    std::uniform_int_distribution<std::size_t> pick(0, tree.leaf_pose_keys().size() - 1);
    std::vector<std::uint64_t> keys;
    for (int i = 0; i < n; ++i) keys.push_back(tree.leaf_pose_keys()[pick(rng)]);
    return keys;
  }
};

TEST_F(SyntheticFrameMatching, TrueLeafIsFoundNearTheTrueOriginInFallbackMode) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const std::uint32_t seed = mvpose::testing::TestSeed();
  std::mt19937 rng(seed);
  const std::vector<std::uint64_t> keys = TestKeys(seed, 8);
  std::uniform_int_distribution<int> shift(-9, 9);
  int found = 0;
  double rank_sum = 0, matches_sum = 0, seconds = 0;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    SCOPED_TRACE("pose key " + std::to_string(keys[i]));
    const SyntheticFrame f = MakeFrame(*t.renderer, t.space->PoseOf(keys[i]), cv::Point(37, 21),
                                       cv::Point(shift(rng), shift(rng)), &rng);
    const ViewFeatures view = ComputeViewFeatures(f.image, f.foreground, f.roi, FeatureOptions{});
    MatchStats stats;
    const std::vector<LeafMatch> matches = MatchView(tree, view, nullptr, MatchOptions{}, &stats);
    const std::uint32_t leaf = *tree.FindLeaf(keys[i]);
    const int rank = RankOf(matches, leaf, f.truth, 2);
    std::cout << "[ frame    ] key " << keys[i] << ": " << matches.size() << " leaf matches, true leaf rank "
              << rank << "; " << stats.ToString() << std::endl;
    EXPECT_GT(rank, 0) << "the true leaf is not among the " << matches.size() << " leaf matches within 2 px";
    if (rank > 0) {
      ++found;
      rank_sum += rank;
    }
    matches_sum += static_cast<double>(matches.size());
    seconds += stats.seconds;
  }
  std::cout << "[ summary  ] true leaf found in " << found << " of " << keys.size() << " frames, mean rank "
            << (found ? rank_sum / found : 0) << ", mean leaf matches " << matches_sum / keys.size() << ", "
            << 1e3 * seconds / keys.size() << " ms per frame" << std::endl;
}

// Runs one frame with the observer and checks the statistics, the scores,
// the order and the NMS against a reconstruction from the observed
// evaluations.
void CheckRunConsistency(const ExemplarTree& tree, const std::vector<std::uint32_t>& parent, const ViewFeatures& view,
                         const MatchLikelihoods* likelihoods, const MatchOptions& options, const MatchRun& run) {
  const std::array<int, kTreeLevels> subsample = LevelSubsample(tree, options);
  EXPECT_EQ(subsample, Tiny().options.subsample);
  // Counts per level.
  std::array<std::int64_t, kTreeLevels> evaluated{}, passed{};
  std::vector<LeafMatch> before_nms;
  // (level, node, x, y) -> passed, log posterior.
  std::map<std::tuple<int, std::uint32_t, int, int>, std::pair<bool, double>> by_key;
  const auto passes = [&](const ObservedEvaluation& e) {
    return likelihoods ? e.log_posterior >= std::log(likelihoods->tau[e.level - 1])
                       : e.chamfer <= options.chamfer_fallback[e.level - 1];
  };
  int rechecked = 0;
  for (const ObservedEvaluation& e : run.evaluations) {
    ++evaluated[e.level - 1];
    const bool ok = passes(e);
    if (ok) ++passed[e.level - 1];
    if (ok && e.level == kTreeLevels) before_nms.push_back({e.node, e.x, e.y, e.chamfer, e.log_posterior});
    EXPECT_EQ(tree.nodes()[e.node].level, e.level);
    EXPECT_TRUE(by_key.emplace(std::make_tuple(e.level, e.node, e.x, e.y), std::make_pair(ok, e.log_posterior)).second)
        << "(node, location) evaluated twice";
    if (rechecked < 2000 && (rechecked++ % 7 == 0)) {
      EXPECT_EQ(e.chamfer, ChamferUni(tree.points(tree.nodes()[e.node]), subsample[e.level - 1], e.x, e.y, view.dt));
    }
  }
  EXPECT_EQ(run.stats.evaluated, evaluated);
  EXPECT_EQ(run.stats.passed, passed);
  const std::size_t roots = RootLocations(view, options.grid_steps[0]).size();
  EXPECT_EQ(run.stats.root_locations, static_cast<std::int64_t>(roots));
  EXPECT_EQ(evaluated[0], static_cast<std::int64_t>(roots * tree.level(1).size()));
  EXPECT_EQ(run.stats.leaf_matches_before_nms, passed[kTreeLevels - 1]);
  EXPECT_EQ(run.stats.leaf_matches, static_cast<std::int64_t>(run.matches.size()));
  std::int64_t poses = 0;
  for (const LeafMatch& m : run.matches) poses += tree.nodes()[m.leaf].num_poses;
  EXPECT_EQ(run.stats.poses, poses);

  // Every evaluation below level 1 has its parent, at a grid location one
  // child offset away, passed; the expected number of child evaluations.
  std::array<std::int64_t, kTreeLevels> expected_children{};
  for (const ObservedEvaluation& e : run.evaluations) {
    if (e.level == kTreeLevels || !passes(e)) continue;
    const auto off = ChildOffsets(options.grid_steps[e.level - 1], options.grid_steps[e.level]);
    std::int64_t in_roi = 0;
    for (int dy : off)
      for (int dx : off) in_roi += view.edges.roi.contains(cv::Point(e.x + dx, e.y + dy)) ? 1 : 0;
    expected_children[e.level] += in_roi * tree.nodes()[e.node].num_children;
  }
  // Brute-force NMS per node in rank order (at most `cap` kept, 0 = all).
  const auto suppress = [&](std::vector<LeafMatch> list, int cap) {
    std::sort(list.begin(), list.end(), [&](const LeafMatch& a, const LeafMatch& b) {
      if (likelihoods && a.log_posterior != b.log_posterior) return a.log_posterior > b.log_posterior;
      return std::tie(a.chamfer, a.leaf, a.y, a.x) < std::tie(b.chamfer, b.leaf, b.y, b.x);
    });
    std::vector<LeafMatch> kept;
    for (const LeafMatch& m : list) {
      bool suppressed = false;
      for (const LeafMatch& k : kept)
        suppressed |= k.leaf == m.leaf && std::abs(k.x - m.x) <= options.nms_pixels &&
                      std::abs(k.y - m.y) <= options.nms_pixels;
      if (!suppressed) kept.push_back(m);
      if (cap > 0 && static_cast<int>(kept.size()) == cap) break;
    }
    return kept;
  };
  if (options.nms_above_leaves) {
    // Only the passed level L-1 nodes that survive their NMS have children evaluated.
    std::vector<LeafMatch> parents;
    for (const ObservedEvaluation& e : run.evaluations)
      if (e.level == kTreeLevels - 1 && passes(e)) parents.push_back({e.node, e.x, e.y, e.chamfer, e.log_posterior});
    const std::vector<LeafMatch> kept_parents = suppress(parents, 0);
    EXPECT_EQ(run.stats.parents_after_nms, static_cast<std::int64_t>(kept_parents.size()));
    EXPECT_LT(kept_parents.size(), parents.size()) << "the test frame should have parents to suppress";
    std::set<std::tuple<std::uint32_t, int, int>> kept_at;
    expected_children[kTreeLevels - 1] = 0;
    const auto off = ChildOffsets(options.grid_steps[kTreeLevels - 2], options.grid_steps[kTreeLevels - 1]);
    for (const LeafMatch& k : kept_parents) {
      kept_at.insert({k.leaf, k.x, k.y});
      for (int dy : off)
        for (int dx : off)
          if (view.edges.roi.contains(cv::Point(k.x + dx, k.y + dy)))
            expected_children[kTreeLevels - 1] += tree.nodes()[k.leaf].num_children;
    }
    for (const ObservedEvaluation& e : run.evaluations) {
      if (e.level != kTreeLevels) continue;
      bool from_kept = false;
      for (int dy : off)
        for (int dx : off) from_kept |= kept_at.count({parent[e.node], e.x - dx, e.y - dy}) > 0;
      EXPECT_TRUE(from_kept) << "a leaf of a suppressed parent was evaluated: node " << e.node << " at " << e.x
                             << "," << e.y;
    }
  } else {
    EXPECT_EQ(run.stats.parents_after_nms, 0);
  }
  for (int l = 1; l < kTreeLevels; ++l) EXPECT_EQ(evaluated[l], expected_children[l]) << "level " << l + 1;
  const double root_rho = std::min(0.5, 1.0 / (double(tree.level(1).size()) * double(roots)));
  for (const ObservedEvaluation& e : run.evaluations) {
    if (e.level == 1) {
      if (likelihoods) {
        EXPECT_DOUBLE_EQ(e.log_posterior, LogPosterior(1, e.chamfer, 0.0, root_rho, *likelihoods));
      }
      continue;
    }
    const auto off = ChildOffsets(options.grid_steps[e.level - 2], options.grid_steps[e.level - 1]);
    int parents_found = 0;
    for (int dy : off)
      for (int dx : off) {
        const auto it = by_key.find(std::make_tuple(e.level - 1, parent[e.node], e.x - dx, e.y - dy));
        if (it == by_key.end()) continue;
        ++parents_found;
        EXPECT_TRUE(it->second.first) << "a child of a pruned node was evaluated";
        if (likelihoods) {
          const TreeNode& p = tree.nodes()[parent[e.node]];
          const double rho = std::min(0.5, 1.0 / (double(p.num_children) * double(off.size() * off.size())));
          EXPECT_DOUBLE_EQ(e.log_posterior, LogPosterior(e.level, e.chamfer, it->second.second, rho, *likelihoods));
        }
      }
    EXPECT_EQ(parents_found, 1) << "level " << e.level << " node " << e.node << " at " << e.x << "," << e.y;
  }

  // Order and NMS, by brute force from the observed leaf passes.
  const std::vector<LeafMatch> expected = suppress(before_nms, options.max_leaf_matches);
  ASSERT_EQ(run.matches.size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(run.matches[i].leaf, expected[i].leaf) << i;
    EXPECT_EQ(run.matches[i].x, expected[i].x) << i;
    EXPECT_EQ(run.matches[i].y, expected[i].y) << i;
    EXPECT_EQ(run.matches[i].chamfer, expected[i].chamfer) << i;
    EXPECT_EQ(run.matches[i].log_posterior, expected[i].log_posterior) << i;
  }
  // No two kept matches of one leaf within nms_pixels.
  for (std::size_t i = 0; i < run.matches.size(); ++i)
    for (std::size_t j = i + 1; j < run.matches.size(); ++j)
      if (run.matches[i].leaf == run.matches[j].leaf) {
        EXPECT_FALSE(std::abs(run.matches[i].x - run.matches[j].x) <= options.nms_pixels &&
                     std::abs(run.matches[i].y - run.matches[j].y) <= options.nms_pixels)
            << "matches " << i << " and " << j;
      }
}

TEST_F(SyntheticFrameMatching, StatsScoresOrderAndNmsAreConsistent) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const std::uint32_t seed = mvpose::testing::TestSeed(777);
  std::mt19937 rng(seed);
  const std::vector<std::uint64_t> keys = TestKeys(seed, 2);
  for (std::uint64_t key : keys) {
    SCOPED_TRACE("pose key " + std::to_string(key));
    const SyntheticFrame f = MakeFrame(*t.renderer, t.space->PoseOf(key), cv::Point(-5, 8), cv::Point(3, -4), &rng, 8);
    const ViewFeatures view = ComputeViewFeatures(f.image, f.foreground, f.roi, FeatureOptions{});
    {
      SCOPED_TRACE("fallback");
      MatchOptions options;
      const MatchRun run = RunMatch(tree, view, nullptr, options);
      ASSERT_GT(run.matches.size(), 3u);
      CheckRunConsistency(tree, t.parent, view, nullptr, options, run);
      for (std::size_t i = 1; i < run.matches.size(); ++i) EXPECT_LE(run.matches[i - 1].chamfer, run.matches[i].chamfer);
      // A wider NMS keeps fewer; the cap truncates the same ranking.
      options.nms_pixels = 5;
      const MatchRun wide = RunMatch(tree, view, nullptr, options);
      CheckRunConsistency(tree, t.parent, view, nullptr, options, wide);
      EXPECT_LT(wide.matches.size(), run.matches.size());
      options.nms_pixels = 2;
      options.max_leaf_matches = 3;
      const MatchRun capped = RunMatch(tree, view, nullptr, options);
      CheckRunConsistency(tree, t.parent, view, nullptr, options, capped);
      ASSERT_EQ(capped.matches.size(), 3u);
      for (int i = 0; i < 3; ++i) EXPECT_EQ(capped.matches[i].leaf, run.matches[i].leaf);
    }
    {
      SCOPED_TRACE("with likelihoods");
      MatchLikelihoods m = TestLikelihoods(DensityFamily::kNormal);
      m.tau = {1e-3, 1e-3, 1e-3, 1e-3};
      const MatchRun run = RunMatch(tree, view, &m, MatchOptions{});
      EXPECT_GT(run.matches.size(), 0u);
      CheckRunConsistency(tree, t.parent, view, &m, MatchOptions{}, run);
      for (std::size_t i = 1; i < run.matches.size(); ++i)
        EXPECT_GE(run.matches[i - 1].log_posterior, run.matches[i].log_posterior);
      for (const LeafMatch& lm : run.matches) EXPECT_GE(lm.log_posterior, std::log(m.tau[3]));
      // A cap: the matches under the floor of the leaves' best ones are
      // dropped during the traversal; the result is still the brute-force
      // NMS of every leaf pass, truncated.
      ASSERT_GT(run.stats.leaf_matches_before_nms, 3 * 512) << "the frame should raise the floor during the traversal";
      const int n = static_cast<int>(run.matches.size());
      ASSERT_GT(n, 150);
      for (int cap : {1, 5, 50, n / 3}) {
        SCOPED_TRACE("cap " + std::to_string(cap));
        MatchOptions capped_options;
        capped_options.max_leaf_matches = cap;
        const MatchRun capped = RunMatch(tree, view, &m, capped_options);
        CheckRunConsistency(tree, t.parent, view, &m, capped_options, capped);
        ASSERT_EQ(capped.matches.size(), static_cast<std::size_t>(cap));
      }
    }
  }
}

TEST_F(SyntheticFrameMatching, NmsAboveLeavesEvaluatesTheLeavesOfTheKeptParentsOnly) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const std::uint32_t seed = mvpose::testing::TestSeed(778);
  std::mt19937 rng(seed);
  const std::vector<std::uint64_t> keys = TestKeys(seed, 4);
  std::uniform_int_distribution<int> shift(-9, 9);
  MatchLikelihoods m = TestLikelihoods(DensityFamily::kNormal);
  m.tau = {1e-3, 1e-3, 1e-3, 1e-3};
  std::int64_t leaves_full = 0, leaves_early = 0;
  int found = 0;
  for (std::uint64_t key : keys) {
    SCOPED_TRACE("pose key " + std::to_string(key));
    const SyntheticFrame f =
        MakeFrame(*t.renderer, t.space->PoseOf(key), cv::Point(37, 21), cv::Point(shift(rng), shift(rng)), &rng);
    const ViewFeatures view = ComputeViewFeatures(f.image, f.foreground, f.roi, FeatureOptions{});
    for (const MatchLikelihoods* likelihoods : {static_cast<const MatchLikelihoods*>(nullptr), static_cast<const MatchLikelihoods*>(&m)}) {
      SCOPED_TRACE(likelihoods ? "with likelihoods" : "fallback");
      MatchOptions options;
      const MatchRun full = RunMatch(tree, view, likelihoods, options);
      options.nms_above_leaves = true;
      const MatchRun early = RunMatch(tree, view, likelihoods, options);
      CheckRunConsistency(tree, t.parent, view, likelihoods, options, early);
      // Above the leaves the traversal is the same.
      for (int l = 0; l + 1 < kTreeLevels; ++l) {
        EXPECT_EQ(early.stats.evaluated[l], full.stats.evaluated[l]) << "level " << l + 1;
        EXPECT_EQ(early.stats.passed[l], full.stats.passed[l]) << "level " << l + 1;
      }
      EXPECT_LT(early.stats.evaluated[kTreeLevels - 1], full.stats.evaluated[kTreeLevels - 1]);
      leaves_full += full.stats.evaluated[kTreeLevels - 1];
      leaves_early += early.stats.evaluated[kTreeLevels - 1];
      // The true leaf is still found near its origin: within the NMS
      // radius of a kept parent and that of the leaf.
      if (!likelihoods) {
        const int rank = RankOf(early.matches, *tree.FindLeaf(key), f.truth, 2 * options.nms_pixels);
        EXPECT_GT(rank, 0) << "the true leaf is not among the " << early.matches.size() << " leaf matches";
        found += rank > 0 ? 1 : 0;
      }
    }
  }
  std::cout << "[ summary  ] leaf evaluations " << leaves_full << " -> " << leaves_early
            << " with NMS above the leaves; true leaf found in " << found << " of " << keys.size() << " frames"
            << std::endl;
}

TEST_F(SyntheticFrameMatching, EvaluationBudgetBoundsTheTraversalAndSamplesTheWholeImage) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const std::uint32_t seed = mvpose::testing::TestSeed(4242);
  std::mt19937 rng(seed);
  const std::uint64_t key = TestKeys(seed, 1)[0];
  const SyntheticFrame f = MakeFrame(*t.renderer, t.space->PoseOf(key), cv::Point(6, -3), cv::Point(2, 1), &rng, 8);
  const ViewFeatures view = ComputeViewFeatures(f.image, f.foreground, f.roi, FeatureOptions{});
  MatchOptions options;
  const MatchRun full = RunMatch(tree, view, nullptr, options);
  std::int64_t total = 0;
  for (std::int64_t e : full.stats.evaluated) total += e;
  ASSERT_GT(total, 1000);
  EXPECT_FALSE(full.stats.budget_exhausted);

  // A budget the traversal does not reach changes nothing.
  options.max_evaluations = total + 1;
  const MatchRun roomy = RunMatch(tree, view, nullptr, options);
  EXPECT_FALSE(roomy.stats.budget_exhausted);
  ASSERT_EQ(roomy.matches.size(), full.matches.size());
  for (std::size_t i = 0; i < full.matches.size(); ++i) {
    EXPECT_EQ(roomy.matches[i].leaf, full.matches[i].leaf);
    EXPECT_EQ(roomy.matches[i].x, full.matches[i].x);
    EXPECT_EQ(roomy.matches[i].y, full.matches[i].y);
  }

  // A quarter of it: never more evaluations than the budget, and the root
  // locations evaluated still span the image, not its first rows.
  options.max_evaluations = total / 4;
  const MatchRun tight = RunMatch(tree, view, nullptr, options);
  EXPECT_TRUE(tight.stats.budget_exhausted);
  std::int64_t spent = 0;
  for (std::int64_t e : tight.stats.evaluated) spent += e;
  EXPECT_LE(spent, options.max_evaluations);
  EXPECT_EQ(static_cast<std::int64_t>(tight.evaluations.size()), spent);
  int y_min_full = INT32_MAX, y_max_full = INT32_MIN, y_min = INT32_MAX, y_max = INT32_MIN;
  for (const ObservedEvaluation& e : full.evaluations) {
    if (e.level != 1) continue;
    y_min_full = std::min(y_min_full, e.y);
    y_max_full = std::max(y_max_full, e.y);
  }
  for (const ObservedEvaluation& e : tight.evaluations) {
    if (e.level != 1) continue;
    y_min = std::min(y_min, e.y);
    y_max = std::max(y_max, e.y);
  }
  ASSERT_GT(y_max_full, y_min_full);
  EXPECT_GE(y_max - y_min, 0.8 * (y_max_full - y_min_full));
  // What the budget let through is scored as without it.
  for (const LeafMatch& m : tight.matches) {
    const auto it = std::find_if(full.matches.begin(), full.matches.end(), [&](const LeafMatch& o) {
      return o.leaf == m.leaf && o.x == m.x && o.y == m.y;
    });
    if (it != full.matches.end()) {
      EXPECT_FLOAT_EQ(it->chamfer, m.chamfer);
    }
  }
  options.max_evaluations = -1;
  EXPECT_FALSE(options.IsValid());
}

TEST(MatchView, RejectsBadInput) {
  const TinyTree& t = Tiny();
  const ViewFeatures view = HandMadeView(cv::Rect(0, 0, 40, 40), cv::Mat1b());
  MatchOptions bad;
  bad.grid_steps = {3, 6, 1, 1};
  EXPECT_FALSE(bad.IsValid());
  EXPECT_THROW(MatchView(*t.tree, view, nullptr, bad), std::invalid_argument);
  bad = MatchOptions{};
  bad.nms_pixels = -1;
  EXPECT_THROW(MatchView(*t.tree, view, nullptr, bad), std::invalid_argument);
  EXPECT_THROW(MatchView(*t.tree, ViewFeatures{}, nullptr, MatchOptions{}), std::invalid_argument);
}

TEST(MatchLikelihoods, DensitySetRoundTrip) {
  MatchLikelihoods m = TestLikelihoods(DensityFamily::kLogNormal);
  m.target[2] = MakeDensity(DensityFamily::kNormal, 1.25, 0.75);
  m.tau = {0.123456789012345678, 1e-250, 0.5, 1.0};
  DensitySet set;
  m.AddTo(&set);
  EXPECT_TRUE(MatchLikelihoods::PresentIn(set));
  const DensitySet back = DensitySet::FromJson(set.ToJson(), "test");
  const MatchLikelihoods r = MatchLikelihoods::FromDensitySet(back);
  for (int l = 0; l < kTreeLevels; ++l) {
    EXPECT_EQ(r.target[l].family, m.target[l].family);
    EXPECT_EQ(r.target[l].mu, m.target[l].mu);
    EXPECT_EQ(r.target[l].sigma, m.target[l].sigma);
    EXPECT_EQ(r.nontarget[l].family, m.nontarget[l].family);
    EXPECT_EQ(r.nontarget[l].mu, m.nontarget[l].mu);
    EXPECT_EQ(r.nontarget[l].sigma, m.nontarget[l].sigma);
    EXPECT_EQ(r.tau[l], m.tau[l]) << "level " << l + 1;
  }
  DensitySet no_tau = back;
  no_tau.provenance().erase("match.tau");
  EXPECT_FALSE(MatchLikelihoods::PresentIn(no_tau));
  EXPECT_THROW(MatchLikelihoods::FromDensitySet(no_tau), std::runtime_error);
  DensitySet bad_tau = back;
  bad_tau.provenance()["match.tau"] = "0.1 0.2 0";
  EXPECT_THROW(MatchLikelihoods::FromDensitySet(bad_tau), std::runtime_error);
}

}  // namespace
}  // namespace mvpose::exemplar
