#include "mvpose/tracking/inverse_kinematics.h"

#include <chrono>
#include <cmath>
#include <iostream>
#include <limits>
#include <random>
#include <utility>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "test_utils.h"

namespace mvpose::tracking {
namespace {

using ::mvpose::testing::EigenNear;
namespace pi = sq::pose_index;
constexpr double kDeg = M_PI / 180;

// A random pose within the Table A.1 ranges (legs: plausible ranges).
sq::FullBodyPose RandomPose(std::mt19937& rng) {
  auto u = [&rng](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
  sq::FullBodyPose p;
  p.set_position(Eigen::Vector3d(u(-2, 2), u(-2, 2), u(0.9, 1.3)));
  p[pi::kTorsoPhi] = u(75, 90) * kDeg;
  p[pi::kTorsoTheta] = u(80, 100) * kDeg;
  p[pi::kTorsoPsi] = u(-180, 180) * kDeg;
  p[pi::kHeadPhi] = u(-30, 0) * kDeg;
  p[pi::kHeadPsi] = u(-30, 30) * kDeg;
  for (int base : {pi::kLeftShoulderPhi, pi::kRightShoulderPhi}) {
    p[base] = u(-45, 144) * kDeg;
    p[base + 1] = u(15, 148) * kDeg;
    p[base + 2] = u(-80, 100) * kDeg;
    p[base + 3] = u(10, 140) * kDeg;
  }
  for (int base : {pi::kLeftHipPhi, pi::kRightHipPhi}) {
    p[base] = u(-180, 180) * kDeg;
    p[base + 1] = u(10, 60) * kDeg;
    p[base + 2] = u(-30, 30) * kDeg;
    p[base + 3] = u(10, 100) * kDeg;
  }
  return p;
}

sq::FullBodyPose Perturb(const sq::FullBodyPose& p, std::mt19937& rng, double angle, double position) {
  std::uniform_real_distribution<double> u(-1, 1);
  sq::FullBodyPose q = p;
  for (int i = 0; i < 3; ++i) q[i] += position * u(rng);
  for (int i = 3; i < sq::kFullBodyPoseDim; ++i)
    if (i != pi::kHeadTheta) q[i] += angle * u(rng);
  return q;
}

IkTargets TargetsOf(const sq::PosedBody& body) {
  IkTargets t = IkTargets::FromJoints(body.joints);
  t.locations = body.locations;
  t.location_weights.fill(1.0);
  return t;
}

double MaxPointError(const sq::PosedBody& a, const sq::PosedBody& b) {
  double e = 0;
  for (int j = 0; j < sq::kNumJoints; ++j) e = std::max(e, (a.joints[j] - b.joints[j]).norm());
  for (int l = 0; l < sq::kNumLocations; ++l) e = std::max(e, (a.locations[l] - b.locations[l]).norm());
  return e;
}

TEST(InverseKinematics, RecoversRandomPosesFromTheirJoints) {
  std::mt19937 rng(mvpose::testing::TestSeed());
  const sq::BodyShape shape = sq::BodyShape::Generic();
  double total_us = 0;
  int fits = 0;
  for (int trial = 0; trial < 50; ++trial) {
    const sq::FullBodyPose truth = RandomPose(rng);
    const sq::PosedBody body = sq::PoseBody(shape, truth);
    const sq::FullBodyPose start = Perturb(truth, rng, 20 * kDeg, 0.1);
    const auto t0 = std::chrono::steady_clock::now();
    const IkResult r = FitPose(shape, TargetsOf(body), start);
    total_us += std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
    ++fits;
    EXPECT_TRUE(r.converged) << trial;
    EXPECT_LT(r.joint_rms, 1e-4) << trial;
    EXPECT_LT(MaxPointError(sq::PoseBody(shape, r.pose), body), 1e-4) << trial;
    EXPECT_DOUBLE_EQ(r.pose[pi::kHeadTheta], sq::kFixedHeadTheta);
    // Canonical form.
    for (int base : {pi::kLeftShoulderPhi, pi::kRightShoulderPhi, pi::kLeftHipPhi, pi::kRightHipPhi})
      EXPECT_GE(r.pose[base + 1], 0.0);
  }
  std::cout << "[ timing   ] FitPose (14 joints + 8 locations, warm start): " << total_us / fits
            << " us per fit\n";
}

TEST(InverseKinematics, PartRotationsFixTheUnobservedAngles) {
  std::mt19937 rng(mvpose::testing::TestSeed(7));
  const sq::BodyShape shape = sq::BodyShape::Generic();
  for (int trial = 0; trial < 20; ++trial) {
    sq::FullBodyPose truth = RandomPose(rng);
    truth[pi::kLeftElbow] = 0;  // the shoulder twist is invisible in the joints
    const sq::PosedBody body = sq::PoseBody(shape, truth);
    IkTargets targets = TargetsOf(body);
    for (int p = 0; p < sq::kNumFullBodyParts; ++p) targets.part_rotations[p] = body.world_from_part[p].linear();
    const IkResult r = FitPose(shape, targets, Perturb(truth, rng, 15 * kDeg, 0.05));
    const sq::PosedBody fitted = sq::PoseBody(shape, r.pose);
    for (int p = 0; p < sq::kNumFullBodyParts; ++p)
      EXPECT_THAT(fitted.world_from_part[p].matrix(), EigenNear(body.world_from_part[p].matrix(), 1e-6))
          << trial << " part " << p;
  }
}

TEST(InverseKinematics, PriorKeepsAnUnobservedTwist) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  sq::FullBodyPose truth;
  truth.set_position(Eigen::Vector3d(0, 0, 1.2));
  truth[pi::kLeftShoulderTheta] = 60 * kDeg;
  truth[pi::kLeftShoulderPhi] = 30 * kDeg;
  truth[pi::kLeftElbow] = 0;
  const sq::PosedBody body = sq::PoseBody(shape, truth);
  sq::FullBodyPose start = truth;
  start[pi::kLeftShoulderPsi] = 40 * kDeg;  // twist: no joint moves
  const IkResult r = FitPose(shape, body.joints, start);
  EXPECT_LT(r.joint_rms, 1e-6);
  EXPECT_NEAR(r.pose[pi::kLeftShoulderPsi], 40 * kDeg, 1e-6);
}

TEST(InverseKinematics, UpperBodyOnlyKeepsTheLegs) {
  std::mt19937 rng(mvpose::testing::TestSeed(11));
  const sq::BodyShape shape = sq::BodyShape::Generic();
  const sq::FullBodyPose truth = RandomPose(rng);
  const sq::PosedBody body = sq::PoseBody(shape, truth);
  sq::FullBodyPose start = Perturb(truth, rng, 10 * kDeg, 0.05);
  start.vector().tail<8>() = truth.vector().tail<8>();
  IkOptions options;
  options.upper_body_only = true;
  IkTargets targets = TargetsOf(body);
  const IkResult r = FitPose(shape, targets, start, options);
  EXPECT_LT(r.joint_rms, 1e-4);
  for (int i = sq::kUpperBodyPoseDim; i < sq::kFullBodyPoseDim; ++i)
    EXPECT_NEAR(sq::WrapAngle(r.pose[i] - truth[i]), 0.0, 1e-12) << i;
  // The legs do not move even when their targets disagree.
  targets.joints[static_cast<int>(sq::Joint::kLeftKnee)] += Eigen::Vector3d(0.3, 0, 0);
  const IkResult r2 = FitPose(shape, targets, start, options);
  EXPECT_NEAR(sq::WrapAngle(r2.pose[pi::kLeftKnee] - truth[pi::kLeftKnee]), 0.0, 1e-12);
}

TEST(InverseKinematics, PoseFromPartFramesIsExactForModelFrames) {
  std::mt19937 rng(mvpose::testing::TestSeed(5));
  const sq::BodyShape shape = sq::BodyShape::Generic();
  for (int trial = 0; trial < 50; ++trial) {
    const sq::FullBodyPose truth = RandomPose(rng);
    const sq::PosedBody body = sq::PoseBody(shape, truth);
    const sq::PosedBody read = sq::PoseBody(shape, PoseFromPartFrames(body.world_from_part));
    for (int p = 0; p < sq::kNumFullBodyParts; ++p)
      EXPECT_THAT(read.world_from_part[p].matrix(), EigenNear(body.world_from_part[p].matrix(), 1e-9)) << p;
  }
}

TEST(InverseKinematics, TurnedTwinExchangesTheArmsOfTheTurnedTorso) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  std::mt19937 rng(17);
  using J = sq::Joint;
  const std::array<std::pair<J, J>, 8> exchanged = {{{J::kNeckBase, J::kNeckBase},
                                                     {J::kHead, J::kHead},
                                                     {J::kLeftShoulder, J::kRightShoulder},
                                                     {J::kLeftElbow, J::kRightElbow},
                                                     {J::kLeftWrist, J::kRightWrist},
                                                     {J::kRightShoulder, J::kLeftShoulder},
                                                     {J::kRightElbow, J::kLeftElbow},
                                                     {J::kRightWrist, J::kLeftWrist}}};
  int exact = 0;
  constexpr int kPoses = 40;
  for (int n = 0; n < kPoses; ++n) {
    const sq::UpperBodyPose pose = RandomPose(rng).UpperBody();
    double rms = -1;
    const sq::UpperBodyPose twin = TurnedTwin(shape, pose, &rms);
    const sq::PosedBody a = sq::PoseBody(shape, pose), b = sq::PoseBody(shape, twin);
    const Eigen::Vector3d axis = a.WorldFromPart(sq::Part::kTorso).linear().col(2);
    const Eigen::Matrix3d turn = Eigen::AngleAxisd(M_PI, axis).toRotationMatrix();
    // The joints, recomputed here, against the exchanged ones.
    double sum = 0, worst = 0;
    for (const auto& [j, from] : exchanged) {
      const double d = (b.JointOf(j) - a.JointOf(from)).norm();
      sum += d * d;
      worst = std::max(worst, d);
    }
    EXPECT_NEAR(std::sqrt(sum / exchanged.size()), rms, 1e-9) << "pose " << n;
    if (worst < 0.01) ++exact;
    // The torso is turned by 180 degrees about its axis and stays where it was.
    EXPECT_LT((b.WorldFromPart(sq::Part::kTorso).linear() - turn * a.WorldFromPart(sq::Part::kTorso).linear())
                  .norm(),
              0.02)
        << "pose " << n;
    EXPECT_LT((twin.position() - pose.position()).norm(), 0.01) << "pose " << n;
    // The twin's heading differs by 180 degrees: its shoulder line is reversed.
    const Eigen::Vector3d sa = a.JointOf(J::kLeftShoulder) - a.JointOf(J::kRightShoulder);
    const Eigen::Vector3d sb = b.JointOf(J::kLeftShoulder) - b.JointOf(J::kRightShoulder);
    EXPECT_LT(sa.head<2>().normalized().dot(sb.head<2>().normalized()), -0.99) << "pose " << n;
  }
  // Every random pose within Table A.1 has a twin within 1 cm at each joint.
  EXPECT_EQ(exact, kPoses);

  // Full body: the legs are exchanged too.
  int exact_full = 0;
  for (int n = 0; n < kPoses; ++n) {
    const sq::FullBodyPose pose = RandomPose(rng);
    double rms = -1;
    const sq::FullBodyPose twin = TurnedTwin(shape, pose, &rms);
    const sq::PosedBody a = sq::PoseBody(shape, pose), b = sq::PoseBody(shape, twin);
    double sum = 0, worst = 0;
    for (int j = 0; j < sq::kNumJoints; ++j) {
      // Joint order: neck base, head, then left / right triples of arm and leg.
      int from = j;
      if (j >= 2) {
        const int group = (j - 2) / 6, within = (j - 2) % 6;
        from = 2 + 6 * group + (within + 3) % 6;
      }
      const double d = (b.joints[j] - a.joints[from]).norm();
      sum += d * d;
      worst = std::max(worst, d);
    }
    EXPECT_NEAR(std::sqrt(sum / sq::kNumJoints), rms, 1e-9) << "pose " << n;
    if (worst < 0.01) ++exact_full;
  }
  EXPECT_EQ(exact_full, kPoses);
  EXPECT_THROW(TurnedTwin(shape, sq::UpperBodyPose(sq::UpperBodyPose::Vector::Constant(NAN))),
               std::invalid_argument);
}

TEST(InverseKinematics, RejectsBadInput) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  const sq::PosedBody body = sq::PoseBody(shape, sq::FullBodyPose::Canonical(Eigen::Vector3d(0, 0, 1)));
  IkTargets targets = IkTargets::FromJoints(body.joints);
  targets.joints[3].x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(FitPose(shape, targets, sq::FullBodyPose()), std::invalid_argument);
  targets.joint_weights[3] = 0;  // unused targets may be anything
  EXPECT_NO_THROW(FitPose(shape, targets, sq::FullBodyPose()));
  IkOptions bad;
  bad.prior_weight = -1;
  EXPECT_THROW(FitPose(shape, body.joints, sq::FullBodyPose(), bad), std::invalid_argument);
  sq::FullBodyPose nan_pose;
  nan_pose[4] = std::numeric_limits<double>::infinity();
  EXPECT_THROW(FitPose(shape, body.joints, nan_pose), std::invalid_argument);
  sq::BodyShape broken = shape;
  broken[sq::PartType::kTorso].a1 = -1;
  EXPECT_THROW(FitPose(broken, body.joints, sq::FullBodyPose()), std::invalid_argument);
}

}  // namespace
}  // namespace mvpose::tracking
