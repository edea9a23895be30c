#include "mvpose/exemplar/likelihood_training.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <iostream>
#include <limits>
#include <memory>
#include <random>
#include <stdexcept>
#include <string>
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
using mvpose::testing::MakeFrame;
using mvpose::testing::SyntheticFrame;
using mvpose::testing::TinyTree;

double Mean(const Density& d) {
  return d.family == DensityFamily::kNormal ? d.mu : std::exp(d.mu + 0.5 * d.sigma * d.sigma);
}

// The tiny tree, training views of it and one training run (the expensive
// parts, once per binary).
struct Fixture : TinyTree {  // parent from ParentIndex
  std::deque<ViewFeatures> features;
  std::vector<TrainingView> views;        // all, the unusable ones included
  std::vector<TrainingView> valid_views;  // the usable ones only
  int unusable = 0;
  LikelihoodTrainingOptions training;
  DensitySet trained;
  LikelihoodTrainingReport report;
};

const Fixture& Get() {
  static const Fixture* fixture = [] {
    auto* f = new Fixture;
    mvpose::testing::BuildTinyTree(f);
    const ExemplarTree& tree = *f->tree;
    f->parent = ParentIndex(tree);

    std::mt19937 rng(mvpose::testing::TestSeed(2024));
    std::uniform_int_distribution<std::size_t> pick(0, tree.leaf_pose_keys().size() - 1);
    std::uniform_int_distribution<int> shift(-9, 9), tl(-20, 40);
    auto add = [&](std::uint64_t key, bool usable, bool truth_outside = false) {
      const SyntheticFrame fr = MakeFrame(*f->renderer, f->space->PoseOf(key), cv::Point(tl(rng), tl(rng)),
                                          cv::Point(shift(rng), shift(rng)), &rng, 2 + static_cast<int>(rng() % 5));
      f->features.push_back(ComputeViewFeatures(fr.image, fr.foreground, fr.roi, FeatureOptions{}));
      TrainingView v{&f->features.back(), key, truth_outside ? fr.roi.br() + cv::Point(3, 0) : fr.truth};
      f->views.push_back(v);
      if (usable) {
        f->valid_views.push_back(v);
      } else {
        ++f->unusable;
      }
    };
    for (int i = 0; i < 12; ++i) {
      add(tree.leaf_pose_keys()[pick(rng)], true);
      if (i == 2 || i == 7) {
        // A pose the tree does not hold (rejected by the rules or colliding).
        std::uint64_t key = (rng() % f->space->RawSize());
        while (tree.FindLeaf(key)) key = (key + 1) % f->space->RawSize();
        add(key, false);
      }
      if (i == 4) add(tree.leaf_pose_keys()[pick(rng)], false, true);  // truth outside the roi
    }
    const auto t0 = std::chrono::steady_clock::now();
    f->trained = TrainLikelihoods(tree, f->views, f->training, &f->report);
    std::cout << "[ trained  ] in " << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()
              << " s\n"
              << f->report.ToString() << std::endl;
    return f;
  }();
  return *fixture;
}

// The root of the traversal whose cell holds `t` and the offsets down to it,
// by brute force over the grid (independent of PathOf).
bool ReachingPath(const ViewFeatures& view, const MatchOptions& o, const cv::Point& t, std::array<cv::Point, 4>* path) {
  std::array<std::vector<int>, 3> off;
  for (int l = 0; l < 3; ++l) off[l] = ChildOffsets(o.grid_steps[l], o.grid_steps[l + 1]);
  int found = 0;
  const cv::Rect& roi = view.edges.roi;
  for (int ry = roi.y; ry < roi.br().y; ry += o.grid_steps[0]) {
    for (int rx = roi.x; rx < roi.br().x; rx += o.grid_steps[0]) {
      if (std::abs(rx - t.x) > 2 * o.grid_steps[0] || std::abs(ry - t.y) > 2 * o.grid_steps[0]) continue;
      for (int a : off[0])
        for (int b : off[0])
          for (int c : off[1])
            for (int d : off[1])
              for (int e : off[2])
                for (int g : off[2]) {
                  if (rx + a + c + e != t.x || ry + b + d + g != t.y) continue;
                  ++found;
                  (*path)[0] = {rx, ry};
                  (*path)[1] = {rx + a, ry + b};
                  (*path)[2] = {rx + a + c, ry + b + d};
                  (*path)[3] = t;
                }
    }
  }
  EXPECT_LE(found, 1) << "the traversal's cells must partition the image";
  return found == 1;
}

TEST(ParentIndex, InvertsChildren) {
  const Fixture& f = Get();
  const ExemplarTree& tree = *f.tree;
  ASSERT_EQ(f.parent.size(), tree.nodes().size());
  for (std::uint32_t i = 0; i < tree.nodes().size(); ++i) {
    if (i < tree.level_begin(2)) {
      EXPECT_EQ(f.parent[i], kNoParent);
      continue;
    }
    const TreeNode& p = tree.nodes()[f.parent[i]];
    EXPECT_GE(i, p.first_child);
    EXPECT_LT(i, p.first_child + p.num_children);
  }
}

// The optimal path ends at the true pixel: the traversal reaches every pixel
// from exactly one root, so the path to the true leaf at the true location
// exists and PathOf must return it.
TEST(PathOf, EndsAtTheTrueLocationThroughTheTraversalsGrid) {
  const Fixture& f = Get();
  const ExemplarTree& tree = *f.tree;
  const ViewFeatures& view = *f.valid_views[0].features;
  const std::uint32_t leaf = *tree.FindLeaf(f.valid_views[0].true_key);
  const MatchOptions o;
  int wrong = 0, total = 0;
  const cv::Point c = f.valid_views[0].true_location;
  for (int dy = -6; dy < 6; ++dy) {
    for (int dx = -6; dx < 6; ++dx) {
      const cv::Point t = c + cv::Point(dx, dy);
      const TruePath p = PathOf(tree, f.parent, leaf, t, view, o);
      ++total;
      EXPECT_EQ(p.node[3], leaf);
      for (int l = 1; l < 4; ++l) EXPECT_EQ(f.parent[p.node[l]], p.node[l - 1]);
      EXPECT_EQ((p.location[0].x - view.edges.roi.x) % o.grid_steps[0], 0);
      EXPECT_EQ((p.location[0].y - view.edges.roi.y) % o.grid_steps[0], 0);
      for (int l = 1; l < 4; ++l) {
        const auto off = ChildOffsets(o.grid_steps[l - 1], o.grid_steps[l]);
        EXPECT_NE(std::find(off.begin(), off.end(), p.location[l].x - p.location[l - 1].x), off.end());
        EXPECT_NE(std::find(off.begin(), off.end(), p.location[l].y - p.location[l - 1].y), off.end());
      }
      std::array<cv::Point, 4> expected;
      ASSERT_TRUE(ReachingPath(view, o, t, &expected));
      if (p.location[3] != t) {
        if (++wrong <= 3)
          ADD_FAILURE() << "true location " << t << ": PathOf ends at " << p.location[3] << " from root "
                        << p.location[0] << "; the traversal reaches it from root " << expected[0];
      } else {
        for (int l = 0; l < 4; ++l) EXPECT_EQ(p.location[l], expected[l]) << "level " << l + 1;
      }
    }
  }
  EXPECT_EQ(wrong, 0) << "of " << total << " true locations";
}

TEST(TrainLikelihoods, TargetDensitiesLieBelowNonTargetAtEveryLevel) {
  const Fixture& f = Get();
  const MatchLikelihoods m = MatchLikelihoods::FromDensitySet(f.trained);
  for (int l = 0; l < kTreeLevels; ++l) {
    std::cout << "[ level " << l + 1 << "  ] target " << DensityFamilyName(m.target[l].family) << " mean "
              << Mean(m.target[l]) << ", non-target " << DensityFamilyName(m.nontarget[l].family) << " mean "
              << Mean(m.nontarget[l]) << ", tau " << m.tau[l] << std::endl;
    EXPECT_LT(Mean(m.target[l]), Mean(m.nontarget[l])) << "level " << l + 1;
    EXPECT_EQ(f.report.target_samples[l], static_cast<std::int64_t>(f.valid_views.size()));
    EXPECT_GE(f.report.nontarget_samples[l], 20);
    EXPECT_GT(m.tau[l], 0.0);
    EXPECT_LE(m.tau[l], 1.0);
    EXPECT_EQ(f.report.tau[l], m.tau[l]);
  }
  const SelectionLikelihoods s = SelectionLikelihoods::FromDensitySet(f.trained, static_cast<int>(f.tree->level(1).size()));
  EXPECT_EQ(s.target.family, DensityFamily::kLogNormal);
  EXPECT_LT(Mean(s.target), Mean(s.nontarget_pooled));
  EXPECT_EQ(f.report.selection_target_samples, static_cast<std::int64_t>(f.valid_views.size()));
  EXPECT_GE(f.report.selection_nontarget_samples, 20);
}

// Pose selection's non-target density describes the leaf matches (E8)
// ranks, not only the best of them: its median lies in the middle half of
// the d_bi of all leaf matches other than the true leaf (a sample of the
// best-ranked matches sits in the lowest quarter).
TEST(TrainLikelihoods, SelectionNonTargetIsTheScoreOfTypicalLeafMatches) {
  const Fixture& f = Get();
  const ExemplarTree& tree = *f.tree;
  const MatchLikelihoods m = MatchLikelihoods::FromDensitySet(f.trained);
  const TreeBuildOptions build = BuildOptionsOf(tree);
  const LeafDistanceTransforms leaf_dts(tree, build.view.orientation_bins, build.orientation_tolerance_bins,
                                        build.dt_truncation, build.dt_margin);
  std::vector<double> scores;
  std::size_t most_per_view = 0;
  for (const TrainingView& v : f.valid_views) {
    const std::vector<LeafMatch> matches = MatchView(tree, *v.features, &m, f.training.match);
    most_per_view = std::max(most_per_view, matches.size());
    const std::uint32_t leaf = *tree.FindLeaf(v.true_key);
    for (const LeafMatch& lm : matches) {
      if (lm.leaf == leaf) continue;
      scores.push_back(ChamferBi(tree.points(tree.nodes()[lm.leaf]), *leaf_dts.Get(lm.leaf), lm.x, lm.y,
                                 v.features->edges, v.features->dt, f.training.selection.crop_pixels)
                           .total());
    }
  }
  // The sample must be a real subset for the test to say anything.
  ASSERT_GT(most_per_view, 4u * static_cast<std::size_t>(f.training.max_selection_samples_per_view));
  std::sort(scores.begin(), scores.end());
  const double q25 = scores[scores.size() / 4], q75 = scores[3 * scores.size() / 4];
  const SelectionLikelihoods s = SelectionLikelihoods::FromDensitySet(f.trained, static_cast<int>(tree.level(1).size()));
  const Density& d = s.nontarget_pooled;
  const double median = d.family == DensityFamily::kLogNormal ? std::exp(d.mu) : d.mu;
  std::cout << "[ select   ] d_bi of " << scores.size() << " leaf matches: quartiles " << q25 << " " << q75
            << "; non-target median " << median << std::endl;
  EXPECT_GT(median, q25);
  EXPECT_LT(median, q75);
}

TEST(TrainLikelihoods, CalibratedTauKeepsTheTruePath) {
  const Fixture& f = Get();
  const ExemplarTree& tree = *f.tree;
  const MatchLikelihoods m = MatchLikelihoods::FromDensitySet(f.trained);
  const MatchOptions& o = f.training.match;
  const int n = static_cast<int>(f.valid_views.size());
  const double q = f.training.tau_quantile;
  // Per level, with the matcher's recursion on the path that reaches the
  // true pixel: at most ceil(q (n - 1)) views below tau_l (interpolated quantile).
  std::array<int, kTreeLevels> below{};
  int path_survives = 0;
  for (const TrainingView& v : f.valid_views) {
    std::array<cv::Point, 4> loc;
    ASSERT_TRUE(ReachingPath(*v.features, o, v.true_location, &loc));
    std::array<std::uint32_t, 4> node;
    node[3] = *tree.FindLeaf(v.true_key);
    for (int l = 2; l >= 0; --l) node[l] = f.parent[node[l + 1]];
    double post = 0;
    double rho = std::min(0.5, 1.0 / (double(tree.level(1).size()) * double(RootLocations(*v.features, o.grid_steps[0]).size())));
    bool alive = true;
    for (int l = 0; l < kTreeLevels; ++l) {
      const float chamfer = ChamferUni(tree.points(tree.nodes()[node[l]]), f.options.subsample[l], loc[l].x, loc[l].y,
                                       v.features->dt);
      post = LogPosterior(l + 1, chamfer, post, rho, m);
      if (post < std::log(m.tau[l])) {
        ++below[l];
        alive = false;
      }
      if (l < 3) {
        const auto off = ChildOffsets(o.grid_steps[l], o.grid_steps[l + 1]);
        rho = std::min(0.5, 1.0 / (double(tree.nodes()[node[l]].num_children) * double(off.size() * off.size())));
      }
    }
    path_survives += alive ? 1 : 0;
  }
  const int allowed_per_level = static_cast<int>(std::ceil(q * (n - 1)));
  for (int l = 0; l < kTreeLevels; ++l) EXPECT_LE(below[l], allowed_per_level) << "level " << l + 1;

  // MatchView with the learned likelihoods finds the true leaf near the true pixel.
  int found = 0;
  double rank_sum = 0, matches_sum = 0;
  for (const TrainingView& v : f.valid_views) {
    const std::vector<LeafMatch> matches = MatchView(tree, *v.features, &m, o);
    matches_sum += static_cast<double>(matches.size());
    const std::uint32_t leaf = *tree.FindLeaf(v.true_key);
    for (std::size_t r = 0; r < matches.size(); ++r) {
      if (matches[r].leaf == leaf && std::abs(matches[r].x - v.true_location.x) <= 2 &&
          std::abs(matches[r].y - v.true_location.y) <= 2) {
        ++found;
        rank_sum += static_cast<double>(r + 1);
        break;
      }
    }
  }
  std::cout << "[ tau      ] views " << n << ": path survives in " << path_survives << ", true leaf found in " << found
            << " (mean rank " << (found ? rank_sum / found : 0) << " of " << matches_sum / n << " leaf matches); below tau per level "
            << below[0] << " " << below[1] << " " << below[2] << " " << below[3] << std::endl;
  EXPECT_GE(found, path_survives);
  // At least (1 - tau_quantile) of the views, less one view of slack for the
  // quantile's interpolation.
  EXPECT_GE(found, static_cast<int>(std::floor((1 - q) * n)) - 1);
  // The report's figures are documented as those of the final likelihoods.
  EXPECT_EQ(f.report.true_leaf_found, found);
  EXPECT_NEAR(f.report.mean_true_leaf_rank, found ? rank_sum / found : 0, 1e-9);
  EXPECT_NEAR(f.report.mean_leaf_matches, matches_sum / n, 1e-9);
}

TEST(TrainLikelihoods, TraversalPassesRepeatWhileTheEvaluationBudgetBinds) {
  const Fixture& f = Get();
  // The fixture's traversal stays within the default budget: one pass.
  EXPECT_EQ(f.report.traversal_passes, 1);
  EXPECT_EQ(f.report.views_over_budget, 0);

  // A budget every view spends: the pass is repeated up to the limit, and the
  // densities learned from the budgeted traversals still separate.
  LikelihoodTrainingOptions tight = f.training;
  tight.max_evaluations_per_view = 3000;
  tight.max_traversal_passes = 2;
  LikelihoodTrainingReport report;
  const DensitySet set = TrainLikelihoods(*f.tree, f.views, tight, &report);
  std::cout << report.ToString() << std::endl;
  EXPECT_EQ(report.traversal_passes, 2);
  EXPECT_GT(report.views_over_budget, 0);
  const MatchLikelihoods m = MatchLikelihoods::FromDensitySet(set);
  for (int l = 0; l < kTreeLevels; ++l) {
    EXPECT_LT(Mean(m.target[l]), Mean(m.nontarget[l])) << "level " << l + 1;
    EXPECT_GT(m.tau[l], 0.0);
  }
  tight.max_traversal_passes = 0;
  EXPECT_FALSE(tight.IsValid());
}

TEST(TrainLikelihoods, SkipsViewsWhoseTruthIsNotInTheTree) {
  const Fixture& f = Get();
  EXPECT_EQ(f.report.views, static_cast<int>(f.views.size()));
  EXPECT_EQ(f.report.views_skipped, f.unusable);
  EXPECT_EQ(f.unusable, 3);
  ASSERT_TRUE(f.trained.provenance().count("match.training_views"));
  EXPECT_EQ(f.trained.provenance().at("match.training_views"), std::to_string(f.valid_views.size()));
  // The skipped views contribute nothing: appended after usable views they
  // leave the densities unchanged (samples are drawn per view index, so
  // the usable views keep theirs).
  std::vector<TrainingView> usable(f.valid_views.begin(), f.valid_views.begin() + 4);
  std::vector<TrainingView> with_unusable = usable;
  for (const TrainingView& v : f.views)
    if (!f.tree->FindLeaf(v.true_key) || !v.features->edges.roi.contains(v.true_location)) with_unusable.push_back(v);
  ASSERT_EQ(with_unusable.size(), usable.size() + 3);
  LikelihoodTrainingReport rep_usable, rep_with;
  const DensitySet alone = TrainLikelihoods(*f.tree, usable, f.training, &rep_usable);
  const DensitySet with = TrainLikelihoods(*f.tree, with_unusable, f.training, &rep_with);
  EXPECT_EQ(rep_usable.views_skipped, 0);
  EXPECT_EQ(rep_with.views_skipped, 3);
  EXPECT_EQ(rep_with.views, 7);
  EXPECT_EQ(alone.ToJson(), with.ToJson());

  // Fewer than two usable views: an error naming the cause.
  std::vector<TrainingView> unusable;
  for (const TrainingView& v : f.views)
    if (!f.tree->FindLeaf(v.true_key)) unusable.push_back(v);
  unusable.push_back(f.valid_views[0]);
  EXPECT_THROW(TrainLikelihoods(*f.tree, unusable, f.training), std::runtime_error);
  std::vector<TrainingView> null_view = {TrainingView{}};
  EXPECT_THROW(TrainLikelihoods(*f.tree, null_view, f.training), std::invalid_argument);
  LikelihoodTrainingOptions bad = f.training;
  bad.tau_quantile = 0.5;
  EXPECT_FALSE(bad.IsValid());
  EXPECT_THROW(TrainLikelihoods(*f.tree, f.valid_views, bad), std::invalid_argument);
}

TEST(TrainLikelihoods, DensitySetJsonRoundTripKeepsTheLikelihoods) {
  const Fixture& f = Get();
  const int tops = static_cast<int>(f.tree->level(1).size());
  ASSERT_TRUE(MatchLikelihoods::PresentIn(f.trained));
  ASSERT_TRUE(SelectionLikelihoods::PresentIn(f.trained));
  const DensitySet back = DensitySet::FromJson(f.trained.ToJson(), "trained.json");
  EXPECT_EQ(back.Names(), f.trained.Names());
  const MatchLikelihoods a = MatchLikelihoods::FromDensitySet(f.trained), b = MatchLikelihoods::FromDensitySet(back);
  auto same = [](const Density& x, const Density& y) {
    return x.family == y.family && x.mu == y.mu && x.sigma == y.sigma && x.mse == y.mse && x.samples == y.samples &&
           x.floor == y.floor;
  };
  for (int l = 0; l < kTreeLevels; ++l) {
    EXPECT_TRUE(same(a.target[l], b.target[l])) << "level " << l + 1;
    EXPECT_TRUE(same(a.nontarget[l], b.nontarget[l])) << "level " << l + 1;
    EXPECT_EQ(a.tau[l], b.tau[l]) << "level " << l + 1;
  }
  const SelectionLikelihoods s = SelectionLikelihoods::FromDensitySet(f.trained, tops);
  const SelectionLikelihoods t = SelectionLikelihoods::FromDensitySet(back, tops);
  EXPECT_TRUE(same(s.target, t.target));
  EXPECT_TRUE(same(s.nontarget_pooled, t.nontarget_pooled));
  ASSERT_EQ(s.nontarget_by_top.size(), t.nontarget_by_top.size());
  int own = 0;
  for (std::size_t k = 0; k < s.nontarget_by_top.size(); ++k) {
    ASSERT_EQ(s.nontarget_by_top[k].has_value(), t.nontarget_by_top[k].has_value());
    if (s.nontarget_by_top[k]) {
      EXPECT_TRUE(same(*s.nontarget_by_top[k], *t.nontarget_by_top[k]));
      ++own;
    }
  }
  EXPECT_EQ(own, f.report.tops_with_own_nontarget);
  // AddTo of what was read rebuilds the same set.
  DensitySet rebuilt;
  b.AddTo(&rebuilt);
  t.AddTo(&rebuilt);
  for (const std::string& name : f.trained.Names()) {
    ASSERT_NE(rebuilt.Find(name), nullptr) << name;
    EXPECT_TRUE(same(*rebuilt.Find(name), f.trained.Get(name))) << name;
  }
  EXPECT_EQ(rebuilt.provenance().at("match.tau"), f.trained.provenance().at("match.tau"));
}

}  // namespace
}  // namespace mvpose::exemplar
