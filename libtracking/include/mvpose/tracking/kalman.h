// Constant-acceleration Kalman filter for one 3D location, method/tracking.md
// §4 (T8)-(T11), time step Δt = 1 frame:
//
//   z = [p; v; a] in R^9,  A = [[I, I, I/2], [0, I, I], [0, 0, I]],  H = [I 0 0].
//
// Noise (tracking.md open point 8 leaves them open; our choice):
//  - Q: discrete white-noise jerk, per axis
//      Q = q^2 [[1/20, 1/8, 1/6], [1/8, 1/3, 1/2], [1/6, 1/2, 1]]
//    with q = jerk_sigma (m / frame^3);
//  - R = measurement_sigma^2 I (m^2): the position noise of the trajectory's
//    states (detections and predictions);
//  - initialisation from the first measurements, exact for noise-free
//    constant-acceleration data: with one measurement, p = l_0, v = a = 0,
//    P0 = diag(R, velocity_sigma0^2, acceleration_sigma0^2); with two, the
//    state at frame 1 from the difference (v = l_1 - l_0, a = 0); with
//    three or more, the state at frame 2 interpolating l_0..l_2 exactly
//    (a = l_2 - 2 l_1 + l_0, v = l_2 - l_1 + a/2) with the covariance this
//    implies for measurements of variance R, after which the filter runs
//    normally on l_3, l_4, ....
// Q and R are isotropic, so the 9-D filter splits into three identical 3-D
// filters (one per axis) sharing one covariance; that is how it is computed.
#pragma once

#include <span>
#include <string>

#include <Eigen/Core>

namespace mvpose::tracking {

struct KalmanOptions {
  double jerk_sigma = 0.01;           // q (m / frame^3); 0 = exact constant acceleration
  double measurement_sigma = 0.02;    // sqrt(R) (m)
  double velocity_sigma0 = 0.1;       // initial velocity std when unknown (m / frame)
  double acceleration_sigma0 = 0.05;  // initial acceleration std when unknown (m / frame^2)

  bool IsValid(std::string* why = nullptr) const;
};

// Per-axis state of the filter: columns x, y, z; rows p, v, a.
class ConstantAccelerationKalman {
 public:
  explicit ConstantAccelerationKalman(const KalmanOptions& options = {});

  // Runs the filter over `positions` (oldest first; at least one), leaving
  // the posterior after the last.
  void Filter(std::span<const Eigen::Vector3d> positions);
  // The prediction step for the next frame: z- = A z, P- = A P A^T + Q.
  // Returns H z- (the predicted position); *position_variance = (H P- H^T)
  // per axis (the same for x, y, z), plus R if include_measurement_noise.
  Eigen::Vector3d Predict(double* position_variance = nullptr, bool include_measurement_noise = false) const;

  const Eigen::Matrix3d& state() const { return z_; }       // rows p, v, a; columns x, y, z
  const Eigen::Matrix3d& covariance() const { return P_; }  // per axis (p, v, a)
  static Eigen::Matrix3d TransitionMatrix();                 // per axis: [[1, 1, .5], [0, 1, 1], [0, 0, 1]]
  Eigen::Matrix3d ProcessNoise() const;                      // per axis Q
  const KalmanOptions& options() const { return options_; }

 private:
  KalmanOptions options_;
  Eigen::Matrix3d z_ = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d P_ = Eigen::Matrix3d::Identity();
};

}  // namespace mvpose::tracking
