#include "mvpose/adapt/penalties.h"

#include <cmath>
#include <numbers>
#include <random>

#include <gtest/gtest.h>

#include "test_utils.h"

namespace mvpose::adapt {
namespace {

namespace pi = sq::pose_index;
constexpr double kDeg = std::numbers::pi / 180;

TEST(PoseBounds, TableA1RangesInRadians) {
  const PoseBounds b = PoseBounds::TableA1();
  ASSERT_TRUE(b.IsValid());
  EXPECT_NEAR(b.lower[pi::kTorsoPhi], 75 * kDeg, 1e-12);
  EXPECT_NEAR(b.upper[pi::kTorsoPhi], 90 * kDeg, 1e-12);
  EXPECT_NEAR(b.lower[pi::kTorsoTheta], 80 * kDeg, 1e-12);
  EXPECT_NEAR(b.upper[pi::kTorsoTheta], 100 * kDeg, 1e-12);
  EXPECT_NEAR(b.lower[pi::kHeadPhi], -30 * kDeg, 1e-12);
  EXPECT_NEAR(b.upper[pi::kHeadPhi], 0, 1e-12);
  EXPECT_NEAR(b.lower[pi::kHeadPsi], -30 * kDeg, 1e-12);
  for (int base : {pi::kLeftShoulderPhi, pi::kRightShoulderPhi}) {
    EXPECT_NEAR(b.lower[base], -45 * kDeg, 1e-12);
    EXPECT_NEAR(b.upper[base], 144 * kDeg, 1e-12);
    EXPECT_NEAR(b.lower[base + 1], 15 * kDeg, 1e-12);
    EXPECT_NEAR(b.upper[base + 1], 148 * kDeg, 1e-12);
    EXPECT_NEAR(b.lower[base + 2], -80 * kDeg, 1e-12);
    EXPECT_NEAR(b.upper[base + 2], 100 * kDeg, 1e-12);
  }
  EXPECT_NEAR(b.upper[pi::kLeftElbow], 140 * kDeg, 1e-12);
  EXPECT_NEAR(b.lower[pi::kRightElbow], 0, 1e-12);
  // Unbounded: root position, torso heading, the fixed theta_h, the legs.
  for (int i : {pi::kX, pi::kY, pi::kZ, pi::kTorsoPsi, pi::kHeadTheta, pi::kLeftHipPhi, pi::kRightKnee}) {
    EXPECT_FALSE(b.bounded[i]) << i;
  }
}

TEST(PosePenalty, ZeroInsideTheBoxIncludingFarPositionsAndHeadings) {
  const PoseBounds b = PoseBounds::TableA1();
  sq::UpperBodyPose pose = sq::UpperBodyPose::Canonical({100.0, -50.0, 7.0});
  pose[pi::kTorsoPhi] = 80 * kDeg;
  pose[pi::kTorsoPsi] = 3.0;  // any heading
  pose[pi::kLeftElbow] = 70 * kDeg;
  Eigen::Matrix<double, 17, 1> g;
  g.setConstant(1);
  EXPECT_EQ(PosePenalty(b, pose, &g), 0.0);
  EXPECT_TRUE(g.isZero(0));
}

TEST(PosePenalty, ValueMatchesDefinition) {
  const PoseBounds b = PoseBounds::TableA1();
  sq::UpperBodyPose pose = sq::UpperBodyPose::Canonical();
  // Elbow 10 % of the box width above u, torso theta 20 % below l.
  const double elbow_width = 140 * kDeg;
  const double theta_width = 20 * kDeg;
  pose[pi::kLeftElbow] = 140 * kDeg + 0.1 * elbow_width;
  pose[pi::kTorsoTheta] = 80 * kDeg - 0.2 * theta_width;
  Eigen::Matrix<double, 17, 1> g;
  EXPECT_NEAR(PosePenalty(b, pose, &g), 0.1 * 0.1 + 0.2 * 0.2, 1e-12);
  EXPECT_NEAR(g[pi::kLeftElbow], 2 * 0.1 / elbow_width, 1e-12);
  EXPECT_NEAR(g[pi::kTorsoTheta], -2 * 0.2 / theta_width, 1e-12);
  for (int i = 0; i < 17; ++i) {
    if (i != pi::kLeftElbow && i != pi::kTorsoTheta) {
      EXPECT_EQ(g[i], 0.0) << i;
    }
  }
}

TEST(PosePenalty, GradientMatchesCentralDifferences) {
  PoseBounds b = PoseBounds::TableA1();
  // Bound the legs too, to exercise the full-body overload.
  for (int i = pi::kLeftHipPhi; i < sq::kFullBodyPoseDim; ++i) {
    b.lower[i] = -0.5;
    b.upper[i] = 0.7;
    b.bounded[i] = true;
  }
  std::mt19937 rng(testing::TestSeed());
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  for (int trial = 0; trial < 20; ++trial) {
    sq::FullBodyPose pose;
    for (int i = 0; i < sq::kFullBodyPoseDim; ++i) pose[i] = u(rng);
    // Keep away from the kinks at the bounds (the gradient is continuous
    // there, but the central difference straddling it is not exact).
    for (int i = 0; i < sq::kFullBodyPoseDim; ++i) {
      if (b.bounded[i] && (std::abs(pose[i] - b.lower[i]) < 1e-3 || std::abs(pose[i] - b.upper[i]) < 1e-3)) {
        pose[i] += 0.01;
      }
    }
    Eigen::Matrix<double, 25, 1> g;
    const double e = PosePenalty(b, pose, &g);
    EXPECT_GT(e, 0);
    auto f = [&](const Eigen::VectorXd& x) {
      Eigen::VectorXd out(1);
      out[0] = PosePenalty(b, sq::FullBodyPose(Eigen::Matrix<double, 25, 1>(x)));
      return out;
    };
    const Eigen::MatrixXd J = testing::NumericJacobian(f, pose.vector(), 1e-6);
    // Quadratic pieces: central differences are exact up to rounding.
    EXPECT_THAT(Eigen::VectorXd(g), testing::EigenNear(Eigen::VectorXd(J.transpose()), 1e-7));

    // The upper-body overload is the head of the full-body one.
    Eigen::Matrix<double, 17, 1> g17;
    const double e17 = PosePenalty(b, pose.UpperBody(), &g17);
    EXPECT_THAT(g17, testing::EigenNear(Eigen::Matrix<double, 17, 1>(g.head<17>()), 1e-15));
    EXPECT_LE(e17, e);
  }
}

TEST(PosePenalty, InvalidBoundsThrow) {
  PoseBounds b = PoseBounds::TableA1();
  b.upper[pi::kLeftElbow] = b.lower[pi::kLeftElbow];
  std::string why;
  EXPECT_FALSE(b.IsValid(&why));
  EXPECT_NE(why.find("12"), std::string::npos) << why;
  EXPECT_THROW(PosePenalty(b, sq::UpperBodyPose::Canonical()), std::invalid_argument);
}

}  // namespace
}  // namespace mvpose::adapt
