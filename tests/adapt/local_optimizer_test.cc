#include "mvpose/adapt/local_optimizer.h"

#include <chrono>
#include <cmath>
#include <ctime>
#include <memory>
#include <numbers>
#include <random>

#include <gtest/gtest.h>

#include "mvpose/sq/camera.h"
#include "mvpose/sq/metrics.h"
#include "mvpose/sq/raycaster.h"
#include "adapt_test_utils.h"
#include "test_utils.h"

namespace mvpose::adapt {
namespace {

namespace pi = sq::pose_index;
constexpr double kDeg = std::numbers::pi / 180;

// N(0, Sigma) with Sigma diagonal: sigma_position for the root, sigma_angle
// for the 13 estimated angles (theta_h stays fixed).
sq::UpperBodyPose Perturb(const sq::UpperBodyPose& truth, double sigma_position, double sigma_angle,
                          std::mt19937* rng) {
  std::normal_distribution<double> n01;
  sq::UpperBodyPose p = truth;
  for (int i = 0; i < 3; ++i) p[i] += sigma_position * n01(*rng);
  for (int i = 3; i < 17; ++i) {
    if (i != pi::kHeadTheta) p[i] += sigma_angle * n01(*rng);
  }
  return p;
}

class LocalOptimizerFixture : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    optimizer_ = std::make_unique<LocalOptimizer>(sq::BodyShape::Generic());
    views_ = std::make_unique<testing::SyntheticViews>(
        testing::MakeViews(optimizer_->model().raycaster(), testing::TestPose(), 40.0f));
  }
  static void TearDownTestSuite() {
    views_.reset();
    optimizer_.reset();
  }
  static std::unique_ptr<LocalOptimizer> optimizer_;
  static std::unique_ptr<testing::SyntheticViews> views_;
};
std::unique_ptr<LocalOptimizer> LocalOptimizerFixture::optimizer_;
std::unique_ptr<testing::SyntheticViews> LocalOptimizerFixture::views_;

TEST_F(LocalOptimizerFixture, PerturbedPosesMoveTowardsTheTruthAtEveryNoiseLevel) {
  const sq::BodyShape& shape = optimizer_->model().shape();
  const sq::UpperBodyPose truth = testing::TestPose();
  std::mt19937 rng(testing::TestSeed());
  struct Level {
    double sigma_position, sigma_angle;
  };
  // Mean input errors of about 3, 6, 10 and 15 cm (method Fig. 3.14 spans
  // 0-25 cm).
  const std::vector<Level> levels = {
      {0.01, 2 * kDeg}, {0.02, 4.2 * kDeg}, {0.035, 7 * kDeg}, {0.05, 10.5 * kDeg}};
  const int trials = 12;
  double total_seconds = 0;
  int runs = 0;
  const std::clock_t cpu0 = std::clock();
  for (const Level& level : levels) {
    double before = 0, after = 0, e_before = 0, e_after = 0;
    std::array<double, sq::kNumLocations> loc_before{}, loc_after{};
    for (int t = 0; t < trials; ++t) {
      const sq::UpperBodyPose start = Perturb(truth, level.sigma_position, level.sigma_angle, &rng);
      LocalOptimizerOptions o = optimizer_->options();
      o.seed = static_cast<std::uint32_t>(t + 1);
      const LocalOptimizationResult r = optimizer_->Optimize(start, views_->maps, o);
      total_seconds += r.seconds;
      ++runs;
      const sq::PosedBody body_truth = sq::PoseBody(shape, truth);
      const sq::PosedBody body_start = sq::PoseBody(shape, start);
      const sq::PosedBody body_result = sq::PoseBody(shape, r.pose);
      before += sq::PoseDistance(body_truth, body_start);
      after += sq::PoseDistance(body_truth, body_result);
      const auto lb = sq::LocationDistances(body_truth, body_start);
      const auto la = sq::LocationDistances(body_truth, body_result);
      for (int i = 0; i < sq::kNumLocations; ++i) {
        loc_before[i] += lb[i] / trials;
        loc_after[i] += la[i] / trials;
      }
      e_before += r.energy_before;
      e_after += r.energy_after;
      EXPECT_EQ(r.iterations, 80);
    }
    before /= trials;
    after /= trials;
    std::cout << "[ info     ] sigma " << level.sigma_position * 100 << " cm / "
              << level.sigma_angle / kDeg << " deg: mean d_x " << before * 100 << " -> " << after * 100
              << " cm, mean E " << e_before / trials << " -> " << e_after / trials << " px\n";
    std::cout << "[ info     ]   per location (cm):";
    for (int i = 0; i < sq::kNumLocations; ++i) {
      std::cout << " " << sq::Name(static_cast<sq::Location>(i)) << " " << loc_before[i] * 100 << "->"
                << loc_after[i] * 100;
    }
    std::cout << "\n";
    EXPECT_LT(after, 0.8 * before) << "sigma " << level.sigma_position;
    EXPECT_LT(e_after, e_before);
  }
  const double cpu_seconds = static_cast<double>(std::clock() - cpu0) / CLOCKS_PER_SEC;
  std::cout << "[ info     ] mean time per optimisation (80 iterations, 3 views): wall "
            << 1000 * total_seconds / runs << " ms, CPU " << 1000 * cpu_seconds / runs << " ms\n";
}

TEST_F(LocalOptimizerFixture, TheTruePoseStaysPut) {
  const sq::UpperBodyPose truth = testing::TestPose();
  const LocalOptimizationResult r = optimizer_->Optimize(truth, views_->maps);
  // E_s of the truth is the ~0.5 px offset of the outline pixels from the
  // true contour plus the rim sampling (see the contour objective tests).
  EXPECT_LT(r.contour_before, 1.0);
  EXPECT_LT(r.energy_after, r.energy_before + 0.1);
  EXPECT_LT(sq::PoseDistance(optimizer_->model().shape(), truth, r.pose), 0.01);
}

TEST_F(LocalOptimizerFixture, HeadThetaFixedAnglesCanonicalAndPositionOptional) {
  std::mt19937 rng(testing::TestSeed());
  const sq::UpperBodyPose start = Perturb(testing::TestPose(), 0.03, 6 * kDeg, &rng);
  LocalOptimizerOptions o = optimizer_->options();
  const LocalOptimizationResult r = optimizer_->Optimize(start, views_->maps, o);
  EXPECT_EQ(r.pose[pi::kHeadTheta], sq::kFixedHeadTheta);
  for (int i = 3; i < 17; ++i) {
    EXPECT_GT(r.pose[i], -std::numbers::pi);
    EXPECT_LE(r.pose[i], std::numbers::pi);
  }
  for (int i : {pi::kTorsoTheta, pi::kLeftShoulderTheta, pi::kRightShoulderTheta}) EXPECT_GE(r.pose[i], 0.0);
  EXPECT_GT((r.pose.position() - start.position()).norm(), 1e-3);  // the position moved

  o.optimize_position = false;
  const LocalOptimizationResult fixed = optimizer_->Optimize(start, views_->maps, o);
  EXPECT_EQ(fixed.pose.position(), start.position());
  EXPECT_LT(fixed.energy_after, fixed.energy_before);
}

TEST_F(LocalOptimizerFixture, DeterministicDescentWithAllRimVerticesAlsoConverges) {
  std::mt19937 rng(testing::TestSeed());
  const sq::UpperBodyPose start = Perturb(testing::TestPose(), 0.03, 6 * kDeg, &rng);
  LocalOptimizerOptions o = optimizer_->options();
  o.rim_fraction = 1;
  const LocalOptimizationResult a = optimizer_->Optimize(start, views_->maps, o);
  o.seed = 99;  // no effect without subsampling
  const LocalOptimizationResult b = optimizer_->Optimize(start, views_->maps, o);
  EXPECT_EQ(a.pose.vector(), b.pose.vector());
  const sq::BodyShape& shape = optimizer_->model().shape();
  EXPECT_LT(sq::PoseDistance(shape, testing::TestPose(), a.pose), 0.5 * sq::PoseDistance(shape, testing::TestPose(), start));
}

TEST_F(LocalOptimizerFixture, OptimizeManyEqualsOneByOneWithTheSameSeeds) {
  std::mt19937 rng(testing::TestSeed());
  std::vector<sq::UpperBodyPose> starts;
  for (int i = 0; i < 6; ++i) starts.push_back(Perturb(testing::TestPose(), 0.03, 6 * kDeg, &rng));
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<LocalOptimizationResult> many = optimizer_->OptimizeMany(starts, views_->maps);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(many.size(), starts.size());
  for (std::size_t i = 0; i < starts.size(); ++i) {
    LocalOptimizerOptions o = optimizer_->options();
    o.seed = optimizer_->options().seed + static_cast<std::uint32_t>(i);
    const LocalOptimizationResult one = optimizer_->Optimize(starts[i], views_->maps, o);
    EXPECT_EQ(many[i].pose.vector(), one.pose.vector()) << i;
    EXPECT_EQ(many[i].energy_after, one.energy_after) << i;
  }
  std::cout << "[ info     ] OptimizeMany: " << starts.size() << " hypotheses in " << seconds * 1000
            << " ms\n";
}

TEST_F(LocalOptimizerFixture, BadInputThrows) {
  sq::UpperBodyPose nan_pose = testing::TestPose();
  nan_pose[0] = std::nan("");
  EXPECT_THROW(optimizer_->Optimize(nan_pose, views_->maps), std::invalid_argument);
  std::vector<DistanceMap> bad = views_->maps;
  bad[0].scale = -1;
  EXPECT_THROW(optimizer_->Optimize(testing::TestPose(), bad), std::invalid_argument);
  LocalOptimizerOptions o;
  o.rim_fraction = 0;
  EXPECT_THROW(optimizer_->Optimize(testing::TestPose(), views_->maps, o), std::invalid_argument);
  EXPECT_THROW(LocalOptimizer(std::shared_ptr<const ContourModel>()), std::invalid_argument);
  ContourObjective foreign(std::make_shared<const ContourModel>(optimizer_->model().shared_raycaster()));
  EXPECT_THROW(optimizer_->Optimize(&foreign, testing::TestPose(), views_->maps, optimizer_->options()),
               std::invalid_argument);
}

}  // namespace
}  // namespace mvpose::adapt
