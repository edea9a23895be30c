#include "mvpose/tracking/prediction.h"

#include <cmath>
#include <numbers>
#include <random>
#include <set>
#include <vector>

#include <gtest/gtest.h>

#include "mvpose/sq/kinematics.h"
#include "test_utils.h"

namespace mvpose::tracking {
namespace {

namespace pi = sq::pose_index;
constexpr double kDeg = std::numbers::pi / 180;
using testing::EigenNear;

sq::UpperBodyPose RandomUpperPose(std::mt19937& rng) {
  auto u = [&rng](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
  sq::UpperBodyPose p;
  p.set_position(Eigen::Vector3d(u(-2, 2), u(-2, 2), u(0.9, 1.3)));
  p[pi::kTorsoPhi] = u(75, 90) * kDeg;
  p[pi::kTorsoTheta] = u(80, 100) * kDeg;
  p[pi::kTorsoPsi] = u(-180, 180) * kDeg;
  p[pi::kHeadPhi] = u(-30, 0) * kDeg;
  p[pi::kHeadTheta] = sq::kFixedHeadTheta;
  p[pi::kHeadPsi] = u(-30, 30) * kDeg;
  for (int base : {pi::kLeftShoulderPhi, pi::kRightShoulderPhi}) {
    p[base] = u(-45, 144) * kDeg;
    p[base + 1] = u(15, 148) * kDeg;
    p[base + 2] = u(-80, 100) * kDeg;
    p[base + 3] = u(30, 140) * kDeg;  // bent: the wrist fixes the upper-arm twist
  }
  return p;
}

LocationArray LocationsOf(const sq::BodyShape& shape, const sq::UpperBodyPose& pose) {
  return sq::PoseBody(shape, pose).locations;
}

TEST(Prediction, SamplesTrajectoriesInProportionToTheirLikelihood) {
  const std::vector<double> scores{-1000.0, -1000.0 + std::log(2.0), -1000.0 + std::log(5.0), -1e9};
  const int n = 80000;
  const auto a = SampleTrajectories(scores, n, 42);
  EXPECT_EQ(a, SampleTrajectories(scores, n, 42));
  std::vector<int> count(scores.size(), 0);
  for (int k : a) ++count[k];
  const double p[] = {1.0 / 8, 2.0 / 8, 5.0 / 8};
  for (int k = 0; k < 3; ++k) {
    // 5 binomial standard deviations (at most 0.0086 here).
    const double sd = std::sqrt(p[k] * (1 - p[k]) / n);
    EXPECT_NEAR(count[k] / static_cast<double>(n), p[k], 5 * sd) << k;
  }
  EXPECT_EQ(count[3], 0);
  EXPECT_THROW(SampleTrajectories(std::vector<double>{}, 3, 1), std::invalid_argument);
}

// A known pose whose root moves with constant acceleration: the mean
// prediction of its locations is exact, and inverse kinematics from a start
// 10 degrees / 5 cm off recovers the pose from them.
TEST(Prediction, InverseKinematicsRecoversAKnownPoseFromPredictedLocations) {
  std::mt19937 rng(testing::TestSeed());
  const sq::BodyShape shape = sq::BodyShape::Generic();
  std::uniform_real_distribution<double> u(-1, 1);
  for (int trial = 0; trial < 10; ++trial) {
    SCOPED_TRACE("trial " + std::to_string(trial));
    const sq::UpperBodyPose truth = RandomUpperPose(rng);
    const Eigen::Vector3d v(0.04 * u(rng), 0.04 * u(rng), 0.005 * u(rng)), a(0.003 * u(rng), 0.003 * u(rng), 0);
    const int n = 6 + trial;
    TrajectoryTrack track;
    sq::UpperBodyPose last;
    for (int f = 0; f < n; ++f) {
      sq::UpperBodyPose p = truth;
      const double dt = f - n;  // the prediction is for frame n: the truth
      p.set_position(truth.position() + v * dt + 0.5 * a * dt * dt);
      track.locations.push_back(LocationsOf(shape, p));
      last = p;
    }
    // psi_h turns the head about its own axis, which moves none of the 8
    // locations: it keeps the start value, so it starts at the truth here.
    for (int i = 3; i < sq::kUpperBodyPoseDim; ++i)
      if (i != pi::kHeadTheta && i != pi::kHeadPsi) last[i] += 10 * kDeg * u(rng);
    last.set_position(last.position() + Eigen::Vector3d(0.05 * u(rng), 0.05 * u(rng), 0.05 * u(rng)));
    track.last_pose = last;
    PredictionOptions o;
    o.num_predictions = 3;
    o.sample_locations = false;
    const std::vector<TrajectoryTrack> tracks{track};
    PredictionReport report;
    const auto preds = PredictPoses(shape, tracks, o, 7, &report);
    ASSERT_EQ(preds.size(), 3u);
    EXPECT_EQ(report.distinct_trajectories, 1);
    const LocationArray expected = LocationsOf(shape, truth);
    const sq::PosedBody truth_body = sq::PoseBody(shape, truth);
    for (const Prediction& p : preds) {
      for (int l = 0; l < sq::kNumLocations; ++l) EXPECT_THAT(p.target[l], EigenNear(expected[l], 1e-9));
      EXPECT_LT(p.location_rms, 1e-4);  // 0.1 mm
      const sq::PosedBody body = sq::PoseBody(shape, p.pose);
      for (int part = 0; part < sq::kNumUpperBodyParts; ++part) {
        const Eigen::Matrix3d R = body.world_from_part[part].rotation(), Rt = truth_body.world_from_part[part].rotation();
        const double angle = Eigen::AngleAxisd(R.transpose() * Rt).angle();
        EXPECT_LT(angle, 1e-3) << "part " << part;  // 0.06 degrees
      }
      EXPECT_THAT(p.pose.position(), EigenNear(truth.position(), 1e-4));
      EXPECT_GE(p.pose[pi::kLeftShoulderTheta], 0);  // canonical
    }
  }
}

TEST(Prediction, SampledLocationsSpreadAroundTheKalmanPrediction) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  std::mt19937 rng(testing::TestSeed(5));
  std::vector<TrajectoryTrack> tracks(3);
  for (int k = 0; k < 3; ++k) {
    const sq::UpperBodyPose pose = RandomUpperPose(rng);
    for (int f = 0; f < 10; ++f) tracks[k].locations.push_back(LocationsOf(shape, pose));
    tracks[k].last_pose = pose;
    tracks[k].score = -k * 0.5;
  }
  PredictionOptions o;
  o.num_predictions = 60;
  PredictionReport report;
  const auto a = PredictPoses(shape, tracks, o, 11, &report);
  EXPECT_EQ(report.distinct_trajectories, 3);
  ASSERT_EQ(a.size(), 60u);
  // Deterministic, and independent of threading.
  o.parallel = false;
  const auto b = PredictPoses(shape, tracks, o, 11);
  double spread = 0;
  for (std::size_t p = 0; p < a.size(); ++p) {
    EXPECT_EQ(a[p].trajectory, b[p].trajectory);
    EXPECT_EQ(a[p].pose.vector(), b[p].pose.vector());
    const LocationArray& still = tracks[a[p].trajectory].locations.back();
    spread += (a[p].target[0] - still[0]).squaredNorm();
  }
  // Static locations: targets are centred on them with the predicted variance.
  ConstantAccelerationKalman kf(o.kalman);
  std::vector<Eigen::Vector3d> torso(10, tracks[0].locations[0][0]);
  kf.Filter(torso);
  double var;
  kf.Predict(&var);
  const double rms = std::sqrt(spread / (3.0 * a.size()));
  EXPECT_NEAR(rms, std::sqrt(var), 0.2 * std::sqrt(var));  // 180 samples: the estimate has a 5 % std
}

}  // namespace
}  // namespace mvpose::tracking
