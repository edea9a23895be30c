#include "mvpose/adapt/shape_objective.h"

#include <cmath>
#include <memory>
#include <numbers>
#include <random>
#include <stdexcept>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "mvpose/adapt/contour_objective.h"
#include "shape_test_utils.h"
#include "test_utils.h"

namespace mvpose::adapt {
namespace {

namespace pi = sq::pose_index;
constexpr double kDeg = std::numbers::pi / 180;
constexpr int kFrames = 2;

class ShapeObjectiveFixture : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    std::vector<sq::FullBodyPose> poses;
    for (int k = 0; k < kFrames; ++k) poses.push_back(testing::ShapeTestPose(k));
    scene_ = std::make_unique<testing::ShapeScene>(
        testing::MakeShapeScene(testing::TrueShape(), poses, 40.0f, /*with_colour=*/true));
  }
  static void TearDownTestSuite() { scene_.reset(); }

  // q off the truth: the generic shape (a few cm off) plus shape noise, and
  // perturbed poses, so that the rim vertices sit on DT slopes.
  static Eigen::VectorXd OffTruth(const ShapeObjective& objective, std::mt19937* rng) {
    std::normal_distribution<double> n01;
    Eigen::VectorXd q = objective.InitialParameters(sq::BodyShape::Generic());
    for (int i = 0; i < kShapeDim; ++i) {
      const int k = i % 7;
      q[i] += (k < 3 ? 0.003 : 0.02) * n01(*rng);
    }
    for (int f = 0; f < objective.num_frames(); ++f) {
      const int base = kShapeDim + 25 * f;
      for (int i = 0; i < 3; ++i) q[base + i] += 0.02 * n01(*rng);
      for (int i = 3; i < 25; ++i) {
        if (i != pi::kHeadTheta) q[base + i] += 3 * kDeg * n01(*rng);
      }
    }
    return q;
  }

  static std::unique_ptr<testing::ShapeScene> scene_;
};
std::unique_ptr<testing::ShapeScene> ShapeObjectiveFixture::scene_;

// Central differences of Evaluate() on the frozen sets against the
// analytic gradient, separately scaled for the shape and the pose block.
void ExpectGradientMatches(const ShapeObjective& objective, const Eigen::VectorXd& q, double h,
                           double rel_tol, const char* what) {
  Eigen::VectorXd g;
  objective.Evaluate(q, &g);
  auto f = [&](const Eigen::VectorXd& x) {
    Eigen::VectorXd out(1);
    out[0] = objective.Evaluate(x);
    return out;
  };
  const Eigen::VectorXd numeric = testing::NumericJacobian(f, q, h).transpose();
  const Eigen::VectorXd num_shape = numeric.head(kShapeDim),
                        num_pose = numeric.tail(numeric.size() - kShapeDim);
  const double shape_scale = num_shape.cwiseAbs().maxCoeff();
  const double pose_scale = num_pose.cwiseAbs().maxCoeff();
  EXPECT_GT(shape_scale, 1.0) << what;  // a real slope (px per m)
  EXPECT_GT(pose_scale, 1.0) << what;
  EXPECT_THAT(Eigen::VectorXd(g.head(kShapeDim)),
              testing::EigenNear(num_shape, rel_tol * shape_scale))
      << what;
  EXPECT_THAT(Eigen::VectorXd(g.tail(g.size() - kShapeDim)),
              testing::EigenNear(num_pose, rel_tol * pose_scale))
      << what;
}

TEST(ShapeObjectivePacking, RoundTrip) {
  const sq::BodyShape shape = testing::TrueShape();
  const std::vector<sq::FullBodyPose> poses = {testing::ShapeTestPose(0),
                                               testing::ShapeTestPose(3)};
  const Eigen::VectorXd q = PackShapeAndPoses(shape, poses);
  ASSERT_EQ(q.size(), ShapeAdaptationDim(2));
  EXPECT_EQ(q.size(), 113);
  sq::BodyShape::Vector s;
  std::vector<sq::FullBodyPose> p;
  UnpackShapeAndPoses(q, &s, &p);
  EXPECT_EQ(s, shape.AsVector());
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[1].vector(), poses[1].vector());
  EXPECT_THROW(UnpackShapeAndPoses(Eigen::VectorXd::Zero(70), &s, &p), std::invalid_argument);
}

TEST_F(ShapeObjectiveFixture, ContourTermEqualsContourObjectiveAtTheSampledShape) {
  ShapeObjectiveOptions o;
  o.vertex_spacing = 0.04;
  o.texture_weight = 0;
  o.penalty_weight = 0;
  o.outline_weight = 0;  // E_s alone
  ShapeObjective objective(scene_->frames, o);
  std::mt19937 rng(testing::TestSeed());
  const Eigen::VectorXd q = OffTruth(objective, &rng);
  objective.Linearize(q);
  Eigen::VectorXd g;
  ShapeObjectiveTerms terms;
  const double e = objective.Evaluate(q, &g, &terms);
  EXPECT_EQ(e, terms.contour);
  // The same with ContourObjective over the frames (same model options,
  // so the same vertices and rim sets).
  ContourModelOptions mo = o.contour;
  mo.vertex_spacing = o.vertex_spacing;
  mo.full_body = true;
  auto model = std::make_shared<const ContourModel>(objective.SampledShape(), mo);
  ContourObjective contour(model);
  sq::BodyShape::Vector s;
  std::vector<sq::FullBodyPose> poses;
  UnpackShapeAndPoses(q, &s, &poses);
  double expected = 0;
  int rim_total = 0;
  for (int f = 0; f < kFrames; ++f) {
    std::vector<DistanceMap> maps;
    for (const AdaptationView& v : scene_->frames[f].views) maps.push_back(v.distance);
    const RimSet rim = contour.FindRim(poses[f], maps);
    rim_total += rim.Total();
    Eigen::Matrix<double, 25, 1> gf;
    expected += contour.Evaluate(poses[f], maps, rim, &gf) / kFrames;
    EXPECT_THAT(Eigen::VectorXd(g.segment<25>(kShapeDim + 25 * f)),
                testing::EigenNear(Eigen::VectorXd(gf / kFrames), 1e-9));
  }
  EXPECT_EQ(terms.rim_vertices, rim_total);
  EXPECT_GT(rim_total, 100);
  EXPECT_NEAR(e, expected, 1e-12);
}

TEST_F(ShapeObjectiveFixture, ContourGradientMatchesCentralDifferences) {
  ShapeObjectiveOptions o;
  o.vertex_spacing = 0.04;
  o.texture_weight = 0;
  o.penalty_weight = 0;
  o.outline_weight = 0;  // E_s alone
  ShapeObjective objective(scene_->frames, o);
  std::mt19937 rng(testing::TestSeed());
  for (int trial = 0; trial < 2; ++trial) {
    const Eigen::VectorXd q = OffTruth(objective, &rng);
    std::mt19937 subset_rng(trial);
    objective.Linearize(q, trial == 1 ? &subset_rng : nullptr, 1.0 / 3);
    ShapeObjectiveTerms terms;
    EXPECT_GT(objective.Evaluate(q, nullptr, &terms), 1.0);
    EXPECT_EQ(terms.texture, 0.0);
    // h = 1e-7 (m or rad) moves a vertex ~1e-5 px: few cross a DT cell border.
    ExpectGradientMatches(objective, q, 1e-7, 1e-4, trial == 0 ? "all vertices" : "a third");
  }
}

TEST_F(ShapeObjectiveFixture, FullObjectiveGradientMatchesCentralDifferences) {
  // All three terms, with the texture weighted up so that its gradient
  // counts, and the penalties active: a head 2 cm too wide (d_M ~ 7 > 3),
  // a hand squareness above its box, a shoulder below its Table A.1 box.
  ShapeObjectiveOptions o;
  o.vertex_spacing = 0.04;
  o.texture_weight = 0.05;
  o.penalty_weight = 0.5;
  o.outline_weight = 0;  // the method's terms (E_o: OutlineGradientMatchesCentralDifferences)
  ShapeObjective objective(scene_->frames, o);
  ASSERT_TRUE(objective.has_texture());
  std::mt19937 rng(testing::TestSeed() + 1);
  Eigen::VectorXd q = OffTruth(objective, &rng);
  q[7 * static_cast<int>(sq::PartType::kHead) + 0] += 0.02;
  q[7 * static_cast<int>(sq::PartType::kHand) + 3] = 1.05;
  q[kShapeDim + pi::kLeftShoulderTheta] = 10 * kDeg;
  std::mt19937 subset_rng(7);
  objective.Linearize(q, &subset_rng, 0.5);
  ShapeObjectiveTerms terms;
  objective.Evaluate(q, nullptr, &terms);
  EXPECT_GT(terms.texture, 1.0);
  EXPECT_GT(terms.texture_vertices, 50);
  EXPECT_GT(terms.shape_penalty, 1.0);
  EXPECT_GT(terms.pose_penalty, 0.0);
  EXPECT_NEAR(
      terms.total,
      terms.contour + 0.05 * terms.texture + 0.5 * (terms.pose_penalty + terms.shape_penalty),
      1e-9);
  ExpectGradientMatches(objective, q, 1e-7, 1e-4, "E_s + lambda E_t + mu E_p");

  // The texture part of the gradient is not negligible (so the check above
  // covers it): the difference to the lambda = 0 gradient on the same sets.
  Eigen::VectorXd g_all, g_no_texture;
  objective.Evaluate(q, &g_all);
  ShapeObjectiveOptions o0 = o;
  o0.texture_weight = 0;
  ShapeObjective no_texture(scene_->frames, o0);
  std::mt19937 same_rng(7);
  no_texture.Linearize(q, &same_rng, 0.5);
  no_texture.Evaluate(q, &g_no_texture);
  EXPECT_GT((g_all - g_no_texture).cwiseAbs().maxCoeff(), 0.05 * g_all.cwiseAbs().maxCoeff());
}

TEST_F(ShapeObjectiveFixture, OutlineGradientMatchesCentralDifferences) {
  // E_s + w_o E_o: the reverse term's gradient goes through each outline
  // point's nearest rim vertex.
  ShapeObjectiveOptions o;
  o.vertex_spacing = 0.04;
  o.texture_weight = 0;
  o.penalty_weight = 0;
  o.outline_weight = 1.5;
  ShapeObjective objective(scene_->frames, o);
  ShapeObjectiveOptions o0 = o;
  o0.outline_weight = 0;
  ShapeObjective without(scene_->frames, o0);
  std::mt19937 rng(testing::TestSeed() + 2);
  for (int trial = 0; trial < 2; ++trial) {
    const Eigen::VectorXd q = OffTruth(objective, &rng);
    std::mt19937 subset_rng(trial), same_rng(trial);
    objective.Linearize(q, trial == 1 ? &subset_rng : nullptr, 1.0 / 3);
    without.Linearize(q, trial == 1 ? &same_rng : nullptr, 1.0 / 3);
    ShapeObjectiveTerms terms, terms0;
    objective.Evaluate(q, nullptr, &terms);
    without.Evaluate(q, nullptr, &terms0);
    EXPECT_GT(terms.outline, 1.0);
    EXPECT_EQ(terms0.outline, 0.0);  // off: not computed
    EXPECT_EQ(terms.contour, terms0.contour);
    EXPECT_NEAR(terms.total, terms.contour + 1.5 * terms.outline, 1e-9);
    ExpectGradientMatches(objective, q, 1e-7, 1e-4, trial == 0 ? "E_o, all vertices" : "E_o, a third");
    // The E_o part of the gradient is not negligible.
    Eigen::VectorXd g, g0;
    objective.Evaluate(q, &g);
    without.Evaluate(q, &g0);
    EXPECT_GT((g - g0).cwiseAbs().maxCoeff(), 0.1 * g.cwiseAbs().maxCoeff());
  }
}

TEST_F(ShapeObjectiveFixture, OutlineGradientMatchesCentralDifferencesOnAScaledGrid) {
  // The same frames on a DT grid twice as fine (index = 2 pixel - offset,
  // the grid of scaled images): the distances and their pixel gradients
  // carry the scale.
  std::vector<AdaptationFrame> frames = scene_->frames;
  for (AdaptationFrame& f : frames) {
    for (AdaptationView& v : f.views) {
      cv::Mat1f fine;
      cv::resize(v.distance.dt, fine, cv::Size(), 2.0, 2.0, cv::INTER_LINEAR);
      v.distance.dt = fine * 2.0f;
      v.distance.scale = 2.0;
      v.distance.offset *= 2;
      v.distance.truncation *= 2;
      for (Eigen::Vector2f& o : v.outline) o *= 2.0f;
      v.colour = cv::Mat3f();
    }
  }
  ShapeObjectiveOptions o;
  o.vertex_spacing = 0.04;
  o.texture_weight = 0;
  o.penalty_weight = 0;
  o.outline_weight = 1.5;
  ShapeObjective objective(frames, o);
  std::mt19937 rng(testing::TestSeed() + 3);
  const Eigen::VectorXd q = OffTruth(objective, &rng);
  objective.Linearize(q);
  ShapeObjectiveTerms terms;
  objective.Evaluate(q, nullptr, &terms);
  EXPECT_GT(terms.outline, 2.0);
  ExpectGradientMatches(objective, q, 1e-7, 1e-4, "E_o, scale 2");
}

TEST_F(ShapeObjectiveFixture, OutlineTermChargesArmsShorterThanThePerson) {
  // At the truth every outline point has a rim vertex near it; with the
  // arms 25 % shorter the outline of the person's hands and forearms is
  // left uncovered, which E_o charges for more than E_s does (the short
  // arm's rim still lies mostly along the person's arm edges).
  ShapeObjectiveOptions o;
  o.vertex_spacing = 0.03;
  o.outline_weight = 1;
  ShapeObjective objective(scene_->frames, o);
  sq::BodyShape short_arms = testing::TrueShape();
  for (sq::PartType t : {sq::PartType::kUpperArm, sq::PartType::kLowerArm}) short_arms[t].a3 *= 0.75;
  ShapeObjectiveTerms truth, shorter;
  objective.EvaluateFull(objective.InitialParameters(testing::TrueShape()), &truth);
  objective.EvaluateFull(objective.InitialParameters(short_arms), &shorter);
  EXPECT_LT(truth.outline, 1.5);
  EXPECT_GT(shorter.outline, 1.5 * truth.outline);
  EXPECT_GT(shorter.outline - truth.outline, 1.5 * (shorter.contour - truth.contour));
}

TEST_F(ShapeObjectiveFixture, GradientBlocksArePartsOfTheFullGradient) {
  ShapeObjectiveOptions o;
  o.vertex_spacing = 0.05;
  ShapeObjective objective(scene_->frames, o);
  std::mt19937 rng(testing::TestSeed());
  const Eigen::VectorXd q = OffTruth(objective, &rng);
  objective.Linearize(q);
  Eigen::VectorXd all, shape, poses;
  const double e = objective.Evaluate(q, &all);
  EXPECT_EQ(objective.Evaluate(q, &shape, nullptr, ShapeObjective::GradientBlocks::kShapeOnly), e);
  objective.Evaluate(q, &poses, nullptr, ShapeObjective::GradientBlocks::kPosesOnly);
  EXPECT_THAT(Eigen::VectorXd(shape.head(kShapeDim)),
              testing::EigenNear(Eigen::VectorXd(all.head(kShapeDim)), 1e-12));
  EXPECT_TRUE(shape.tail(shape.size() - kShapeDim).isZero(0));
  EXPECT_TRUE(poses.head(kShapeDim).isZero(0));
  EXPECT_THAT(Eigen::VectorXd(poses.tail(poses.size() - kShapeDim)),
              testing::EigenNear(Eigen::VectorXd(all.tail(all.size() - kShapeDim)), 1e-12));
  EXPECT_GT(all.head(kShapeDim).cwiseAbs().maxCoeff(), 1.0);
}

TEST_F(ShapeObjectiveFixture, TruthScoresBetterThanTheGenericShape) {
  ShapeObjectiveOptions o;
  o.vertex_spacing = 0.03;
  ShapeObjective objective(scene_->frames, o);
  ShapeObjectiveTerms truth, generic;
  objective.EvaluateFull(objective.InitialParameters(testing::TrueShape()), &truth);
  objective.EvaluateFull(objective.InitialParameters(sq::BodyShape::Generic()), &generic);
  // At the truth the rim lies on the outline (within the sampling and
  // visibility tolerances: < 1.5 px), and each vertex shows the same
  // surface colour in every view.
  EXPECT_LT(truth.contour, 1.5);
  EXPECT_LT(truth.contour, 0.6 * generic.contour);
  EXPECT_LT(truth.texture, generic.texture);
  EXPECT_EQ(truth.pose_penalty, generic.pose_penalty);
}

TEST_F(ShapeObjectiveFixture, ResamplingFollowsTheShape) {
  ShapeObjectiveOptions o;
  o.vertex_spacing = 0.05;
  ShapeObjective objective(scene_->frames, o);
  EXPECT_FALSE(objective.IsLinearized());
  Eigen::VectorXd q = objective.InitialParameters(sq::BodyShape::Generic());
  objective.Linearize(q);
  EXPECT_EQ(objective.SampledShape().AsVector(), sq::BodyShape::Generic().AsVector());
  q[2] += 0.01;  // torso a3
  objective.Linearize(q);
  EXPECT_EQ(objective.SampledShape().AsVector(), q.head(kShapeDim));
  // Within the tolerance the samples are kept.
  ShapeObjectiveOptions tol = o;
  tol.resample_tolerance = 0.02;
  ShapeObjective lazy(scene_->frames, tol);
  const Eigen::VectorXd q0 = lazy.InitialParameters(sq::BodyShape::Generic());
  lazy.Linearize(q0);
  lazy.Linearize(q);
  EXPECT_EQ(lazy.SampledShape().AsVector(), q0.head(kShapeDim));
  // EvaluateFull always re-samples at the shape it evaluates.
  lazy.EvaluateFull(q);
  EXPECT_EQ(lazy.SampledShape().AsVector(), q.head(kShapeDim));
}

TEST_F(ShapeObjectiveFixture, BadInputThrows) {
  ShapeObjective objective(scene_->frames);
  const Eigen::VectorXd q = objective.InitialParameters(sq::BodyShape::Generic());
  EXPECT_THROW(objective.Evaluate(q), std::logic_error);
  EXPECT_THROW(objective.Linearize(Eigen::VectorXd::Zero(63)), std::invalid_argument);
  Eigen::VectorXd bad = q;
  bad[3] = -1;  // torso e1
  EXPECT_THROW(objective.Linearize(bad), std::invalid_argument);
  EXPECT_THROW(objective.Linearize(q, nullptr, 0.0), std::invalid_argument);
  std::vector<AdaptationFrame> frames = scene_->frames;
  EXPECT_THROW(ShapeObjective(std::span<const AdaptationFrame>()), std::invalid_argument);
  frames[1].views.pop_back();
  EXPECT_THROW(ShapeObjective{frames}, std::invalid_argument);
  frames = scene_->frames;
  frames[0].views[0].colour = cv::Mat3f();
  frames[0].views[1].colour.release();
  EXPECT_NO_THROW(ShapeObjective{frames});
  ShapeObjectiveOptions o;
  o.vertex_spacing = -1;
  EXPECT_THROW(ShapeObjective(scene_->frames, o), std::invalid_argument);
}

}  // namespace
}  // namespace mvpose::adapt
