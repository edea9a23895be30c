#include "mvpose/tracking/kalman.h"

#include <cmath>
#include <stdexcept>

namespace mvpose::tracking {

bool KalmanOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  for (const auto& [v, name] : {std::pair{jerk_sigma, "jerk_sigma"}, std::pair{measurement_sigma, "measurement_sigma"},
                                std::pair{velocity_sigma0, "velocity_sigma0"},
                                std::pair{acceleration_sigma0, "acceleration_sigma0"}})
    if (!(v >= 0) || !std::isfinite(v)) return fail(std::string(name) + " must be finite and >= 0");
  return true;
}

ConstantAccelerationKalman::ConstantAccelerationKalman(const KalmanOptions& options) : options_(options) {
  std::string why;
  if (!options_.IsValid(&why)) throw std::invalid_argument("KalmanOptions: " + why);
}

Eigen::Matrix3d ConstantAccelerationKalman::TransitionMatrix() {
  Eigen::Matrix3d A;
  A << 1, 1, 0.5, 0, 1, 1, 0, 0, 1;  // (T8)-(T10), Δt = 1
  return A;
}

Eigen::Matrix3d ConstantAccelerationKalman::ProcessNoise() const {
  Eigen::Matrix3d Q;
  Q << 1.0 / 20, 1.0 / 8, 1.0 / 6, 1.0 / 8, 1.0 / 3, 1.0 / 2, 1.0 / 6, 1.0 / 2, 1.0;
  return options_.jerk_sigma * options_.jerk_sigma * Q;
}

void ConstantAccelerationKalman::Filter(std::span<const Eigen::Vector3d> l) {
  if (l.empty()) throw std::invalid_argument("ConstantAccelerationKalman::Filter: no positions");
  for (std::size_t f = 0; f < l.size(); ++f)
    if (!l[f].allFinite())
      throw std::invalid_argument("ConstantAccelerationKalman::Filter: position " + std::to_string(f) +
                                  " is not finite");
  const double r2 = options_.measurement_sigma * options_.measurement_sigma;
  const double sv2 = options_.velocity_sigma0 * options_.velocity_sigma0;
  const double sa2 = options_.acceleration_sigma0 * options_.acceleration_sigma0;
  const std::size_t n = l.size();
  std::size_t next;  // first measurement not yet used
  if (n == 1) {
    z_.setZero();
    z_.row(0) = l[0].transpose();
    P_ = Eigen::Vector3d(r2, sv2, sa2).asDiagonal();
    next = 1;
  } else if (n == 2) {
    // State at frame 1: v = mean velocity over the step (= v(1) - a/2).
    z_.setZero();
    z_.row(0) = l[1].transpose();
    z_.row(1) = (l[1] - l[0]).transpose();
    P_ << r2, r2, 0, r2, 2 * r2 + sa2 / 4, sa2 / 2, 0, sa2 / 2, sa2;
    next = 2;
  } else {
    // State at frame 2 interpolating l0..l2 exactly: z = M [l0; l1; l2].
    Eigen::Matrix3d M;
    M << 0, 0, 1, 0.5, -2, 1.5, 1, -2, 1;
    Eigen::Matrix3d L;
    L << l[0].transpose(), l[1].transpose(), l[2].transpose();
    z_ = M * L;
    P_ = r2 * M * M.transpose();
    next = 3;
  }
  const Eigen::Matrix3d A = TransitionMatrix();
  const Eigen::Matrix3d Q = ProcessNoise();
  for (std::size_t f = next; f < n; ++f) {
    z_ = A * z_;
    P_ = A * P_ * A.transpose() + Q;
    const double S = P_(0, 0) + r2;
    if (!(S > 0)) continue;  // nothing uncertain: the measurement adds nothing
    const Eigen::Vector3d K = P_.col(0) / S;
    const Eigen::RowVector3d innovation = l[f].transpose() - z_.row(0);
    z_ += K * innovation;
    P_ -= K * P_.row(0);
    P_ = 0.5 * (P_ + P_.transpose()).eval();  // keep it symmetric
  }
}

Eigen::Vector3d ConstantAccelerationKalman::Predict(double* position_variance,
                                                    bool include_measurement_noise) const {
  const Eigen::Matrix3d A = TransitionMatrix();
  const Eigen::Matrix3d zm = A * z_;
  if (position_variance) {
    const Eigen::Matrix3d Pm = A * P_ * A.transpose() + ProcessNoise();
    *position_variance = Pm(0, 0);
    if (include_measurement_noise) *position_variance += options_.measurement_sigma * options_.measurement_sigma;
  }
  return zm.row(0).transpose();
}

}  // namespace mvpose::tracking
