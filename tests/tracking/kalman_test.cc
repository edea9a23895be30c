#include "mvpose/tracking/kalman.h"

#include <random>
#include <vector>

#include <Eigen/LU>
#include <gtest/gtest.h>

#include "test_utils.h"

namespace mvpose::tracking {
namespace {

using testing::EigenNear;

std::vector<Eigen::Vector3d> ConstantAcceleration(const Eigen::Vector3d& p0, const Eigen::Vector3d& v0,
                                                  const Eigen::Vector3d& a, int n) {
  std::vector<Eigen::Vector3d> out;
  for (int t = 0; t < n; ++t) out.push_back(p0 + v0 * t + 0.5 * a * t * t);
  return out;
}

TEST(Kalman, PredictsExactConstantAccelerationMotionExactly) {
  std::mt19937 rng(testing::TestSeed());
  std::uniform_real_distribution<double> u(-1, 1);
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::Vector3d p0(u(rng), u(rng), u(rng)), v0 = 0.05 * Eigen::Vector3d(u(rng), u(rng), u(rng)),
        a = 0.01 * Eigen::Vector3d(u(rng), u(rng), u(rng));
    const int n = 3 + trial * 2;  // 3 .. 41 frames
    const auto track = ConstantAcceleration(p0, v0, a, n + 1);
    KalmanOptions o;  // the default (non-zero) noise: exact data keeps zero innovations
    ConstantAccelerationKalman kf(o);
    kf.Filter(std::span(track.data(), n));
    double var = -1;
    // Exact up to rounding of positions of order 1 m (1e-12 m).
    EXPECT_THAT(kf.Predict(&var), EigenNear(track[n], 1e-12)) << "n = " << n;
    EXPECT_THAT(Eigen::Vector3d(kf.state().row(1).transpose()), EigenNear(Eigen::Vector3d(v0 + a * (n - 1)), 1e-12));
    EXPECT_THAT(Eigen::Vector3d(kf.state().row(2).transpose()), EigenNear(a, 1e-12));
    EXPECT_GT(var, 0);
  }
}

TEST(Kalman, ShortTracks) {
  KalmanOptions o;
  ConstantAccelerationKalman kf(o);
  const std::vector<Eigen::Vector3d> one{{1, 2, 3}};
  kf.Filter(one);
  EXPECT_THAT(kf.Predict(), EigenNear(Eigen::Vector3d(1, 2, 3), 0.0));
  // Constant velocity from two frames.
  const std::vector<Eigen::Vector3d> two{{0, 0, 0}, {0.1, 0, -0.2}};
  kf.Filter(two);
  EXPECT_THAT(kf.Predict(), EigenNear(Eigen::Vector3d(0.2, 0, -0.4), 1e-15));
}

TEST(Kalman, MatchesTheTextbookNineDimensionalFilter) {
  // The per-axis implementation against (T11) written out in 9-D, on noisy data.
  std::mt19937 rng(testing::TestSeed(99));
  std::normal_distribution<double> noise(0, 0.02);
  const auto clean = ConstantAcceleration({0, 0, 1}, {0.05, 0.02, 0}, {0.002, -0.001, 0.003}, 20);
  std::vector<Eigen::Vector3d> l;
  for (const auto& p : clean) l.push_back(p + Eigen::Vector3d(noise(rng), noise(rng), noise(rng)));
  KalmanOptions o;
  ConstantAccelerationKalman kf(o);
  kf.Filter(l);
  double var;
  const Eigen::Vector3d pred = kf.Predict(&var);

  using M9 = Eigen::Matrix<double, 9, 9>;
  const Eigen::Matrix3d I = Eigen::Matrix3d::Identity();
  M9 A = M9::Zero();
  A.block<3, 3>(0, 0) = I, A.block<3, 3>(0, 3) = I, A.block<3, 3>(0, 6) = 0.5 * I;
  A.block<3, 3>(3, 3) = I, A.block<3, 3>(3, 6) = I, A.block<3, 3>(6, 6) = I;
  Eigen::Matrix<double, 3, 9> H = Eigen::Matrix<double, 3, 9>::Zero();
  H.block<3, 3>(0, 0) = I;
  const Eigen::Matrix3d q = kf.ProcessNoise();
  M9 Q;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) Q.block<3, 3>(3 * r, 3 * c) = q(r, c) * I;
  const Eigen::Matrix3d R = o.measurement_sigma * o.measurement_sigma * I;
  // Same initialisation (exact interpolation of the first three frames).
  Eigen::Matrix<double, 9, 1> z;
  const Eigen::Vector3d acc = l[2] - 2 * l[1] + l[0];
  z << l[2], l[2] - l[1] + 0.5 * acc, acc;
  Eigen::Matrix3d Mi;
  Mi << 0, 0, 1, 0.5, -2, 1.5, 1, -2, 1;
  const Eigen::Matrix3d p0 = o.measurement_sigma * o.measurement_sigma * Mi * Mi.transpose();
  M9 P;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) P.block<3, 3>(3 * r, 3 * c) = p0(r, c) * I;
  for (std::size_t t = 3; t < l.size(); ++t) {
    z = A * z;
    P = A * P * A.transpose() + Q;
    const Eigen::Matrix3d S = H * P * H.transpose() + R;
    const Eigen::Matrix<double, 9, 3> K = P * H.transpose() * S.inverse();
    z += K * (l[t] - H * z);
    P = (M9::Identity() - K * H) * P;
  }
  z = A * z;
  P = A * P * A.transpose() + Q;
  EXPECT_THAT(pred, EigenNear(Eigen::Vector3d(H * z), 1e-12));
  EXPECT_NEAR(var, (H * P * H.transpose())(0, 0), 1e-14);
  EXPECT_NEAR((H * P * H.transpose())(1, 1), var, 1e-14);
}

TEST(Kalman, RejectsBadInput) {
  EXPECT_THROW(ConstantAccelerationKalman(KalmanOptions{.measurement_sigma = -1}), std::invalid_argument);
  ConstantAccelerationKalman kf;
  EXPECT_THROW(kf.Filter({}), std::invalid_argument);
  const std::vector<Eigen::Vector3d> bad{{0, 0, std::nan("")}};
  EXPECT_THROW(kf.Filter(bad), std::invalid_argument);
}

}  // namespace
}  // namespace mvpose::tracking
