#include "mvpose/adapt/tree_adaptation.h"

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "mvpose/exemplar/exemplar_renderer.h"
#include "mvpose/exemplar/features.h"
#include "mvpose/exemplar/pose_space.h"
#include "mvpose/exemplar/tree_builder.h"
#include "mvpose/sq/metrics.h"
#include "../test_utils.h"
#include "shape_test_utils.h"

namespace mvpose::adapt {
namespace {

using exemplar::EdgePoint;

TEST(OptimalAssignment, MatchesBruteForceOnSmallMatrices) {
  std::mt19937 rng(testing::TestSeed());
  std::uniform_real_distribution<double> u(0, 1);
  for (int trial = 0; trial < 30; ++trial) {
    const int rows = 1 + trial % 6, cols = 1 + (trial / 6) % 6;
    Eigen::MatrixXd c(rows, cols);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < cols; ++j) c(i, j) = u(rng);
    const std::vector<int> got = OptimalAssignment(c);
    ASSERT_EQ(static_cast<int>(got.size()), rows);
    double got_cost = 0;
    std::vector<int> used(cols, 0);
    int assigned = 0;
    for (int i = 0; i < rows; ++i) {
      if (got[i] < 0) continue;
      ASSERT_LT(got[i], cols);
      EXPECT_EQ(used[got[i]]++, 0) << "column used twice";
      got_cost += c(i, got[i]);
      ++assigned;
    }
    EXPECT_EQ(assigned, std::min(rows, cols));
    // Brute force over all injective maps of the smaller side.
    double best = std::numeric_limits<double>::infinity();
    std::vector<int> perm(std::max(rows, cols));
    for (int k = 0; k < static_cast<int>(perm.size()); ++k) perm[k] = k;
    do {
      double s = 0;
      for (int i = 0; i < rows; ++i)
        if (perm[i] < cols) s += c(i, perm[i]);
      best = std::min(best, s);
    } while (std::next_permutation(perm.begin(), perm.end()));
    EXPECT_NEAR(got_cost, best, 1e-9) << rows << "x" << cols;
  }
}

TEST(ThinPlateSpline, InterpolatesWithoutRegularisationAndReproducesAffineMaps) {
  std::mt19937 rng(testing::TestSeed(2));
  std::uniform_real_distribution<double> u(-40, 40);
  std::vector<Eigen::Vector2d> src, dst, affine;
  Eigen::Matrix2d A;
  A << 1.1, 0.2, -0.1, 0.9;
  const Eigen::Vector2d t(3, -2);
  for (int i = 0; i < 20; ++i) {
    src.emplace_back(u(rng), u(rng));
    dst.push_back(src.back() + Eigen::Vector2d(0.1 * u(rng), 0.1 * u(rng)));
    affine.push_back(A * src.back() + t);
  }
  const ThinPlateSpline exact(src, dst, 0.0);
  for (std::size_t i = 0; i < src.size(); ++i) EXPECT_LT((exact(src[i]) - dst[i]).norm(), 1e-6);
  // An affine map is reproduced everywhere, even regularised.
  const ThinPlateSpline smooth(src, affine, 1000.0);
  for (int k = 0; k < 10; ++k) {
    const Eigen::Vector2d p(u(rng), u(rng));
    EXPECT_LT((smooth(p) - (A * p + t)).norm(), 1e-6);
    EXPECT_LT((smooth.Jacobian(p) - A).norm(), 1e-6);
  }
  // The closed-form Jacobian against central differences of a non-affine warp.
  for (int k = 0; k < 10; ++k) {
    const Eigen::Vector2d p(u(rng), u(rng));
    Eigen::Matrix2d fd;
    const double h = 1e-4;
    fd.col(0) = (exact(p + Eigen::Vector2d(h, 0)) - exact(p - Eigen::Vector2d(h, 0))) / (2 * h);
    fd.col(1) = (exact(p + Eigen::Vector2d(0, h)) - exact(p - Eigen::Vector2d(0, h))) / (2 * h);
    EXPECT_LT((exact.Jacobian(p) - fd).norm(), 1e-5 * (1 + fd.norm()));
  }
  EXPECT_THROW(ThinPlateSpline(src, std::vector<Eigen::Vector2d>(3), 0.0), std::invalid_argument);
  EXPECT_THROW(ThinPlateSpline({src[0], src[1]}, {dst[0], dst[1]}, 0.0), std::invalid_argument);
}

// Points of an ellipse outline (contour order) with gradient bins.
std::vector<EdgePoint> Ellipse(double ax, double ay, int bins) {
  std::vector<EdgePoint> out;
  for (int k = 0; k < 240; ++k) {
    const double t = 2 * std::numbers::pi * k / 240;
    EdgePoint p;
    p.x = static_cast<std::int16_t>(std::lround(ax * std::cos(t)));
    p.y = static_cast<std::int16_t>(std::lround(ay * std::sin(t)));
    // The outward normal of the ellipse.
    p.bin = static_cast<std::uint8_t>(exemplar::OrientationBin(std::atan2(std::sin(t) / ay, std::cos(t) / ax), bins));
    if (out.empty() || !(out.back() == p)) out.push_back(p);
  }
  return out;
}

TEST(FitOutlineWarp, ShapeContextsMatchAStretchedOutline) {
  const int bins = 8;
  const std::vector<EdgePoint> from = Ellipse(30, 50, bins), to = Ellipse(36, 55, bins);
  const ThinPlateSpline warp = FitOutlineWarp(from, to);
  ASSERT_FALSE(warp.identity());
  const std::vector<EdgePoint> warped = WarpPoints(from, warp, bins);
  ASSERT_FALSE(warped.empty());
  const double before = SymmetricChamfer(from, to), after = SymmetricChamfer(warped, to);
  EXPECT_GT(before, 3.0);
  EXPECT_LT(after, 0.35 * before) << before << " -> " << after;
  // The orientations follow the warp: a warped point's bin is the target's
  // nearest point's bin (or a neighbour).
  int agree = 0;
  for (const EdgePoint& p : warped) {
    const EdgePoint* best = &to[0];
    for (const EdgePoint& q : to)
      if ((q.x - p.x) * (q.x - p.x) + (q.y - p.y) * (q.y - p.y) <
          (best->x - p.x) * (best->x - p.x) + (best->y - p.y) * (best->y - p.y))
        best = &q;
    const int d = std::abs(best->bin - p.bin);
    if (std::min(d, bins - d) <= 1) ++agree;
  }
  EXPECT_GT(agree, 0.9 * static_cast<double>(warped.size()));
}

// A person 12 % larger than the generic model in every part (a model vertex
// error of several centimetres, the range of the adaptation experiments).
sq::BodyShape LargerShape() {
  sq::BodyShape s = sq::BodyShape::Generic();
  for (auto& p : s.parts) {
    p.a1 *= 1.12;
    p.a2 *= 1.12;
    p.a3 *= 1.12;
  }
  return s;
}

// A tiny tree of the generic model adapted to a larger person: the warped
// leaves are closer to the re-rendered ones than the unadapted leaves are.
TEST(AdaptTree, WarpedExemplarsAreCloserToReRenderedOnesThanTheGenericOnes) {
  const sq::BodyShape generic = sq::BodyShape::Generic();
  const exemplar::ExemplarTree tree = exemplar::ExemplarTree::FromData(
      exemplar::BuildTree(generic, exemplar::TreeBuildOptions::Preset("tiny")));
  const sq::BodyShape shape = LargerShape();
  const double vertex_cm = 100 * sq::ModelVertexError(generic, shape);
  EXPECT_GT(vertex_cm, 3.0);
  TreeAdaptationOptions options;
  options.check_nodes = 150;
  TreeAdaptationReport report;
  const exemplar::TreeData data = AdaptTree(tree, shape, options, &report);
  std::string why;
  ASSERT_TRUE(data.IsValid(&why)) << why;
  EXPECT_EQ(data.shape_hash, exemplar::ShapeHash(shape));
  const exemplar::ExemplarTree adapted = exemplar::ExemplarTree::FromData(data);
  // Same structure and poses, other points.
  ASSERT_EQ(adapted.nodes().size(), tree.nodes().size());
  for (std::size_t i = 0; i < tree.nodes().size(); ++i) {
    EXPECT_EQ(adapted.nodes()[i].prototype_key, tree.nodes()[i].prototype_key);
    EXPECT_EQ(adapted.nodes()[i].num_children, tree.nodes()[i].num_children);
  }
  EXPECT_TRUE(std::equal(adapted.pose_to_leaf().begin(), adapted.pose_to_leaf().end(), tree.pose_to_leaf().begin()));
  // The upper levels are the new shape's renderings.
  const exemplar::TreeBuildOptions build = exemplar::BuildOptionsOf(tree);
  const exemplar::PoseSpace space(build.pose_space, shape);
  const exemplar::ExemplarRenderer renderer(shape, build.view);
  const exemplar::TreeNode& n2 = adapted.level(2)[3];
  const std::vector<EdgePoint> r2 = renderer.Render(space.PoseOf(n2.prototype_key));
  const auto p2 = adapted.points(n2);
  EXPECT_TRUE(std::equal(p2.begin(), p2.end(), r2.begin(), r2.end()));
  // The options still parse, with the provenance of the adaptation.
  EXPECT_EQ(exemplar::BuildOptionsOf(adapted).preset, "tiny");
  EXPECT_NE(adapted.build_parameters_json().find("adapted"), std::string::npos);

  const int l = tree.num_levels() - 1;  // the default warp level
  EXPECT_EQ(report.warp_level, l);
  EXPECT_EQ(report.rerendered, static_cast<int>(tree.level_begin(l + 1)));
  EXPECT_EQ(report.warped, static_cast<int>(tree.nodes().size() - tree.level_begin(l + 1)));
  ASSERT_GT(report.checked, 100);
  EXPECT_GT(report.chamfer_unadapted, 0.5);
  EXPECT_LT(report.chamfer_adapted, 0.8 * report.chamfer_unadapted) << report.ToString();
  std::printf("model vertex error %.1f cm\n%s\n", vertex_cm, report.ToString().c_str());

  // Re-rendering instead: every exemplar is the new shape's rendering.
  options.method = TreeAdaptationOptions::Method::kRerender;
  TreeAdaptationReport full;
  const exemplar::ExemplarTree rerendered = exemplar::ExemplarTree::FromData(AdaptTree(tree, shape, options, &full));
  EXPECT_EQ(full.warps, 0);
  EXPECT_EQ(full.checked, 0);
  EXPECT_EQ(full.rerendered, static_cast<int>(tree.nodes().size()));
  for (std::size_t i : {std::size_t{0}, tree.nodes().size() / 2, tree.nodes().size() - 1}) {
    const exemplar::TreeNode& n = rerendered.nodes()[i];
    const std::vector<EdgePoint> r = renderer.Render(space.PoseOf(n.prototype_key));
    const auto p = rerendered.points(n);
    EXPECT_TRUE(std::equal(p.begin(), p.end(), r.begin(), r.end())) << "node " << i;
  }
  // A warp level outside 1..L-1 is refused.
  options.method = TreeAdaptationOptions::Method::kWarp;
  options.warp_level = tree.num_levels();
  EXPECT_THROW(AdaptTree(tree, shape, options), std::invalid_argument);
}

}  // namespace
}  // namespace mvpose::adapt
