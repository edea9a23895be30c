#include "mvpose/exemplar/pose_selection.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <iostream>
#include <map>
#include <tuple>
#include <memory>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "mvpose/exemplar/chamfer.h"
#include "mvpose/exemplar/exemplar_renderer.h"
#include "mvpose/exemplar/pose_space.h"
#include "mvpose/exemplar/tree_builder.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/kinematics.h"
#include "exemplar_test_utils.h"
#include "test_utils.h"

namespace mvpose::exemplar {
namespace {

using Locations = std::array<Eigen::Vector3d, sq::kNumLocations>;

using mvpose::testing::MakeDensity;
using mvpose::testing::Tiny;
using mvpose::testing::TinyTree;

// A rendered tree pose pasted into a noisy image with two clutter
// rectangles; the foreground is the silhouette.
ViewFeatures FrameOf(const TinyTree& t, std::uint64_t key, std::mt19937* rng, cv::Point* truth) {
  cv::Point origin;
  const cv::Mat1b sil = t.renderer->Silhouette(t.space->PoseOf(key), &origin);
  const int margin = 20;
  const cv::Rect roi(11, 17, sil.cols + 2 * margin, sil.rows + 2 * margin);
  cv::Mat1b image(roi.size(), 80), fg = cv::Mat1b::zeros(roi.size());
  cv::rectangle(image, cv::Rect(5, 9, 30, 18), cv::Scalar(200), cv::FILLED);
  cv::rectangle(image, cv::Rect(roi.width - 40, roi.height / 2, 25, 30), cv::Scalar(30), cv::FILLED);
  sil.copyTo(fg(cv::Rect(margin, margin, sil.cols, sil.rows)));
  image.setTo(cv::Scalar(170), fg);
  std::normal_distribution<double> n(0.0, 3.0);
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) image(y, x) = cv::saturate_cast<std::uint8_t>(image(y, x) + n(*rng));
  *truth = roi.tl() + cv::Point(margin, margin) + origin;
  return ComputeViewFeatures(image, fg, roi, FeatureOptions{});
}

double HandPdf(const Density& d, double x) {
  const double s2pi = d.sigma * std::sqrt(2 * std::numbers::pi);
  if (d.family == DensityFamily::kNormal) return std::exp(-0.5 * std::pow((x - d.mu) / d.sigma, 2)) / s2pi;
  return std::exp(-0.5 * std::pow((std::log(x) - d.mu) / d.sigma, 2)) / (x * s2pi);
}

SelectionLikelihoods TestSelectionLikelihoods(int num_top) {
  SelectionLikelihoods s;
  s.target = MakeDensity(DensityFamily::kLogNormal, std::log(3.0), 0.4);
  s.nontarget_pooled = MakeDensity(DensityFamily::kNormal, 12.0, 4.0);
  s.nontarget_by_top.resize(static_cast<std::size_t>(num_top));
  s.nontarget_by_top[0] = MakeDensity(DensityFamily::kLogNormal, std::log(9.0), 0.3);
  return s;
}

// ------------------------------------------------------------ (E8)

TEST(LogPosePosterior, EqualsE8) {
  const double all = 12184;
  for (double pt : {0.3, 0.05, 1e-4}) {
    for (double pn : {0.2, 0.01, 1e-6}) {
      for (double n : {1.0, 3.0, 17.0, 500.0, all}) {
        const double expected = std::log(pt / (pt * n + pn * (all - n)));  // (E8)
        EXPECT_NEAR(LogPosePosterior(std::log(pt), std::log(pn), n, all), expected, 1e-12 * std::abs(expected))
            << "p+ " << pt << " p- " << pn << " |Pi_s| " << n;
      }
    }
  }
  // (E8) only depends on the likelihood ratio: stable far below the
  // range of doubles.
  for (double shift : {-700.0, -5000.0, 300.0}) {
    EXPECT_NEAR(LogPosePosterior(std::log(0.3) + shift, std::log(0.02) + shift, 7, all),
                std::log(0.3 / (0.3 * 7 + 0.02 * (all - 7))), 1e-9)
        << "shift " << shift;
  }
  // Never above 1 / |Pi_s|.
  EXPECT_LE(LogPosePosterior(0.0, -50.0, 9, all), -std::log(9.0) + 1e-12);
}

TEST(LogPosePosterior, ImplicitViewpointSelection) {
  const double all = 1e5;
  // Equal likelihoods p(O|s+) > p(O|s-) at every leaf: a larger |Pi_s|
  // gives every one of its poses a lower posterior.
  double previous = std::numeric_limits<double>::infinity();
  for (double n : {1.0, 2.0, 5.0, 20.0, 100.0, 1000.0}) {
    const double p = LogPosePosterior(std::log(0.4), std::log(0.01), n, all);
    EXPECT_LT(p, previous) << "|Pi_s| = " << n;
    previous = p;
  }
  // Equal target and non-target: the uniform prior 1 / |Pi|.
  for (double n : {1.0, 30.0, 999.0}) EXPECT_NEAR(LogPosePosterior(-2.0, -2.0, n, all), -std::log(all), 1e-12);
}

TEST(LeafPoseLogPosterior, UsesTheLeafsPoseCountAndTopDensity) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const SelectionLikelihoods s = TestSelectionLikelihoods(static_cast<int>(tree.level(1).size()));
  const double all = static_cast<double>(tree.num_poses());
  // One leaf per pose count, per top node.
  std::map<std::pair<int, std::uint32_t>, std::uint32_t> leaf_by_top_and_count;
  for (std::uint32_t i = tree.level_begin(4); i < tree.nodes().size(); ++i)
    leaf_by_top_and_count.emplace(std::make_pair(int(tree.nodes()[i].top), tree.nodes()[i].num_poses), i);
  int compared = 0;
  for (int top : {0, 1}) {
    const Density& nt = top == 0 ? *s.nontarget_by_top[0] : s.nontarget_pooled;
    double previous = std::numeric_limits<double>::infinity();
    for (const auto& [tc, leaf] : leaf_by_top_and_count) {
      if (tc.first != top) continue;
      const double o = 3.0;  // where p(O|s+) > p(O|s-)
      ASSERT_GT(HandPdf(s.target, o), HandPdf(nt, o));
      const double n = tree.nodes()[leaf].num_poses;
      const double expected = std::log(HandPdf(s.target, o) / (HandPdf(s.target, o) * n + HandPdf(nt, o) * (all - n)));
      const double got = LeafPoseLogPosterior(tree, leaf, o, &s);
      EXPECT_NEAR(got, expected, 1e-9) << "leaf " << leaf << " top " << top;
      EXPECT_LT(got, previous) << "more poses must mean a lower posterior";
      previous = got;
      // The fallback keeps the division by |Pi_s|.
      EXPECT_NEAR(LeafPoseLogPosterior(tree, leaf, o, nullptr), -o - std::log(n), 1e-12);
      ++compared;
    }
  }
  EXPECT_GT(compared, 4);
}

// ------------------------------------------------------------ NMS by d_x

std::vector<int> BruteForceNms(const std::vector<Locations>& locations, double radius, int max_keep) {
  std::vector<int> kept;
  for (std::size_t i = 0; i < locations.size(); ++i) {
    bool suppressed = false;
    for (int k : kept) {
      double d = 0;
      for (int l = 0; l < sq::kNumLocations; ++l) d += (locations[i][l] - locations[k][l]).norm();
      if (d / sq::kNumLocations < radius) suppressed = true;  // (Q10) d_x < radius
    }
    if (suppressed) continue;
    kept.push_back(static_cast<int>(i));
    if (max_keep > 0 && static_cast<int>(kept.size()) == max_keep) break;
  }
  return kept;
}

TEST(SuppressByPoseDistance, MatchesBruteForceSinglePassNms) {
  std::mt19937 rng(mvpose::testing::TestSeed());
  std::uniform_real_distribution<double> box(-3.0, 3.0), unit(-0.5, 0.5);
  std::normal_distribution<double> gauss(0.0, 1.0);
  for (int trial = 0; trial < 4; ++trial) {
    // Clusters of near-duplicates at several scales around random bodies.
    std::vector<Locations> base(30);
    for (auto& b : base) {
      const Eigen::Vector3d c(box(rng), box(rng), box(rng));
      for (auto& p : b) p = c + Eigen::Vector3d(unit(rng), unit(rng), unit(rng));
    }
    std::vector<Locations> items(700);
    const double scales[] = {0.0005, 0.004, 0.01, 0.02, 0.08};
    std::uniform_int_distribution<std::size_t> pick(0, base.size() - 1), scale(0, 4);
    for (auto& it : items) {
      const Locations& b = base[pick(rng)];
      const double s = scales[scale(rng)];
      for (int l = 0; l < sq::kNumLocations; ++l) it[l] = b[l] + s * Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng));
    }
    for (double radius : {0.0, 0.003, 0.0125, 0.03, 0.2, 5.0}) {
      for (int max_keep : {0, 1, 9, 120}) {
        SCOPED_TRACE("trial " + std::to_string(trial) + " radius " + std::to_string(radius) + " max_keep " +
                     std::to_string(max_keep));
        const std::vector<int> expected = BruteForceNms(items, radius, max_keep);
        EXPECT_EQ(SuppressByPoseDistance(items, radius, max_keep), expected);
        if (radius == 0.0 && max_keep == 0) {
          EXPECT_EQ(expected.size(), items.size());
        }
      }
    }
  }
  EXPECT_TRUE(SuppressByPoseDistance({}, 0.01, 5).empty());
}

// ------------------------------------------------------------ leaf DTs

bool SameDt(const OrientedDistanceTransform& a, const OrientedDistanceTransform& b) {
  if (a.roi() != b.roi() || a.bins() != b.bins() || a.truncation() != b.truncation()) return false;
  for (int c = 0; c < a.bins(); ++c)
    if (cv::norm(a.Channel(c), b.Channel(c), cv::NORM_INF) != 0.0) return false;
  return cv::norm(a.Combined(), b.Combined(), cv::NORM_INF) == 0.0;
}

std::int64_t DtBytes(const OrientedDistanceTransform& dt) {
  return static_cast<std::int64_t>(dt.bins() + 1) * dt.roi().area() * std::int64_t{sizeof(float)};
}

TEST(LeafDistanceTransforms, ThreadSafeCacheEqualsExemplarDt) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const TreeBuildOptions& o = t.options;
  const LeafDistanceTransforms dts(tree, o.view.orientation_bins, o.orientation_tolerance_bins, o.dt_truncation,
                                   o.dt_margin);
  const std::uint32_t first = tree.level_begin(4);
  const std::uint32_t n = std::min<std::uint32_t>(240, static_cast<std::uint32_t>(tree.nodes().size()) - first);
  constexpr int kThreads = 6;
  std::vector<std::vector<std::shared_ptr<const OrientedDistanceTransform>>> seen(
      kThreads, std::vector<std::shared_ptr<const OrientedDistanceTransform>>(n));
  std::atomic<bool> go{false};
  std::vector<std::thread> threads;
  for (int k = 0; k < kThreads; ++k) {
    threads.emplace_back([&, k] {
      std::vector<std::uint32_t> order(n);
      for (std::uint32_t i = 0; i < n; ++i) order[i] = i;
      std::mt19937 r(100 + k);
      if (k % 2) std::shuffle(order.begin(), order.end(), r);  // half the threads in the same order: contention
      while (!go.load()) std::this_thread::yield();
      for (std::uint32_t i : order) seen[k][i] = dts.Get(first + i);
    });
  }
  EXPECT_EQ(dts.built(), 0);
  go = true;
  for (auto& th : threads) th.join();
  for (std::uint32_t i = 0; i < n; ++i)
    for (int k = 1; k < kThreads; ++k) ASSERT_EQ(seen[k][i], seen[0][i]) << "leaf " << first + i << " thread " << k;
  // Each leaf built once, however many threads asked; its channels' bytes counted.
  EXPECT_EQ(dts.built(), static_cast<std::int64_t>(n));
  std::int64_t bytes = 0;
  for (std::uint32_t i = 0; i < n; ++i) bytes += DtBytes(*seen[0][i]);
  EXPECT_EQ(dts.bytes(), bytes);
  EXPECT_EQ(dts.peak_bytes(), bytes);
  EXPECT_EQ(dts.dropped(), 0);  // no bound
  for (std::uint32_t i = 0; i < n; i += 7) {
    const TreeNode& leaf = tree.nodes()[first + i];
    const OrientedDistanceTransform expected = ExemplarDistanceTransform(
        tree.points(leaf), o.view.orientation_bins, o.orientation_tolerance_bins, o.dt_truncation, o.dt_margin);
    EXPECT_TRUE(SameDt(*seen[0][i], expected)) << "leaf " << first + i;
  }
  EXPECT_THROW(dts.Get(0), std::out_of_range);
  EXPECT_THROW(dts.Get(static_cast<std::uint32_t>(tree.nodes().size())), std::out_of_range);
}

TEST(LeafDistanceTransforms, BoundedCacheDropsTheLeastRecentlyUsedAndRebuildsThemIdentically) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const TreeBuildOptions& o = t.options;
  const std::uint32_t first = tree.level_begin(4);
  const std::uint32_t n = std::min<std::uint32_t>(120, static_cast<std::uint32_t>(tree.nodes().size()) - first);
  ASSERT_GE(n, 60u);
  std::vector<OrientedDistanceTransform> expected;
  std::int64_t largest = 0, all = 0;
  for (std::uint32_t i = 0; i < n; ++i) {
    expected.push_back(ExemplarDistanceTransform(tree.points(tree.nodes()[first + i]), o.view.orientation_bins,
                                                 o.orientation_tolerance_bins, o.dt_truncation, o.dt_margin));
    largest = std::max(largest, DtBytes(expected.back()));
    all += DtBytes(expected.back());
  }
  // Room for about a fifth of the leaves.
  const std::int64_t bound = all / 5;
  ASSERT_GT(bound, 4 * largest);
  LeafDistanceTransforms dts(tree, o.view.orientation_bins, o.orientation_tolerance_bins, o.dt_truncation,
                             o.dt_margin, bound);
  EXPECT_EQ(dts.max_bytes(), bound);

  // One thread: the bound holds after every Get, and what is handed out
  // equals the exemplar's DT, also when a dropped leaf is asked for again.
  const std::shared_ptr<const OrientedDistanceTransform> kept = dts.Get(first);
  for (int pass = 0; pass < 2; ++pass) {
    for (std::uint32_t i = 0; i < n; ++i) {
      const std::shared_ptr<const OrientedDistanceTransform> dt = dts.Get(first + i);
      ASSERT_TRUE(SameDt(*dt, expected[i])) << "pass " << pass << " leaf " << first + i;
      ASSERT_LE(dts.bytes(), bound) << "pass " << pass << " leaf " << first + i;
    }
  }
  EXPECT_LE(dts.peak_bytes(), bound + largest);
  EXPECT_GT(dts.dropped(), 0);
  // The second pass found its leaves dropped by the first (the cache holds
  // a fifth of them), so it built them again.
  EXPECT_GT(dts.built(), static_cast<std::int64_t>(n) + n / 2);
  // A DT handed out before it was dropped stays valid with its holder.
  EXPECT_TRUE(SameDt(*kept, expected[0]));

  // Least recently used: a leaf asked for again just before the cache
  // overflows survives the shrink; the leaves not asked for since go first.
  LeafDistanceTransforms lru(tree, o.view.orientation_bins, o.orientation_tolerance_bins, o.dt_truncation,
                             o.dt_margin, bound);
  std::uint32_t filled = 0;
  std::int64_t sum = 0;
  while (filled < n && sum + DtBytes(expected[filled]) <= bound) sum += DtBytes(expected[filled++]);
  ASSERT_GE(filled, 4u);
  ASSERT_LT(filled, n);
  for (std::uint32_t i = 0; i < filled; ++i) lru.Get(first + i);
  EXPECT_EQ(lru.dropped(), 0);
  EXPECT_EQ(lru.bytes(), sum);
  lru.Get(first);                 // the oldest becomes the newest
  lru.Get(first + filled);        // over the bound: shrinks to 3/4 of it
  EXPECT_GT(lru.dropped(), 0);
  EXPECT_LE(lru.bytes(), bound - bound / 4);
  const std::int64_t built = lru.built();
  lru.Get(first);                 // still cached: not built again
  lru.Get(first + filled);
  EXPECT_EQ(lru.built(), built);
  lru.Get(first + 1);             // the least recently used one was dropped
  EXPECT_EQ(lru.built(), built + 1);

  // Several threads over a bounded cache: the same DTs, the bound exceeded
  // at most by what the threads hold.
  constexpr int kThreads = 4;
  LeafDistanceTransforms shared(tree, o.view.orientation_bins, o.orientation_tolerance_bins, o.dt_truncation,
                                o.dt_margin, bound);
  std::atomic<int> wrong{0};
  std::vector<std::thread> threads;
  for (int k = 0; k < kThreads; ++k) {
    threads.emplace_back([&, k] {
      std::mt19937 r(300 + k);
      std::uniform_int_distribution<std::uint32_t> pick(0, n - 1);
      for (int j = 0; j < 400; ++j) {
        const std::uint32_t i = pick(r);
        if (!SameDt(*shared.Get(first + i), expected[i])) ++wrong;
      }
    });
  }
  for (auto& th : threads) th.join();
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_GT(shared.dropped(), 0);
  EXPECT_LE(shared.peak_bytes(), bound + kThreads * largest);
  EXPECT_LE(shared.bytes(), bound + kThreads * largest);

  EXPECT_THROW(dts.set_max_bytes(-1), std::invalid_argument);
  EXPECT_GT(LeafDistanceTransforms::DefaultMaxBytes(), 0);
}

// ------------------------------------------------------------ scoring and selection

TEST(ScoreLeafMatches, ExpandsEachLeafMatchToItsPosesWithEqualScores) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const TreeBuildOptions& o = t.options;
  std::mt19937 rng(mvpose::testing::TestSeed());
  const std::uint64_t key = tree.leaf_pose_keys()[tree.leaf_pose_keys().size() / 3];
  cv::Point truth;
  const ViewFeatures view = FrameOf(t, key, &rng, &truth);
  std::vector<LeafMatch> matches = MatchView(tree, view, nullptr, MatchOptions{});
  ASSERT_GT(matches.size(), 20u);
  matches.resize(60 < matches.size() ? 60 : matches.size());
  // Plus the true leaf at the true location.
  matches.push_back({*tree.FindLeaf(key), truth.x, truth.y, 0.f, 0.0});
  const LeafDistanceTransforms dts(tree, o.view.orientation_bins, o.orientation_tolerance_bins, o.dt_truncation,
                                   o.dt_margin);
  const SelectionLikelihoods s = TestSelectionLikelihoods(static_cast<int>(tree.level(1).size()));
  SelectionOptions options;
  for (const SelectionLikelihoods* lik : {static_cast<const SelectionLikelihoods*>(nullptr), &s}) {
    SCOPED_TRACE(lik ? "with likelihoods" : "fallback");
    const std::vector<PoseCandidate> c = ScoreLeafMatches(tree, view, 3, matches, dts, lik, options);
    std::size_t expected_size = 0;
    for (const LeafMatch& m : matches) expected_size += tree.nodes()[m.leaf].num_poses;
    ASSERT_EQ(c.size(), expected_size);
    std::size_t at = 0;
    for (const LeafMatch& m : matches) {
      const TreeNode& leaf = tree.nodes()[m.leaf];
      const OrientedDistanceTransform own = ExemplarDistanceTransform(
          tree.points(leaf), o.view.orientation_bins, o.orientation_tolerance_bins, o.dt_truncation, o.dt_margin);
      const float bi = ChamferBi(tree.points(leaf), own, m.x, m.y, view.edges, view.dt, options.crop_pixels).total();
      const auto poses = tree.poses(leaf);
      const double n = leaf.num_poses;
      double expected_post;
      if (lik) {
        const Density& nt = lik->NonTarget(leaf.top);
        const double pt = HandPdf(lik->target, bi), pn = HandPdf(nt, bi);
        expected_post = std::log(pt / (pt * n + pn * (double(tree.num_poses()) - n)));
      } else {
        expected_post = -double(bi) - std::log(n);
      }
      for (std::size_t k = 0; k < poses.size(); ++k, ++at) {
        const PoseCandidate& pc = c[at];
        EXPECT_EQ(pc.key, poses[k]);
        EXPECT_EQ(pc.leaf, m.leaf);
        EXPECT_EQ(pc.view, 3);
        EXPECT_EQ(pc.x, m.x);
        EXPECT_EQ(pc.y, m.y);
        EXPECT_EQ(pc.chamfer_bi, bi);
        EXPECT_EQ(pc.log_posterior, c[at - k].log_posterior) << "poses of one leaf tie";
        EXPECT_NEAR(pc.log_posterior, expected_post, 1e-9 * std::max(1.0, std::abs(expected_post)));
      }
    }
    // The true leaf at the true place scores well on (E3): below the median.
    std::vector<float> bis;
    for (const PoseCandidate& pc : c) bis.push_back(pc.chamfer_bi);
    std::nth_element(bis.begin(), bis.begin() + bis.size() / 2, bis.end());
    EXPECT_LT(c.back().chamfer_bi, bis[bis.size() / 2]);
  }
  SelectionOptions bad;
  bad.crop_pixels = -1;
  EXPECT_THROW(ScoreLeafMatches(tree, view, 0, matches, dts, nullptr, bad), std::invalid_argument);
}

TEST(SelectPoses, SortsSuppressesAndTruncates) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  std::mt19937 rng(mvpose::testing::TestSeed());
  // Candidates with many ties: whole leaves, two views, scores from a few values.
  std::vector<PoseCandidate> candidates;
  std::uniform_int_distribution<std::uint32_t> leaf_pick(tree.level_begin(4), static_cast<std::uint32_t>(tree.nodes().size()) - 1);
  std::uniform_int_distribution<int> score(0, 6);
  for (int m = 0; m < 60; ++m) {
    const std::uint32_t leaf = leaf_pick(rng);
    const int view = m % 2;
    const double lp = -10.0 - score(rng);
    for (std::uint64_t k : tree.poses(tree.nodes()[leaf])) candidates.push_back({k, leaf, view, 0, 0, 1.f, lp});
  }
  std::shuffle(candidates.begin(), candidates.end(), rng);
  auto expected_order = candidates;
  std::sort(expected_order.begin(), expected_order.end(), [](const PoseCandidate& a, const PoseCandidate& b) {
    return std::make_tuple(-a.log_posterior, a.view, a.leaf, a.key) < std::make_tuple(-b.log_posterior, b.view, b.leaf, b.key);
  });
  const auto embed = [&](const PoseCandidate& c) { return t.space->PoseOf(c.key); };
  auto same = [](const PoseCandidate& a, const PoseCandidate& b) {
    return a.key == b.key && a.leaf == b.leaf && a.view == b.view && a.log_posterior == b.log_posterior;
  };
  {
    SCOPED_TRACE("no suppression: sorted and truncated");
    SelectionOptions o;
    o.nms_distance = 0;
    o.max_candidates = 0;
    const auto out = SelectPoses(candidates, t.shape, embed, o);
    ASSERT_EQ(out.size(), expected_order.size());
    for (std::size_t i = 0; i < out.size(); ++i) EXPECT_TRUE(same(out[i], expected_order[i])) << i;
    o.max_candidates = 25;
    const auto cut = SelectPoses(candidates, t.shape, embed, o);
    ASSERT_EQ(cut.size(), 25u);
    for (std::size_t i = 0; i < cut.size(); ++i) EXPECT_TRUE(same(cut[i], expected_order[i])) << i;
  }
  {
    SCOPED_TRACE("u_PosSel = 1.25 cm and 10 cm");
    std::vector<Locations> locations;
    for (const PoseCandidate& c : expected_order) locations.push_back(sq::PoseBody(t.shape, embed(c)).locations);
    for (double radius : {0.0125, 0.10}) {
      for (int max_keep : {0, 40}) {
        SelectionOptions o;
        o.nms_distance = radius;
        o.max_candidates = max_keep;
        const auto out = SelectPoses(candidates, t.shape, embed, o);
        const std::vector<int> kept = BruteForceNms(locations, radius, max_keep);
        ASSERT_EQ(out.size(), kept.size()) << "radius " << radius << " max " << max_keep;
        for (std::size_t i = 0; i < kept.size(); ++i) EXPECT_TRUE(same(out[i], expected_order[kept[i]])) << i;
        if (radius == 0.10 && max_keep == 0) {
          EXPECT_LT(out.size(), candidates.size());
        }
      }
    }
  }
  EXPECT_TRUE(SelectPoses({}, t.shape, embed, SelectionOptions{}).empty());
  SelectionOptions bad;
  bad.max_candidates = -1;
  EXPECT_THROW(SelectPoses(candidates, t.shape, embed, bad), std::invalid_argument);
}

TEST(SelectFromLeafMatches, GivesSelectPosesOfTheExpandedMatchesWithTiesAndTruncation) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const TreeBuildOptions& o = t.options;
  std::mt19937 rng(mvpose::testing::TestSeed());
  const auto& keys = tree.leaf_pose_keys();
  // Two views of different poses, each with its matches and exact duplicates
  // (the same leaf at the same place: equal scores that must keep their order).
  std::vector<ViewFeatures> views;
  std::vector<std::vector<LeafMatch>> matches;
  for (std::size_t k : {keys.size() / 4, 2 * keys.size() / 3}) {
    cv::Point truth;
    views.push_back(FrameOf(t, keys[k], &rng, &truth));
    std::vector<LeafMatch> m = MatchView(tree, views.back(), nullptr, MatchOptions{});
    ASSERT_GT(m.size(), 30u);
    m.resize(std::min<std::size_t>(m.size(), 1500));
    for (int d = 0; d < 10; ++d) m.push_back(m[(d * 37) % m.size()]);
    m.push_back({*tree.FindLeaf(keys[k]), truth.x, truth.y, 0.f, 0.0});
    std::shuffle(m.begin(), m.end(), rng);
    matches.push_back(std::move(m));
  }
  const LeafDistanceTransforms dts(tree, o.view.orientation_bins, o.orientation_tolerance_bins, o.dt_truncation,
                                   o.dt_margin);
  const SelectionLikelihoods s = TestSelectionLikelihoods(static_cast<int>(tree.level(1).size()));
  // With the monotone ratios the scores are bounded by the forward term and
  // computed lazily; without them every match is scored.
  SelectionLikelihoods monotone = s;
  monotone.BuildRatios();
  const auto embed = [&](const PoseCandidate& c) {
    // A view-dependent placement, as the cascade's ray embedding.
    sq::UpperBodyPose p = t.space->PoseOf(c.key);
    p.set_position(p.position() + Eigen::Vector3d(0.001 * c.x, 0.001 * c.y, 0.1 * c.view));
    return p;
  };
  std::vector<ViewLeafMatches> by_view;
  for (std::size_t v = 0; v < views.size(); ++v) by_view.push_back({&views[v], static_cast<int>(v) + 2, &matches[v]});
  std::size_t all_poses = 0;
  for (const auto& m : matches)
    for (const LeafMatch& l : m) all_poses += tree.nodes()[l.leaf].num_poses;
  for (const SelectionLikelihoods* lik : {static_cast<const SelectionLikelihoods*>(nullptr), &s,
                                          static_cast<const SelectionLikelihoods*>(&monotone)}) {
    std::vector<PoseCandidate> pooled;
    for (const ViewLeafMatches& v : by_view) {
      const auto c = ScoreLeafMatches(tree, *v.view, v.view_index, *v.matches, dts, lik, SelectionOptions{});
      pooled.insert(pooled.end(), c.begin(), c.end());
    }
    for (double radius : {0.0, 0.0125, 0.05}) {
      for (int max_keep : {0, 1, 7, 60}) {
        SCOPED_TRACE(std::string(lik == &monotone ? "monotone ratios" : lik ? "densities" : "fallback") + ", radius " + std::to_string(radius) +
                     ", max " + std::to_string(max_keep));
        SelectionOptions opt;
        opt.nms_distance = radius;
        opt.max_candidates = max_keep;
        const std::vector<PoseCandidate> expected = SelectPoses(pooled, t.shape, embed, opt);
        SelectionStats stats;
        const std::vector<PoseCandidate> got = SelectFromLeafMatches(tree, by_view, dts, lik, t.shape, embed, opt, &stats);
        ASSERT_EQ(got.size(), expected.size());
        for (std::size_t i = 0; i < got.size(); ++i) {
          EXPECT_EQ(got[i].key, expected[i].key) << i;
          EXPECT_EQ(got[i].leaf, expected[i].leaf) << i;
          EXPECT_EQ(got[i].view, expected[i].view) << i;
          EXPECT_EQ(got[i].x, expected[i].x) << i;
          EXPECT_EQ(got[i].y, expected[i].y) << i;
          EXPECT_EQ(got[i].chamfer_bi, expected[i].chamfer_bi) << i;
          EXPECT_EQ(got[i].log_posterior, expected[i].log_posterior) << i;
        }
        EXPECT_EQ(stats.leaf_matches, static_cast<std::int64_t>(matches[0].size() + matches[1].size()));
        EXPECT_EQ(stats.poses, static_cast<std::int64_t>(all_poses));
        if (max_keep == 1 && lik != &s) {
          // One kept pose needs a handful of full scores and placements, not all.
          EXPECT_LT(stats.scored, stats.leaf_matches);
          EXPECT_LT(stats.embedded, stats.poses);
        }
      }
    }
  }
  EXPECT_TRUE(SelectFromLeafMatches(tree, {}, dts, &s, t.shape, embed, SelectionOptions{}).empty());
  SelectionOptions bad;
  bad.max_candidates = -1;
  EXPECT_THROW(SelectFromLeafMatches(tree, by_view, dts, &s, t.shape, embed, bad), std::invalid_argument);
}

TEST(SelectionLikelihoods, DensitySetRoundTrip) {
  const SelectionLikelihoods s = TestSelectionLikelihoods(3);
  DensitySet set;
  s.AddTo(&set);
  EXPECT_TRUE(SelectionLikelihoods::PresentIn(set));
  const SelectionLikelihoods r = SelectionLikelihoods::FromDensitySet(DensitySet::FromJson(set.ToJson(), "test"), 3);
  EXPECT_EQ(r.target.family, s.target.family);
  EXPECT_EQ(r.target.mu, s.target.mu);
  EXPECT_EQ(r.target.sigma, s.target.sigma);
  EXPECT_EQ(r.nontarget_pooled.mu, s.nontarget_pooled.mu);
  ASSERT_EQ(r.nontarget_by_top.size(), 3u);
  ASSERT_TRUE(r.nontarget_by_top[0].has_value());
  EXPECT_EQ(r.nontarget_by_top[0]->mu, s.nontarget_by_top[0]->mu);
  EXPECT_FALSE(r.nontarget_by_top[1].has_value());
  EXPECT_EQ(&r.NonTarget(1), &r.nontarget_pooled);
  EXPECT_EQ(&r.NonTarget(0), &*r.nontarget_by_top[0]);
  EXPECT_EQ(&r.NonTarget(7), &r.nontarget_pooled);
  EXPECT_FALSE(SelectionLikelihoods::PresentIn(DensitySet{}));
}

}  // namespace
}  // namespace mvpose::exemplar
